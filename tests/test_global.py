"""Whole-view descriptors: VFH against PCL 1.13, the colour and shape statistics against
their definitions, and the Recognizer's fusion of local and global experts."""

import json

import numpy as np
import pytest

from conftest import WASHINGTON
from dbn3d import PointCloud, read_cloud
from dbn3d.features import GLOBAL_DESCRIPTORS, colour_shape, lab_histogram, shape_statistics, vfh
from dbn3d.normals import estimate_normals

PCLREF = WASHINGTON.parent / "pclref"
PCDS = ["bowl_2_1_1", "calculator_1_4_214", "cell_phone_1_1_1", "food_bag_1_1_1", "notebook_1_1_1"]


@pytest.mark.parametrize("name", PCDS)
def test_vfh_equals_pcl_on_real_washington_views(name):
    """PCL's VFHEstimation through pclref (command in the fixture's meta), our own normals:
    every bin within 1e-4 relative (the issue asks >= 99.5 % of bins)."""
    with np.load(PCLREF / "washington_vfh.npz") as fx:
        ref = fx[name].astype(np.float64)
        meta = json.loads(str(fx["meta"]))
    assert "--vfh" in meta[name]["command"]
    cloud = read_cloud(WASHINGTON / "rgbd-dataset_pcd_ascii" / f"{name}.pcd")
    ours = vfh(cloud, estimate_normals(cloud, 0.01)[0]).astype(np.float64)
    assert ours.shape == (308,)
    close = np.abs(ours - ref) <= 1e-4 * np.maximum(np.abs(ref), 1e-2)
    assert close.mean() >= 0.995, np.flatnonzero(~close)
    assert close.all()
    np.testing.assert_allclose(ours[:135].sum(), 300.0, rtol=1e-3)  # three angle histograms of 100 each
    assert ours[135:180].sum() == 0.0  # the distance component is off, as PCL's default
    np.testing.assert_allclose(ours[180:].sum(), 100.0, rtol=1e-3)


def test_vfh_counts_a_point_with_a_nan_normal_as_pcl_does():
    """bowl_2_1_1 has one point whose normal PCL cannot estimate: its f1/f2 bins are 0 and
    its viewpoint bin the last (PCL's x86-64 casts of NaN); the fixture test above covers it,
    here the rule itself on a tiny cloud."""
    pts = np.array([[0, 0, 1], [0.01, 0, 1], [0, 0.01, 1], [0.01, 0.01, 1.001]], np.float32)
    nrm = np.array([[0, 0, -1], [0, 0, -1], [0, 0, -1], [np.nan] * 3], np.float32)
    h = vfh(PointCloud(pts), nrm)
    assert h[180 + 127] == pytest.approx(25.0)  # 100 / 4 points
    assert h[0] >= 100.0 / 3 - 1e-4 and h[45] >= 100.0 / 3 - 1e-4


def test_shape_statistics_are_sizes_in_metres():
    rng = np.random.default_rng(0)
    box = rng.uniform([-0.10, -0.05, -0.02], [0.10, 0.05, 0.02], size=(20000, 3)).astype(np.float32)
    s = shape_statistics(PointCloud(box + np.float32(0.8)))
    # uniform box: std = side / sqrt(12); 2-98 % extent = 0.96 side
    np.testing.assert_allclose(s[:3], np.array([0.2, 0.1, 0.04]) / np.sqrt(12), rtol=0.03)
    np.testing.assert_allclose(s[3:6], 0.96 * np.array([0.2, 0.1, 0.04]), rtol=0.03)
    d2 = s[6:] ** 2
    assert d2.sum() == pytest.approx(1.0) and d2[10:].sum() == 0  # the diagonal is 0.23 m: no pair in 0.25+
    twice = shape_statistics(PointCloud(box * 2))
    np.testing.assert_allclose(twice[:6], 2 * s[:6], rtol=0.03)  # sizes scale with the object


def test_lab_histogram_of_one_colour_is_one_bin_and_its_lab_value():
    cloud = PointCloud(np.random.default_rng(1).random((500, 3), dtype=np.float32),
                       rgb=np.tile(np.array([[200, 30, 30]], np.uint8), (500, 1)))
    h = lab_histogram(cloud)
    assert np.count_nonzero(h[:144]) == 1 and h[:144].max() == pytest.approx(1.0)
    L, a, b = h[144:147]
    # sRGB (200, 30, 30) by the textbook formulas (sRGB -> linear -> XYZ D65 -> CIELab) is
    # (43.2, 63.1, 45.2); normalised as PCL does: L/100, a/120, b/120
    np.testing.assert_allclose([L, a, b], [0.432, 63.1 / 120, 45.2 / 120], atol=0.01)
    assert np.all(h[147:150] == 0)
    with pytest.raises(ValueError, match="colour"):
        lab_histogram(PointCloud(cloud.xyz))


def test_registry_lists_every_global_descriptor_with_its_length():
    cloud = read_cloud(WASHINGTON / "rgbd-dataset_pcd_ascii" / "cell_phone_1_1_1.pcd")
    normals = estimate_normals(cloud, 0.01)[0]
    for name, entry in GLOBAL_DESCRIPTORS.items():
        row = entry.function(cloud, normals)
        assert row.shape == (entry.length,) and row.dtype == np.float32 and np.isfinite(row).all(), name
    assert np.array_equal(colour_shape(cloud), colour_shape(cloud))  # deterministic (seeded D2 pairs)
