import numpy as np
import pytest

from conftest import PCL
from dbn3d import CloudFormatError, read_cloud, write_cloud


@pytest.mark.parametrize("data", ["ascii", "binary"])
def test_ply_round_trip_keeps_colour_and_normals(tmp_path, data):
    colour = read_cloud(PCL / "milk_color.pcd")
    normals = read_cloud(PCL / "bun0.pcd")
    for cloud in (colour, normals):
        out = tmp_path / f"c.{data}.ply"
        write_cloud(out, cloud, data=data)
        assert out.read_bytes().startswith(b"ply\nformat " + (b"ascii" if data == "ascii" else b"binary_little_endian"))
        back = read_cloud(out)
        np.testing.assert_array_equal(back.xyz, cloud.xyz)
        for field in ("rgb", "normals", "curvature"):
            a, b = getattr(cloud, field), getattr(back, field)
            assert (a is None) == (b is None)
            if a is not None:
                np.testing.assert_array_equal(a, b)


def test_ply_written_by_another_tool_is_read(tmp_path):
    path = tmp_path / "tri.ply"
    path.write_text(
        "ply\nformat ascii 1.0\nelement vertex 2\nproperty float x\nproperty float y\nproperty float z\n"
        "property uchar red\nproperty uchar green\nproperty uchar blue\nproperty float quality\n"
        "element face 0\nproperty list uchar int vertex_indices\nend_header\n"
        "0 0 0 255 0 0 0.5\n1 2 3 0 255 0 0.25\n"
    )
    cloud = read_cloud(path)
    np.testing.assert_array_equal(cloud.xyz, [[0, 0, 0], [1, 2, 3]])
    np.testing.assert_array_equal(cloud.rgb, [[255, 0, 0], [0, 255, 0]])
    np.testing.assert_array_equal(cloud.extra["quality"], np.float32([0.5, 0.25]))


@pytest.mark.parametrize("content, message", [
    (b"", "empty file"),
    (b"ply\nformat ascii 1.0\nelement vertex 2\nproperty float x\nend_header\n1\n", "malformed PLY"),
    (b"ply\nformat ascii 1.0\nelement face 0\nproperty list uchar int vertex_indices\nend_header\n", "no 'vertex'"),
    (b"ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\nend_header\n1\n", "no x, y, z"),
    (b"not a ply file at all", "malformed PLY"),
])
def test_malformed_ply_raises_cloud_format_error(tmp_path, content, message):
    path = tmp_path / "bad.ply"
    path.write_bytes(content)
    with pytest.raises(CloudFormatError, match=message):
        read_cloud(path)
