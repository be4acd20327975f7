"""SHOT frames, SHOT352 and CSHOT1344 against PCL 1.13's own output (normals: test_normals.py).

The references are PCL's results written by shared/tools/pclref; the exact command of each is in
the fixture's `meta` and in tests/data/pclref/make_fixtures.py, which regenerates them.
"""


import numpy as np
import pytest

import dbn3d
from conftest import PCL
from dbn3d import PointCloud, cshot, estimate_normals, read_cloud, shot, shot_lrf
from pclref_cases import _agreement, _reference


def test_lrf_matches_pcl(case):
    assert _agreement(case.frames.reshape(-1, 9), case.ref["lrf"], 1e-5) == 1.0


def test_shot_matches_pcl(case):
    ours = shot(case.cloud, case.keypoints, case.support_radius, normals=case.normals, lrf=case.frames)
    assert ours.shape == (len(case.keypoints), 352) and ours.dtype == np.float32
    assert _agreement(ours, case.ref["shot"], 1e-4) >= 0.995


def test_cshot_matches_pcl(case):
    if not case.cloud.has_color:
        pytest.skip("bun0 has no colour")
    ours = cshot(case.cloud, case.keypoints, case.support_radius, normals=case.normals, lrf=case.frames,
                 keypoint_rgb=case.colors)
    assert ours.shape == (len(case.keypoints), 1344)
    assert _agreement(ours, case.ref["cshot"], 1e-4) >= 0.995


def test_cshot_begins_with_shot_as_registered(case):
    """A Recognizer's ``local_part="shot"`` reads CSHOT's first 352 values as SHOT: in PCL's own
    output (SHOTColorEstimation and SHOTEstimation on one cloud) they are SHOT's histogram, up to
    the one unit norm that CSHOT gives shape and colour together."""
    if "cshot" not in case.ref:
        pytest.skip("no PCL CSHOT for this case")
    cols = dbn3d.features.LOCAL_DESCRIPTORS["cshot"].part_columns()["shot"]
    a, b = case.ref["cshot"][:, cols].astype(float), case.ref["shot"].astype(float)
    ok = ~(np.isnan(a).any(axis=1) | np.isnan(b).any(axis=1))
    assert ok.sum() > min(50, len(ok) // 2)  # most rows (the noisy cluster has 11)
    a, b = a[ok], b[ok]
    cosine = (a * b).sum(axis=1) / (np.linalg.norm(a, axis=1) * np.linalg.norm(b, axis=1))
    np.testing.assert_allclose(cosine, 1.0, atol=1e-9)


def test_default_normals_frames_and_colours_give_the_same_descriptors():
    cloud, keypoints, colors, nr, sr, ref = _reference("food_bag_r0.03_sift")
    from dbn3d.features.shot import nearest_colors

    normals = estimate_normals(cloud, nr)[0]
    surface = cloud.with_fields(normals=normals)
    default = cshot(surface, keypoints, sr)  # frames inside, colour of the nearest surface point
    explicit = cshot(cloud, keypoints, sr, normals=normals, lrf=shot_lrf(cloud, keypoints, sr),
                     keypoint_rgb=nearest_colors(cloud, keypoints))
    np.testing.assert_array_equal(default, explicit)
    # PCL printed keypoint positions to 8 digits: SIFT centroids equidistant from two points
    # of this grid-like cloud may pick the other "nearest" colour, so a few rows differ
    assert _agreement(default, ref["cshot"], 1e-4) >= 0.9


def test_pure_white_reproduces_pcl_table_overflow_by_default():
    cloud, keypoints, colors, nr, sr, ref = _reference("white_patch_r0.02_all")
    normals = estimate_normals(cloud, nr)[0]
    as_pcl = cshot(cloud, keypoints, sr, normals=normals, keypoint_rgb=colors)
    fixed = cshot(cloud, keypoints, sr, normals=normals, keypoint_rgb=colors, white="clamp")
    assert _agreement(as_pcl, ref["cshot"], 1e-4) == 1.0
    # the fix changes the colour part wherever pure white is involved, never the shape part
    assert np.abs(fixed - ref["cshot"]).max() > 0.01
    np.testing.assert_array_equal(fixed[:, :352] > 0, as_pcl[:, :352] > 0)


def test_white_is_lightness_100_with_the_fix_and_minus_16_in_pcl():
    from dbn3d.features.shot import _lab

    white = np.array([[255, 255, 255]], np.uint8)
    np.testing.assert_allclose(_lab(white, "clamp")[0], [1.0, 0.0, 0.0], atol=2e-3)
    np.testing.assert_allclose(_lab(white, "pcl")[0], [-0.16, 1.0, -1.0], atol=1e-6)


def test_radius_is_strict_like_pcl():
    """A grid with spacing exactly the radius: PCL finds only the point itself (64 NaN normals,
    pclref grid.pcd --normal-radius 0.25), and all 64 normals just above it."""
    grid = np.stack(np.meshgrid(np.arange(8), np.arange(8)), -1).reshape(-1, 2) * 0.25
    cloud = PointCloud(np.c_[grid, np.ones(64)])
    assert np.isnan(estimate_normals(cloud, 0.25)[0]).all()
    assert not np.isnan(estimate_normals(cloud, 0.2500001)[0]).any()


def test_search_returns_sorted_neighbours_like_brute_force():
    rng = np.random.default_rng(3)
    pts = rng.uniform(-1, 1, size=(2000, 3)).astype(np.float32)
    queries = rng.uniform(-1.2, 1.2, size=(50, 3)).astype(np.float32)
    offsets, indices, d2 = dbn3d.RadiusSearch(pts, 0.1).query(queries, 0.3)
    for i, q in enumerate(queries):
        diff = pts - q
        brute = ((diff[:, 0] * diff[:, 0] + diff[:, 1] * diff[:, 1]) + diff[:, 2] * diff[:, 2])
        expected = np.flatnonzero(brute < np.float32(0.09))
        got = indices[offsets[i]:offsets[i + 1]]
        assert sorted(got) == sorted(expected)
        assert np.all(np.diff(d2[offsets[i]:offsets[i + 1]]) >= 0)


def test_nan_surface_points_are_ignored():
    cloud = read_cloud(PCL / "milk_color.pcd")
    xyz = cloud.xyz.copy()
    xyz[::7] = np.nan
    holed = PointCloud(xyz, rgb=cloud.rgb, dense=False)
    kept = holed.select(holed.finite_mask())
    keypoints = cloud.xyz[1::500]
    np.testing.assert_array_equal(shot(holed, keypoints, 0.03), shot(kept, keypoints, 0.03))
    normals = estimate_normals(holed, 0.01)[0]
    assert np.isnan(normals[::7]).all()


@pytest.mark.parametrize("fn", [shot, cshot, shot_lrf])
def test_empty_inputs_give_empty_arrays(fn):
    cloud = read_cloud(PCL / "milk_color.pcd")
    width = {shot: (352,), cshot: (1344,), shot_lrf: (3, 3)}[fn]
    assert fn(cloud, np.empty((0, 3)), 0.05).shape == (0, *width)
    empty = PointCloud(np.empty((0, 3)), rgb=np.empty((0, 3), np.uint8))
    out = fn(empty, cloud.xyz[:4], 0.05)
    assert out.shape == (4, *width) and np.isnan(out).all()


@pytest.mark.parametrize("kwargs, message", [
    ({"radius": 0}, "radius must be a positive number"),
    ({"radius": -1}, "radius must be a positive number"),
    ({"radius": float("nan")}, "radius must be a positive number"),
    ({"keypoints": np.zeros((3, 2))}, "keypoints must have shape"),
    ({"keypoints": np.array([[0, 0, np.inf]])}, "keypoints must be finite"),
    ({"normals": np.zeros((5, 3))}, "normals must have shape"),
])
def test_bad_arguments_raise_value_error_naming_them(kwargs, message):
    cloud = read_cloud(PCL / "milk_color.pcd")
    args = {"surface": cloud, "keypoints": cloud.xyz[:3], "radius": 0.05, **kwargs}
    with pytest.raises(ValueError, match=message):
        shot(**args)


def test_cshot_without_colour_raises():
    with pytest.raises(ValueError, match="no colour"):
        cshot(read_cloud(PCL / "milk.pcd"), np.zeros((1, 3)), 0.05)
