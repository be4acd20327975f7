"""The PCD reader and writer, checked against the files' own headers and PCL's loader."""

import gzip
import hashlib
import json
import warnings

import numpy as np
import pytest

from conftest import PCL, PCLREF, WASHINGTON, header_value
from dbn3d import CloudFormatError, Dbn3dWarning, PointCloud, read_cloud, write_cloud
from dbn3d.io.pcd import read_pcd_header

WASH_PCD = WASHINGTON / "rgbd-dataset_pcd_ascii"
ALL_PCD = sorted(PCL.glob("*.pcd")) + sorted(WASH_PCD.glob("*.pcd"))


@pytest.mark.parametrize("path", ALL_PCD, ids=lambda p: p.name)
def test_point_count_matches_header(path):
    cloud = read_cloud(path, keep_invalid=True)
    assert len(cloud) == int(header_value(path, "POINTS")[0])


def test_bun0_ascii_reads_normals_and_curvature_exactly():
    cloud = read_cloud(PCL / "bun0.pcd")
    first = [float(v) for v in (PCL / "bun0.pcd").read_text().splitlines()[11].split()]
    np.testing.assert_array_equal(cloud.xyz[0], np.float32(first[:3]))
    np.testing.assert_array_equal(cloud.normals[0], np.float32(first[3:6]))
    assert cloud.curvature[0] == np.float32(first[6])


def test_organized_scene_drops_nan_points_and_keeps_pixels():
    path = PCL / "milk_cartoon_all_small_clorox.pcd"
    cloud = read_cloud(path)
    assert len(cloud) == 241407  # finite points, as PCL's SOURCE.md states
    assert cloud.dense and cloud.has_color
    full = read_cloud(path, keep_invalid=True)
    assert full.shape == (480, 640) and not full.dense
    # a point's pixel is its place in the 640x480 grid
    idx = cloud.pixels[:, 1] * 640 + cloud.pixels[:, 0]
    np.testing.assert_array_equal(full.xyz[idx], cloud.xyz)


def test_washington_pcd_without_version_unpacks_float_rgb():
    path = WASH_PCD / "cell_phone_1_1_1.pcd"
    cloud = read_cloud(path)
    first = (path.read_text().splitlines()[10]).split()
    packed = np.float32(first[3]).view(np.uint32)
    assert tuple(cloud.rgb[0]) == ((packed >> 16) & 255, (packed >> 8) & 255, packed & 255)
    assert tuple(cloud.pixels[0]) == (int(float(first[4])), int(float(first[5])))
    assert read_pcd_header(path).version is None


def test_headerless_washington_pcd_reads_with_warning(tmp_path):
    src = WASH_PCD / "cell_phone_1_1_1.pcd"
    body = src.read_text().splitlines()[10:]
    stripped = tmp_path / "cell_phone_1_1_1.pcd"
    stripped.write_text("\n".join(body) + "\n")
    with pytest.warns(Dbn3dWarning, match="without header"):
        cloud = read_cloud(stripped)
    reference = read_cloud(src)
    np.testing.assert_array_equal(cloud.xyz, reference.xyz)
    np.testing.assert_array_equal(cloud.rgb, reference.rgb)


@pytest.mark.parametrize("data", ["ascii", "binary", "binary_compressed"])
@pytest.mark.parametrize("source", ["pcl/milk_color.pcd", "pcl/bun0.pcd", "pcl/cturtle.pcd",
                                    "washington/rgbd-dataset_pcd_ascii/cell_phone_1_1_1.pcd"])
def test_write_then_read_is_bit_exact(tmp_path, data, source, data_dir):
    cloud = read_cloud(data_dir / source)
    out = tmp_path / "out.pcd"
    write_cloud(out, cloud, data=data)
    back = read_cloud(out)
    for field in ("xyz", "rgb", "normals", "curvature", "pixels", "intensity"):
        a, b = getattr(cloud, field), getattr(back, field)
        assert (a is None) == (b is None), field
        if a is not None:
            assert a.dtype == b.dtype and np.array_equal(a, b, equal_nan=True), field
    assert read_pcd_header(out).data == data


def test_organized_cloud_round_trips_with_its_nan_points(tmp_path):
    cloud = read_cloud(PCL / "milk_cartoon_all_small_clorox.pcd", keep_invalid=True)
    out = tmp_path / "scene.pcd"
    write_cloud(out, cloud, data="binary_compressed")
    back = read_cloud(out, keep_invalid=True)
    assert back.shape == (480, 640)
    np.testing.assert_array_equal(back.xyz, cloud.xyz)
    np.testing.assert_array_equal(back.rgb, cloud.rgb)


@pytest.mark.parametrize("name, data", [
    ("milk_color", "ascii"), ("milk_color", "binary"), ("milk_color", "binary_compressed"),
    ("milk_cartoon_organized", "ascii"), ("milk_cartoon_organized", "binary"),
    ("milk_cartoon_organized", "binary_compressed"),
])
def test_written_files_are_the_bytes_pcl_loaded(tmp_path, name, data):
    """PCL 1.13's loadPCDFile read these exact bytes (see tests/data/pclref/written/COMMAND)."""
    record = json.loads((PCLREF / "written" / "loaded_by_pcl.json").read_text())[f"{name}_{data}"]
    if name == "milk_color":
        cloud = read_cloud(PCL / "milk_color.pcd")
    else:
        cloud = read_cloud(PCL / "milk_cartoon_all_small_clorox.pcd", keep_invalid=True)
    out = tmp_path / "w.pcd"
    write_cloud(out, cloud, data=data)
    assert hashlib.sha256(out.read_bytes()).hexdigest() == record["sha256"]
    assert record["pcl_n_points_loaded"] == len(cloud)


def test_pcl_reads_our_compressed_file_as_the_same_points():
    with gzip.open(PCLREF / "written" / "milk_color_binary_compressed_points.csv.gz", "rt") as fh:
        pcl_points = np.loadtxt(fh, delimiter=",", skiprows=1)
    cloud = read_cloud(PCL / "milk_color.pcd")
    np.testing.assert_allclose(pcl_points[:, :3], cloud.xyz, atol=1e-6)  # csv printed with 7 digits
    np.testing.assert_array_equal(pcl_points[:, 3:].astype(np.uint8), cloud.rgb)


def test_write_is_atomic_and_leaves_nothing_on_failure(tmp_path, monkeypatch):
    out = tmp_path / "cloud.pcd"
    write_cloud(out, PointCloud(np.zeros((3, 3))))
    before = out.read_bytes()
    import dbn3d.io.pcd as pcd

    def boom(*_a, **_k):
        raise RuntimeError("disk full")

    monkeypatch.setattr(pcd, "lzf_compress", boom)
    with pytest.raises(RuntimeError):
        write_cloud(out, PointCloud(np.ones((5, 3))), data="binary_compressed")
    assert out.read_bytes() == before
    assert [p.name for p in tmp_path.iterdir()] == ["cloud.pcd"]


# ------------------------------------------------------------------ malformed files
def _pcd(tmp_path, text: str | bytes, name="bad.pcd"):
    path = tmp_path / name
    path.write_bytes(text if isinstance(text, bytes) else text.encode())
    return path


HEADER = "VERSION 0.7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nCOUNT 1 1 1\nWIDTH 2\nHEIGHT 1\nPOINTS 2\nDATA ascii\n"


@pytest.mark.parametrize("content, message", [
    ("", "empty file"),
    (HEADER.replace("SIZE 4 4 4\n", ""), "missing the SIZE"),
    (HEADER.replace("POINTS 2", "POINTS 3"), "POINTS 3 disagrees with WIDTH"),
    (HEADER + "1 2 3\n", "POINTS 2 with 3 values each disagrees"),
    (HEADER + "1 2 3\n4 five 6\n", "non-numeric value 'five' on line 11"),
    (HEADER.replace("TYPE F F F", "TYPE F F Q"), "unsupported TYPE"),
    (HEADER.replace("DATA ascii", "DATA zip"), "DATA must be one of"),
    (HEADER.replace("FIELDS x y z", "FIELDS a b c") + "1 2 3\n4 5 6\n", "no scalar 'x' field"),
    (HEADER.replace("DATA ascii\n", ""), "no DATA line"),
    ("hello world\n", "unknown header key"),
])
def test_malformed_ascii_pcd_raises_cloud_format_error(tmp_path, content, message):
    path = _pcd(tmp_path, content)
    with pytest.raises(CloudFormatError, match=message) as info:
        read_cloud(path)
    assert str(path) in str(info.value)


def test_truncated_binary_pcd_raises_cloud_format_error(tmp_path):
    src = tmp_path / "good.pcd"
    write_cloud(src, read_cloud(PCL / "bun0.pcd"), data="binary")
    path = _pcd(tmp_path, src.read_bytes()[:-100])
    with pytest.raises(CloudFormatError, match="truncated binary data"):
        read_cloud(path)


def test_truncated_and_corrupt_compressed_pcd_raise_cloud_format_error(tmp_path):
    raw = (PCL / "milk_color.pcd").read_bytes()
    start = raw.index(b"DATA binary_compressed\n") + len(b"DATA binary_compressed\n") + 8
    compressed_size = int(np.frombuffer(raw, "<u4", 1, start - 8)[0])
    # PCL pads its files beyond the compressed block: cut inside the block itself
    with pytest.raises(CloudFormatError, match="truncated binary_compressed"):
        read_cloud(_pcd(tmp_path, raw[:start + compressed_size - 500], "t.pcd"))
    corrupt = bytearray(raw)
    corrupt[start] = 0xFF  # a back-reference before the start of the data
    with pytest.raises(CloudFormatError, match="bad LZF block"):
        read_cloud(_pcd(tmp_path, bytes(corrupt), "c.pcd"))


def test_unknown_extension_raises_cloud_format_error(tmp_path):
    path = _pcd(tmp_path, "x", "cloud.xyz")
    with pytest.raises(CloudFormatError, match="unknown extension '.xyz'"):
        read_cloud(path)
    with pytest.raises(CloudFormatError, match="unknown extension"):
        write_cloud(tmp_path / "out.obj", PointCloud(np.zeros((1, 3))))
    assert not (tmp_path / "out.obj").exists()


def test_missing_file_raises_cloud_format_error(tmp_path):
    with pytest.raises(CloudFormatError, match="cannot read file"):
        read_cloud(tmp_path / "absent.pcd")


def test_no_warnings_on_well_formed_files():
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        for path in ALL_PCD:
            read_cloud(path)


@pytest.mark.parametrize(("value", "kind"), [("300", "U 1"), ("-1", "U 1"), ("2.5", "I 4"), ("70000", "I 2")])
def test_an_ascii_integer_its_type_cannot_hold_is_refused_naming_field_and_line(tmp_path, value, kind):
    """A ``TYPE U SIZE 1`` value of 300 read back as 44 (wrapped): an integer field's value must
    fit its type, or the file is refused naming the field, the value and its line."""
    t, size = kind.split()
    path = tmp_path / "label.pcd"
    path.write_text("VERSION 0.7\nFIELDS x y z label\nSIZE 4 4 4 " + size + "\nTYPE F F F " + t + "\nCOUNT 1 1 1 1\n"
                    "WIDTH 2\nHEIGHT 1\nVIEWPOINT 0 0 0 1 0 0 0\nPOINTS 2\nDATA ascii\n0 0 0.8 3\n0.1 0 0.8 " + value + "\n")
    with pytest.raises(CloudFormatError, match=rf"'label' \(TYPE {t} SIZE {size}\) holds {value} on line 12"):
        read_cloud(path)
