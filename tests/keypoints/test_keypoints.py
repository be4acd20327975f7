"""SIFT keypoints against PCL 1.13 (pclref fixtures), and the simpler detectors."""

import warnings

import numpy as np
import pytest
from scipy.spatial import cKDTree

from conftest import PCL, PCLREF, WASHINGTON
from dbn3d import (
    Dbn3dWarning,
    PointCloud,
    read_cloud,
    sift_keypoints,
    uniform_keypoints,
    voxel_keypoints,
)

SIFT_CASES = {
    # fixture: (cloud, min_scale, octaves, scales, contrast)
    "cturtle_sift": (PCL / "cturtle.pcd", 0.02, 5, 3, 0.03),  # PCL's own unit test: 169 keypoints
    "milk_color_r0.05_sift": (PCL / "milk_color.pcd", 0.005, 6, 4, 0.005),
    "food_bag_r0.03_sift": (WASHINGTON / "rgbd-dataset_pcd_ascii" / "food_bag_1_1_1.pcd", 0.003, 4, 3, 0.005),
    "calculator_sift": (WASHINGTON / "rgbd-dataset_pcd_ascii" / "calculator_1_4_214.pcd", 0.003, 4, 3, 0.005),
}


@pytest.mark.parametrize("name", sorted(SIFT_CASES))
def test_sift_matches_pcl(name):
    path, min_scale, octaves, scales, contrast = SIFT_CASES[name]
    ref = np.load(PCLREF / f"{name}.npz")["keypoints"]  # x, y, z, scale, nearest_index, nearest_dist
    ours = sift_keypoints(read_cloud(path), min_scale=min_scale, n_octaves=octaves,
                          n_scales_per_octave=scales, min_contrast=contrast)
    assert ours.shape == (len(ref), 4)
    if name == "cturtle_sift":
        assert len(ours) == 169
    # every keypoint matched one-to-one to a PCL keypoint within 1e-5 m with the same scale
    # (a point can be an extremum at two scales, so (position, scale) pairs are matched)
    tree = cKDTree(ref[:, :3])
    used = set()
    for kp in ours:
        candidates = [j for j in tree.query_ball_point(kp[:3], 1e-5)
                      if j not in used and abs(ref[j, 3] - kp[3]) <= 1e-6 * ref[j, 3]]
        assert candidates, f"no PCL keypoint at {kp}"
        used.add(candidates[0])


def test_sift_field_auto_and_explicit():
    cloud = read_cloud(PCL / "milk_color.pcd")
    params = dict(min_scale=0.005, n_octaves=3, n_scales_per_octave=3, min_contrast=0.005)
    np.testing.assert_array_equal(sift_keypoints(cloud, **params), sift_keypoints(cloud, field="rgb", **params))
    depth = sift_keypoints(cloud, field="z", **{**params, "min_contrast": 0.0005})
    assert len(depth) > 0
    geometric = sift_keypoints(PointCloud(cloud.xyz), field="auto", **{**params, "min_contrast": 0.0})
    assert geometric.shape[1] == 4  # no colour, no intensity: curvature


def test_sift_on_too_small_cloud_warns_and_returns_nothing():
    cloud = PointCloud(np.random.default_rng(0).uniform(0, 0.01, size=(20, 3)), intensity=np.ones(20))
    with pytest.warns(Dbn3dWarning, match="fewer than the 25"):
        out = sift_keypoints(cloud, min_scale=0.001, n_octaves=2, n_scales_per_octave=3, min_contrast=0)
    assert out.shape == (0, 4)


@pytest.mark.parametrize("kwargs, message", [
    ({"min_scale": 0}, "min_scale must be > 0"),
    ({"n_octaves": 0}, "n_octaves must be >= 1"),
    ({"n_scales_per_octave": 0}, "n_scales_per_octave must be >= 1"),
    ({"min_contrast": -1}, "min_contrast must be >= 0"),
    ({"field": "intensity"}, "no intensity"),
    ({"field": "hue"}, "field must be"),
])
def test_sift_validates_parameters_like_pcl(kwargs, message):
    cloud = read_cloud(PCL / "milk_color.pcd")
    params = {"min_scale": 0.005, "n_octaves": 2, "n_scales_per_octave": 2, "min_contrast": 0.01, **kwargs}
    with pytest.raises(ValueError, match=message):
        sift_keypoints(cloud, **params)


def test_sift_ignores_nan_points():
    cloud = read_cloud(PCL / "milk_color.pcd")
    xyz = np.vstack([cloud.xyz, np.full((10, 3), np.nan, np.float32)])
    rgb = np.vstack([cloud.rgb, np.zeros((10, 3), np.uint8)])
    params = dict(min_scale=0.005, n_octaves=2, n_scales_per_octave=3, min_contrast=0.005)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        holed = sift_keypoints(PointCloud(xyz, rgb=rgb, dense=False), **params)
    np.testing.assert_array_equal(holed, sift_keypoints(cloud, **params))


def test_uniform_keypoints_are_cloud_points_one_per_voxel():
    cloud = read_cloud(PCL / "milk.pcd")
    kps = uniform_keypoints(cloud, 0.01)
    dist, _ = cKDTree(cloud.xyz).query(kps)
    assert dist.max() == 0.0
    voxels = np.unique(np.floor(kps / np.float32(0.01)).astype(np.int64), axis=0)
    assert len(voxels) == len(kps) == len(voxel_keypoints(cloud, 0.01))
