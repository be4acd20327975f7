"""Property test: mutated and truncated real PCD files never crash the reader or hang."""

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from conftest import PCL, WASHINGTON
from dbn3d import CloudFormatError, PointCloud, read_cloud, write_cloud

ASCII = (WASHINGTON / "rgbd-dataset_pcd_ascii" / "cell_phone_1_1_1.pcd").read_bytes()
COMPRESSED = (PCL / "milk.pcd").read_bytes()
BUN = (PCL / "bun0.pcd").read_bytes()


def _binary_bytes(tmp_dir) -> bytes:
    path = tmp_dir / "bun_binary.pcd"
    write_cloud(path, read_cloud(PCL / "bun0.pcd"), data="binary")
    return path.read_bytes()


@st.composite
def mutated(draw, sources):
    raw = bytearray(draw(st.sampled_from(sources)))
    header_end = raw.find(b"DATA")
    n_edits = draw(st.integers(0, 6))
    for _ in range(n_edits):
        # favour the header, where a single byte changes the meaning of everything after it
        hi = len(raw) - 1 if draw(st.booleans()) else max(header_end + 30, 1)
        pos = draw(st.integers(0, max(0, min(hi, len(raw) - 1))))
        if raw:
            raw[pos] = draw(st.integers(0, 255))
    if draw(st.booleans()):
        raw = raw[: draw(st.integers(0, len(raw)))]
    if draw(st.booleans()) and raw:
        pos = draw(st.integers(0, len(raw)))
        raw[pos:pos] = draw(st.binary(max_size=16))
    return bytes(raw)


def _check(tmp_path_factory, data: bytes):
    path = tmp_path_factory.mktemp("fuzz") / "f.pcd"
    path.write_bytes(data)
    try:
        cloud = read_cloud(path)
    except CloudFormatError:
        return
    assert isinstance(cloud, PointCloud)
    assert cloud.xyz.dtype == np.float32 and np.isfinite(cloud.xyz).all()


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(data=mutated([ASCII, BUN]))
def test_mutated_ascii_pcd_reads_or_raises_cloud_format_error(tmp_path_factory, data):
    _check(tmp_path_factory, data)


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(data=mutated([COMPRESSED]))
def test_mutated_compressed_pcd_reads_or_raises_cloud_format_error(tmp_path_factory, data):
    _check(tmp_path_factory, data)


def test_mutated_binary_pcd_reads_or_raises_cloud_format_error(tmp_path_factory):
    binary = _binary_bytes(tmp_path_factory.mktemp("src"))

    @settings(max_examples=150, deadline=None)
    @given(data=mutated([binary]))
    def inner(data):
        _check(tmp_path_factory, data)

    inner()
