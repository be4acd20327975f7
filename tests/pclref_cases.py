"""The pclref fixtures of tests/data/pclref (PCL 1.13's normals, frames, SHOT and CSHOT for a cloud) as
records, shared by test_normals.py and test_shot.py."""

import json
from dataclasses import dataclass

import numpy as np
import pytest

from conftest import PCL, PCLREF, WASHINGTON
from dbn3d import PointCloud, estimate_normals, read_cloud, shot_lrf

FIXTURES = {
    "bun0_r0.04_all": (PCL / "bun0.pcd", 0.04, 0.04),
    "milk_color_r0.02_all": (PCL / "milk_color.pcd", 0.01, 0.02),
    "milk_color_r0.05_all": (PCL / "milk_color.pcd", 0.01, 0.05),
    "milk_color_r0.05_sift": (PCL / "milk_color.pcd", 0.01, 0.05),
    "food_bag_r0.03_sift": (WASHINGTON / "rgbd-dataset_pcd_ascii" / "food_bag_1_1_1.pcd", 0.01, 0.03),
    "white_patch_r0.02_all": (PCLREF / "white_patch.pcd", 0.01, 0.02),
    "noisy_cluster_r0.05_sift": (PCLREF / "noisy_cluster.pcd", 0.01, 0.05),
}


def _reference(name):
    ref = dict(np.load(PCLREF / f"{name}.npz"))
    ref["meta"] = json.loads(str(ref["meta"]))
    path, normal_radius, support_radius = FIXTURES[name]
    cloud = read_cloud(path)
    cloud = PointCloud(cloud.xyz, rgb=cloud.rgb)  # pclref computes normals itself: drop bun0's own
    if ref["keypoints"].shape[1] >= 5:  # SIFT keypoints: positions, and the colour pclref gave them
        keypoints = ref["keypoints"][:, :3].astype(np.float32)
        colors = cloud.rgb[ref["keypoints"][:, 4].astype(int)] if cloud.has_color else None
    else:  # every point is a keypoint; `rows` are the rows kept in the fixture
        keypoints = cloud.xyz[ref["rows"]]
        colors = cloud.rgb[ref["rows"]] if cloud.has_color else None
    return cloud, keypoints, colors, normal_radius, support_radius, ref


def _agreement(ours, theirs, tol):
    nan_ours, nan_theirs = np.isnan(ours).any(axis=1), np.isnan(theirs).any(axis=1)
    np.testing.assert_array_equal(nan_ours, nan_theirs)  # NaN exactly where PCL gives NaN
    ok = ~nan_ours
    return (np.abs(ours[ok] - theirs[ok]).max(axis=1) < tol).mean() if ok.any() else 1.0


@dataclass(frozen=True)
class Case:
    """One pclref fixture with our normals and frames for it."""

    name: str
    cloud: PointCloud
    keypoints: np.ndarray
    colors: np.ndarray | None
    support_radius: float
    ref: dict
    normals: np.ndarray
    curvature: np.ndarray
    frames: np.ndarray


@pytest.fixture(scope="module", params=sorted(FIXTURES))
def case(request) -> Case:
    cloud, keypoints, colors, nr, sr, ref = _reference(request.param)
    normals, curvature = estimate_normals(cloud, nr)
    return Case(request.param, cloud, keypoints, colors, sr, ref, normals, curvature, shot_lrf(cloud, keypoints, sr))
