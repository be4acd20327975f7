"""FPFH against PCL 1.13's FPFHEstimation (fixtures by tests/data/pclref/make_fixtures.py, section 7:
pclref --fpfh R, PCL's normals given to both sides), and FPFH through the descriptor registry."""

from __future__ import annotations

import json

import numpy as np
import pytest

from conftest import PCL, PCLREF, WASHINGTON
from dbn3d import read_cloud
from dbn3d.features import FPFH_LENGTH, LOCAL_DESCRIPTORS, fpfh

CLOUDS = {"milk_color": PCL / "milk_color.pcd", "bun0": PCL / "bun0.pcd",
          "food_bag": WASHINGTON / "rgbd-dataset_pcd_ascii" / "food_bag_1_1_1.pcd",
          "calculator": WASHINGTON / "rgbd-dataset_pcd_ascii" / "calculator_1_4_214.pcd"}
FIXTURES = sorted(p.stem for p in PCLREF.glob("fpfh_*.npz"))


def _ours_and_pcl(name):
    ref = np.load(PCLREF / f"{name}.npz")
    meta = json.loads(str(ref["meta"]))
    cloud_name = next(c for c in CLOUDS if name.startswith(f"fpfh_{c}_"))
    cloud = read_cloud(CLOUDS[cloud_name])
    ours = fpfh(cloud, ref["keypoints"], meta["radius"], normals=ref["normals"])
    return ours, ref["fpfh"].astype(np.float32)


def test_all_fixtures_are_there():
    assert len(FIXTURES) == 5


@pytest.mark.parametrize("name", FIXTURES)
def test_fpfh_equals_pcl(name):
    ours, pcl = _ours_and_pcl(name)
    assert ours.shape == pcl.shape and ours.shape[1] == FPFH_LENGTH
    np.testing.assert_array_equal(np.isnan(ours), np.isnan(pcl))
    ok = ~np.isnan(pcl).any(axis=1)
    diff = np.abs(ours[ok] - pcl[ok]).max(axis=1)
    # the values reach 100; PCL sums its float32 histogram in its (unsorted) kd-tree's order, so
    # the last digits differ: every row within 2.5e-4 (2.5e-6 of the sum), most within 1e-4
    assert diff.max() < 2.5e-4
    assert (diff <= 1e-4).mean() >= 0.9


def test_fpfh_agreement_over_every_fixture_row():
    diffs = []
    for name in FIXTURES:
        ours, pcl = _ours_and_pcl(name)
        ok = ~np.isnan(pcl).any(axis=1)
        diffs.append(np.abs(ours[ok] - pcl[ok]).max(axis=1))
    diffs = np.concatenate(diffs)
    assert len(diffs) >= 900
    assert (diffs <= 1e-4).mean() >= 0.98


def test_each_third_sums_to_100_and_a_lonely_keypoint_is_nan():
    cloud = read_cloud(CLOUDS["food_bag"])
    kps = np.vstack([cloud.xyz[::500], [[10.0, 10.0, 10.0]]])
    d = fpfh(cloud, kps, 0.03)
    np.testing.assert_allclose(d[:-1].reshape(-1, 3, 11).sum(axis=2), 100.0, rtol=1e-4)
    assert np.isnan(d[-1]).all()


def test_fpfh_is_a_registered_descriptor_of_the_pipeline():
    from dbn3d.pipeline import Recognizer, describe

    assert LOCAL_DESCRIPTORS["fpfh"].length == 33 and not LOCAL_DESCRIPTORS["fpfh"].needs_color
    cloud = read_cloud(CLOUDS["food_bag"])
    d = describe(cloud, descriptor="fpfh", support_radius=0.03)
    assert d.descriptors.shape[1] == 33 and len(d.descriptors) > 10
    assert Recognizer(descriptor="fpfh").describe(cloud).descriptors.shape[1] == 33
    with pytest.raises(ValueError, match="descriptor must be one of cshot, shot, fpfh"):
        describe(cloud, descriptor="pfh")
