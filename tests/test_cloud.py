import numpy as np
import pytest

from dbn3d import PointCloud


def test_pointcloud_converts_dtypes_and_reports_fields():
    cloud = PointCloud(np.arange(12, dtype=np.float64).reshape(4, 3), rgb=np.full((4, 3), 7, dtype=np.int64),
                       pixels=[[0, 1], [2, 3], [4, 5], [6, 7]])
    assert cloud.xyz.dtype == np.float32 and cloud.rgb.dtype == np.uint8 and cloud.pixels.dtype == np.int32
    assert len(cloud) == 4 and cloud.has_color and not cloud.has_normals
    assert cloud.fields() == ["xyz", "rgb", "pixels"]


@pytest.mark.parametrize("kwargs, message", [
    ({"xyz": np.zeros((3, 2))}, "xyz must have shape"),
    ({"xyz": np.zeros((3, 3)), "rgb": np.zeros((2, 3), np.uint8)}, "rgb must have shape"),
    ({"xyz": np.zeros((3, 3)), "rgb": np.full((3, 3), 300)}, "0..255"),
    ({"xyz": np.zeros((3, 3)), "rgb": np.zeros((3, 3))}, "integers"),
    ({"xyz": [[0, 0, np.nan]]}, "non-finite"),
    ({"xyz": np.zeros((3, 3)), "normals": np.zeros((3, 4))}, "normals must have shape"),
    ({"xyz": np.array([["a", "b", "c"]])}, "numeric"),
])
def test_pointcloud_rejects_bad_arrays_with_value_error(kwargs, message):
    with pytest.raises(ValueError, match=message):
        PointCloud(**kwargs)


def test_not_dense_cloud_may_hold_nan_points():
    cloud = PointCloud([[0, 0, np.nan], [1, 2, 3]], dense=False)
    assert cloud.finite_mask().tolist() == [False, True]
    np.testing.assert_array_equal(cloud.bounds()[0], [1, 2, 3])


def test_select_by_mask_and_indices_keeps_every_field():
    xyz = np.arange(15, dtype=np.float32).reshape(5, 3)
    cloud = PointCloud(xyz, rgb=np.arange(15).reshape(5, 3), intensity=np.arange(5),
                       extra={"label": np.arange(5) * 10})
    by_mask = cloud.select(np.array([True, False, True, False, False]))
    by_index = cloud.select(np.array([0, 2]))
    for sub in (by_mask, by_index):
        np.testing.assert_array_equal(sub.xyz, xyz[[0, 2]])
        np.testing.assert_array_equal(sub.rgb, [[0, 1, 2], [6, 7, 8]])
        np.testing.assert_array_equal(sub.intensity, [0, 2])
        np.testing.assert_array_equal(sub.extra["label"], [0, 20])
    with pytest.raises(ValueError, match="out of range"):
        cloud.select(np.array([7]))
