"""The camera's up of a frame or a view that does not say it, read from its image rows or from where its points lie."""

from __future__ import annotations

import json

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from conftest import SCENES
from dbn3d import PointCloud
from dbn3d.cli import main
from dbn3d.io import write_cloud
from dbn3d.orientation import axes_up, camera_up, image_up
from dbn3d.scene import frame_from_cloud, read_frame, recognize_scene

FRAME_26 = SCENES / "table" / "table_1" / "table_1_26.png"
OPTICAL_FROM_WASHINGTON = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])  # x right, y down, z forward


def _table_seen_from(elevation_deg, roll_deg=0.0, height=0.9, f=570.3, size=(640, 480)):
    """A level table's points as a pinhole camera ``height`` m above it sees them, pitched down by
    ``elevation_deg`` and rolled by ``roll_deg``, in the camera's optical axes, with their pixels;
    and the table's normal and the camera's true up (the world's up) in those axes."""
    e, r = np.deg2rad(elevation_deg), np.deg2rad(roll_deg)
    w, h = size
    u, v = np.meshgrid(np.arange(0, w, 4), np.arange(0, h, 4))
    rays = np.c_[(u.ravel() - (w - 1) / 2) / f, (v.ravel() - (h - 1) / 2) / f, np.ones(u.size)]
    roll = np.array([[np.cos(r), -np.sin(r), 0.0], [np.sin(r), np.cos(r), 0.0], [0.0, 0.0, 1.0]])
    # the world's up in the axes of a camera pitched down by e (optical: y down, z forward), then rolled
    up = roll @ np.array([0.0, -np.cos(e), -np.sin(e)])
    depth = -height / (rays @ up)  # the ray meets the plane up . p = -height
    keep = depth > 0
    xyz = rays[keep] * depth[keep, None]
    pixels = np.c_[u.ravel(), v.ravel()][keep]
    return xyz.astype(np.float32), pixels, up


def _angle(a, b):
    return float(np.degrees(np.arccos(np.clip(np.asarray(a) @ np.asarray(b), -1.0, 1.0))))


@pytest.mark.parametrize("elevation, roll", [(20.0, 0.0), (45.0, 0.0), (70.0, 0.0), (45.0, 12.0), (89.0, 0.0)])
def test_an_image_frame_s_rows_give_its_camera_s_up_roll_included(elevation, roll):
    xyz, pixels, _ = _table_seen_from(elevation, roll)
    turned = Rotation.from_rotvec([0.3, -0.5, 0.2]).as_matrix()  # the cloud in any axes: the up turns with it
    for axes in (np.eye(3), turned):
        up = image_up(PointCloud((xyz.astype(np.float64) @ axes.T).astype(np.float32), pixels=pixels))
        assert _angle(up, axes @ [0.0, -1.0, 0.0]) < 0.1  # the image's up: its -y


def test_where_the_points_lie_shows_the_axes_convention():
    xyz, pixels, _ = _table_seen_from(45.0, roll_deg=12.0)  # in front along +z: a camera's optical axes
    assert axes_up(PointCloud(xyz)).tolist() == [0.0, -1.0, 0.0]
    washington = xyz.astype(np.float64) @ OPTICAL_FROM_WASHINGTON  # x right, y forward, z up
    assert axes_up(PointCloud(washington.astype(np.float32))).tolist() == [0.0, 0.0, 1.0]
    body = washington[:, [1, 0, 2]] * [1.0, -1.0, 1.0]  # a ROS body frame: x forward, y left, z up
    assert axes_up(PointCloud(body.astype(np.float32))).tolist() == [0.0, 0.0, 1.0]
    opengl = xyz * [1.0, -1.0, -1.0]  # flipped for viewing, as Open3D's RGB-D tutorials do: y up, z backward
    assert axes_up(PointCloud(opengl.astype(np.float32))).tolist() == [0.0, 1.0, 0.0]
    assert axes_up(PointCloud(-washington.astype(np.float32))) is None  # behind: no convention puts points there
    assert axes_up(PointCloud(np.full((5, 3), np.nan, np.float32), dense=False)) is None
    # the rows, where the points carry them, come first: exact, roll included
    up, source = camera_up(PointCloud(xyz, pixels=pixels))
    assert source == "image" and _angle(up, [0.0, -1.0, 0.0]) < 0.1
    assert camera_up(PointCloud(xyz))[1] == "axes"
    assert camera_up(PointCloud((-washington).astype(np.float32))) == (None, None)
    rng = np.random.default_rng(0)  # pixels no pinhole camera gives
    assert image_up(PointCloud(xyz, pixels=rng.integers(0, 480, (len(xyz), 2)))) is None
    assert image_up(PointCloud(xyz)) is None
    column = pixels[:, 0] == 320  # one image column: its rows leave the camera's x axis free
    assert image_up(PointCloud(xyz[column], pixels=pixels[column])) is None


def test_a_real_frame_without_its_up_is_labelled_as_with_it():
    """RGB-D Scenes frame 26 as a ROS or PCL cloud in the camera's optical axes, without a word of its
    up: its rows show it, and the objects are turned and named as with it."""
    from dbn3d.pretrained_model import pretrained

    model = pretrained()
    frame = read_frame(FRAME_26)
    with_up = recognize_scene(frame, model)
    c = frame.cloud
    optical = PointCloud((c.xyz.astype(np.float64) @ OPTICAL_FROM_WASHINGTON.T).astype(np.float32), rgb=c.rgb,
                         pixels=c.pixels)
    without = recognize_scene(frame_from_cloud(optical, size=frame.size), model)
    assert [o.n_points for o in without.objects] == [o.n_points for o in with_up.objects]
    assert [o.label for o in without.objects] == [o.label for o in with_up.objects]
    assert max(abs(a.confidence - b.confidence) for a, b in zip(without.objects, with_up.objects, strict=True)) < 1e-3
    assert with_up.up_from == "given" and without.up_from == "image" and _angle(without.up, [0.0, -1.0, 0.0]) < 0.1


def test_cli_scene_says_the_up_it_read(tmp_path, capsys):
    frame = read_frame(FRAME_26)
    c = frame.cloud.select(np.arange(0, len(frame.cloud), 7))
    write_cloud(tmp_path / "optical.pcd",
                PointCloud((c.xyz.astype(np.float64) @ OPTICAL_FROM_WASHINGTON.T).astype(np.float32), rgb=c.rgb))
    assert main(["scene", str(tmp_path / "optical.pcd"), "--json"]) == 0
    (result,) = json.loads(capsys.readouterr().out)
    # an unorganised cloud: no rows to read; its points lie ahead along +z, a camera's optical axes
    assert result["camera_up"] == {"direction": [0.0, -1.0, 0.0], "from": "axes"}
    assert main(["scene", str(tmp_path / "optical.pcd"), "--up", "0,-1,0", "--json"]) == 0
    (given,) = json.loads(capsys.readouterr().out)
    assert given["camera_up"] == {"direction": [0.0, -1.0, 0.0], "from": "given"}
    assert main(["info", str(tmp_path / "optical.pcd")]) == 0
    assert "up:       (+0.000, -1.000, +0.000), read from where its points lie" in capsys.readouterr().out
    assert main(["scene", str(tmp_path / "optical.pcd")]) == 0
    assert "the camera's up read from where its points lie, (+0.00, -1.00, +0.00)" in capsys.readouterr().out
