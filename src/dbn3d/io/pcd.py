"""PCD (Point Cloud Data) files: reader and writer for PCL's format, version 0.7.

Reads ``DATA ascii``, ``binary`` and ``binary_compressed`` (LZF), headers with or
without ``VERSION``, organised clouds (``HEIGHT > 1``), packed ``rgb``/``rgba`` (float32 or
uint32), ``intensity``, ``normal_x/y/z`` + ``curvature``, ``imX``/``imY`` (the Washington
RGB-D release), and keeps any other field by name in ``PointCloud.extra``.

dbn3d has its own codec rather than a third-party one because the reader must turn every
defect into one :class:`~dbn3d.CloudFormatError` that names the file and the problem, and
must decode a 640x480 compressed frame at least as fast as PCL (the LZF kernel is numba).
Format reference: PCL's ``io/src/pcd_io.cpp`` and the PCD file format documentation.
"""

from __future__ import annotations

import os
import re
import warnings
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .._atomic import atomic_path
from .._files import require_regular_file
from ..cloud import PointCloud
from ..errors import CloudFormatError, Dbn3dWarning
from ._lzf import lzf_compress, lzf_decompress

__all__ = ["read_pcd", "write_pcd", "read_pcd_header", "PcdHeader"]

_TYPES = {
    ("F", 4): np.float32, ("F", 8): np.float64,
    ("I", 1): np.int8, ("I", 2): np.int16, ("I", 4): np.int32, ("I", 8): np.int64,
    ("U", 1): np.uint8, ("U", 2): np.uint16, ("U", 4): np.uint32, ("U", 8): np.uint64,
}
_DATA_KINDS = ("ascii", "binary", "binary_compressed")
_KEYS = ("VERSION", "FIELDS", "COLUMNS", "SIZE", "TYPE", "COUNT", "WIDTH", "HEIGHT",
         "VIEWPOINT", "POINTS", "DATA")
_MAX_HEADER_BYTES = 1 << 16
# Column layout of the Washington PCD release, for files whose header was stripped.
_WASHINGTON_FIELDS = ("x", "y", "z", "rgb", "imX", "imY")


@dataclass
class PcdHeader:
    """The parsed header of a PCD file."""

    fields: list[str]
    sizes: list[int]
    types: list[str]
    counts: list[int]
    width: int
    height: int
    points: int
    data: str
    version: str | None = None
    viewpoint: tuple[float, ...] = (0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0)
    data_offset: int = 0
    header_lines: int = 0
    dtypes: list[np.dtype] = field(default_factory=list)

    @property
    def row_bytes(self) -> int:
        return sum(s * c for s, c in zip(self.sizes, self.counts, strict=True))


# ------------------------------------------------------------------------- header
def _parse_header(raw: bytes, path) -> PcdHeader | None:
    """Parse the header; return None when the file has no header at all."""
    values: dict[str, list[str]] = {}
    pos = 0
    line_no = 0
    limit = min(len(raw), _MAX_HEADER_BYTES)
    while True:
        end = raw.find(b"\n", pos, limit)
        if end < 0:
            if "DATA" not in values and pos < limit and len(raw) <= limit:
                end = len(raw)  # last line without newline
            else:
                break
        line_no += 1
        try:
            line = raw[pos:end].decode("ascii").strip()
        except UnicodeDecodeError:
            raise CloudFormatError(path, f"header line {line_no} is not ASCII text") from None
        pos = end + 1
        if not line or line.startswith("#"):
            continue
        key, *rest = line.split()
        key_u = key.upper()
        if key_u not in _KEYS:
            if not values and re.fullmatch(r"[-+0-9.eEnaNiIfF]+", key):
                return None  # numbers before any header key: a headerless file
            raise CloudFormatError(path, f"unknown header key {key[:40]!r}{'...' if len(key) > 40 else ''} on line "
                                         f"{line_no}")
        values[key_u] = rest
        if key_u == "DATA":
            return _build_header(values, pos, line_no, path)
    if not values:
        raise CloudFormatError(path, "no PCD header found")
    raise CloudFormatError(path, "header has no DATA line (file truncated or not a PCD file)")


def _ints(values, key, path, n=None, minimum=0) -> list[int]:
    try:
        out = [int(v) for v in values[key]]
    except ValueError:
        raise CloudFormatError(path, f"header {key} must hold integers, got {' '.join(values[key])!r}") from None
    if n is not None and len(out) != n:
        raise CloudFormatError(path, f"header {key} has {len(out)} entries for {n} fields")
    if any(v < minimum for v in out):
        raise CloudFormatError(path, f"header {key} must be >= {minimum}, got {' '.join(values[key])}")
    return out


def _build_header(values: dict[str, list[str]], offset: int, line_no: int, path) -> PcdHeader:
    if "FIELDS" not in values and "COLUMNS" in values:
        values["FIELDS"] = values["COLUMNS"]
    for key in ("FIELDS", "SIZE", "TYPE", "WIDTH", "POINTS", "DATA"):
        if key not in values:
            raise CloudFormatError(path, f"header is missing the {key} line")
    fields = values["FIELDS"]
    if not fields:
        raise CloudFormatError(path, "header FIELDS is empty")
    n = len(fields)
    sizes = _ints(values, "SIZE", path, n, minimum=1)
    types = [t.upper() for t in values["TYPE"]]
    if len(types) != n:
        raise CloudFormatError(path, f"header TYPE has {len(types)} entries for {n} fields")
    counts = _ints(values, "COUNT", path, n, minimum=1) if "COUNT" in values else [1] * n
    dtypes = []
    for name, t, s in zip(fields, types, sizes, strict=True):
        if (t, s) not in _TYPES:
            raise CloudFormatError(path, f"field {name!r} has unsupported TYPE {t} with SIZE {s}")
        dtypes.append(np.dtype(_TYPES[(t, s)]).newbyteorder("<"))
    (width,) = _ints(values, "WIDTH", path, 1)
    (height,) = _ints(values, "HEIGHT", path, 1) if "HEIGHT" in values else (1,)
    (points,) = _ints(values, "POINTS", path, 1)
    if width * height != points:
        raise CloudFormatError(
            path, f"POINTS {points} disagrees with WIDTH x HEIGHT = {width} x {height}"
        )
    data = values["DATA"][0].lower() if values["DATA"] else ""
    if data not in _DATA_KINDS:
        raise CloudFormatError(path, f"DATA must be one of {', '.join(_DATA_KINDS)}, got {data!r}")
    viewpoint = (0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0)
    if "VIEWPOINT" in values:
        try:
            vp = tuple(float(v) for v in values["VIEWPOINT"])
        except ValueError:
            raise CloudFormatError(path, "header VIEWPOINT must hold 7 numbers") from None
        if len(vp) != 7 or not np.isfinite(vp).all():
            raise CloudFormatError(path, "header VIEWPOINT must hold 7 finite numbers")
        viewpoint = vp
    version = values["VERSION"][0] if values.get("VERSION") else None
    return PcdHeader(fields, sizes, types, counts, width, height, points, data, version,
                     viewpoint, offset, line_no, dtypes)


# --------------------------------------------------------------------------- body
def _unique_names(fields: list[str]) -> list[str]:
    """PCL pads with fields named '_' (possibly repeated); give every column a unique key."""
    seen: dict[str, int] = {}
    out = []
    for name in fields:
        k = seen.get(name, 0)
        seen[name] = k + 1
        out.append(name if k == 0 else f"{name}_{k}")
    return out


def _decode_ascii(raw: bytes, header: PcdHeader, path) -> dict[str, np.ndarray]:
    try:
        text = raw[header.data_offset:].decode("ascii")
    except UnicodeDecodeError as exc:
        line = header.header_lines + raw[header.data_offset:header.data_offset + exc.start].count(b"\n") + 1
        raise CloudFormatError(path, f"non-ASCII byte in the data on line {line}") from None
    n_cols = sum(header.counts)
    expected = header.points * n_cols
    try:
        # C-speed parser; anything it cannot read falls through to the diagnosing path
        values = np.fromstring(text, dtype=np.float64, sep=" ")
    except ValueError:
        values = None
    if values is None or values.shape[0] != expected:
        tokens = text.split()
        if len(tokens) != expected:
            rows = len([ln for ln in text.splitlines() if ln.strip()])
            raise CloudFormatError(
                path,
                f"POINTS {header.points} with {n_cols} values each disagrees with the data:"
                f" {len(tokens)} values on {rows} lines",
            )
        try:
            values = np.array(tokens, dtype=np.float64)
        except ValueError:
            _raise_bad_token(text, header, path)
    table = values.reshape(header.points, n_cols)
    columns = {}
    col = 0
    for name, dt, c in zip(_unique_names(header.fields), header.dtypes, header.counts, strict=True):
        block = table[:, col:col + c]
        col += c
        if dt.kind in "iu":
            finite = np.isfinite(block)
            if not finite.all():
                raise CloudFormatError(path, f"integer field {name!r} holds a non-finite value")
            info = np.iinfo(dt)
            outside = (block < info.min) | (block > info.max) | (block != np.round(block))
            if outside.any():
                row = int(np.flatnonzero(outside.any(axis=1))[0])
                value = block[row][outside[row]][0]
                raise CloudFormatError(path, f"integer field {name!r} ({_type_name(dt)}) holds {value:g} on line "
                                             f"{header.header_lines + row + 1}, outside {info.min}..{info.max} "
                                             "or not an integer")
            block = block.astype(dt)
        else:
            block = block.astype(dt)
        columns[name] = block[:, 0] if c == 1 else block
    return columns


def _type_name(dt: np.dtype) -> str:
    """A PCD header's name of an integer dtype: ``TYPE U SIZE 1``."""
    return f"TYPE {'U' if dt.kind == 'u' else 'I'} SIZE {dt.itemsize}"


def _raise_bad_token(text: str, header: PcdHeader, path):
    for offset, line in enumerate(text.splitlines()):
        for token in line.split():
            try:
                float(token)
            except ValueError:
                line_no = header.header_lines + offset + 1
                raise CloudFormatError(path, f"non-numeric value {token[:40]!r} on line {line_no}") from None
    raise CloudFormatError(path, "the ascii data could not be parsed")


def _struct_dtype(header: PcdHeader) -> np.dtype:
    names = _unique_names(header.fields)
    return np.dtype({
        "names": names,
        "formats": [(dt, (c,)) if c > 1 else dt for dt, c in zip(header.dtypes, header.counts, strict=True)],
    })


def _decode_binary(raw: bytes, header: PcdHeader, path) -> dict[str, np.ndarray]:
    needed = header.points * header.row_bytes
    available = len(raw) - header.data_offset
    if available < needed:
        raise CloudFormatError(
            path, f"truncated binary data: POINTS {header.points} needs {needed} bytes, file has {available}"
        )
    table = np.frombuffer(raw, dtype=_struct_dtype(header), count=header.points, offset=header.data_offset)
    return {name: table[name] for name in table.dtype.names}


def _decode_compressed(raw: bytes, header: PcdHeader, path) -> dict[str, np.ndarray]:
    start = header.data_offset
    if len(raw) - start < 8:
        raise CloudFormatError(path, "truncated binary_compressed data: no size header")
    compressed_size, uncompressed_size = (int(v) for v in np.frombuffer(raw, "<u4", 2, start))
    needed = header.points * header.row_bytes
    if uncompressed_size != needed:
        raise CloudFormatError(
            path,
            f"POINTS {header.points} needs {needed} bytes, the compressed block declares {uncompressed_size}",
        )
    body = np.frombuffer(raw, dtype=np.uint8, offset=start + 8)
    if compressed_size > body.shape[0]:
        raise CloudFormatError(
            path, f"truncated binary_compressed data: {compressed_size} bytes declared, {body.shape[0]} present"
        )
    if uncompressed_size > 140 * compressed_size + 64:
        # LZF expands at most ~132-fold (2 bytes -> 264): refuse before allocating
        raise CloudFormatError(
            path, f"bad LZF block: {compressed_size} bytes cannot expand to {uncompressed_size}"
        )
    if needed == 0:
        data = np.empty(0, dtype=np.uint8)
    else:
        try:
            data = lzf_decompress(body[:compressed_size], uncompressed_size)
        except ValueError as exc:
            raise CloudFormatError(path, f"bad LZF block: {exc}") from None
    # PCL stores compressed data field by field (structure of arrays).
    columns = {}
    offset = 0
    for name, dt, s, c in zip(_unique_names(header.fields), header.dtypes, header.sizes, header.counts, strict=True):
        n_bytes = header.points * s * c
        block = data[offset:offset + n_bytes].view(dt).reshape(header.points, c)
        offset += n_bytes
        columns[name] = block[:, 0] if c == 1 else block
    return columns


# ---------------------------------------------------------------------- to cloud
def _unpack_rgb(values: np.ndarray) -> np.ndarray:
    """PCL packs colour as 0x00RRGGBB (0xAARRGGBB for rgba) in 4 bytes."""
    packed = np.ascontiguousarray(values).view(np.uint32) if values.dtype.itemsize == 4 else values.astype(np.uint32)
    rgb = np.empty((packed.shape[0], 3), dtype=np.uint8)
    rgb[:, 0] = (packed >> 16) & 0xFF
    rgb[:, 1] = (packed >> 8) & 0xFF
    rgb[:, 2] = packed & 0xFF
    return rgb


def _columns_to_cloud(columns: dict[str, np.ndarray], header: PcdHeader, path, keep_invalid: bool) -> PointCloud:
    for axis in ("x", "y", "z"):
        if axis not in columns or columns[axis].ndim != 1:
            raise CloudFormatError(path, f"no scalar {axis!r} field (fields: {' '.join(header.fields)})")
    n = header.points
    finite = np.isfinite(columns["x"]) & np.isfinite(columns["y"]) & np.isfinite(columns["z"])
    dense = bool(finite.all())
    # Gather the kept points once, field by field (cheaper than building and then selecting).
    keep = None if (dense or keep_invalid) else np.flatnonzero(finite)

    def take(values: np.ndarray) -> np.ndarray:
        return values if keep is None else values[keep]

    xyz = np.empty((n if keep is None else len(keep), 3), dtype=np.float32)
    for i, axis in enumerate("xyz"):
        check_float32_range(columns[axis], axis, path)
        xyz[:, i] = take(columns[axis])
    used = {"x", "y", "z"}
    kwargs: dict = {}
    for name in ("rgb", "rgba"):
        if name in columns and columns[name].ndim == 1 and columns[name].dtype.itemsize == 4:
            kwargs["rgb"] = _unpack_rgb(take(columns[name]))
            used.add(name)
            break
    else:
        if all(c in columns for c in "rgb"):
            kwargs["rgb"] = np.stack([np.clip(take(columns[c]), 0, 255) for c in "rgb"], axis=1).astype(np.uint8)
            used.update("rgb")
    if all(f"normal_{a}" in columns for a in "xyz"):
        kwargs["normals"] = np.stack([take(columns[f"normal_{a}"]) for a in "xyz"], axis=1)
        used.update(f"normal_{a}" for a in "xyz")
    if "curvature" in columns:
        kwargs["curvature"] = take(columns["curvature"])
        used.add("curvature")
    if "intensity" in columns:
        kwargs["intensity"] = take(columns["intensity"])
        used.add("intensity")
    if "imX" in columns and "imY" in columns:
        px = np.stack([take(columns["imX"]), take(columns["imY"])], axis=1).astype(np.float64)
        if not np.isfinite(px).all():
            raise CloudFormatError(path, "imX/imY hold non-finite values")
        if len(px) and (px.min() < 0 or px.max() > MAX_PIXEL):
            raise CloudFormatError(path, f"imX/imY reach {px.min():g}..{px.max():g}: not pixels of an image "
                                         f"(0..{MAX_PIXEL})")
        kwargs["pixels"] = np.rint(px).astype(np.int32)
        used.update(("imX", "imY"))
    elif header.height > 1:
        # An organised cloud is an image: each point's pixel is its place in the grid.
        idx = np.arange(n, dtype=np.int32) if keep is None else keep.astype(np.int32)
        kwargs["pixels"] = np.stack([idx % header.width, idx // header.width], axis=1)
    extra = {k: np.ascontiguousarray(take(v)) for k, v in columns.items()
             if k not in used and not k.startswith("_")}
    shape = (header.height, header.width) if keep is None else None
    return PointCloud(xyz, **kwargs, extra=extra, dense=dense or keep is not None, shape=shape,
                      viewpoint=header.viewpoint)


def _read_headerless(raw: bytes, path, keep_invalid: bool) -> PointCloud:
    """A Washington PCD whose 10 header lines were stripped: 6 numeric columns."""
    first = raw[: raw.find(b"\n")] if b"\n" in raw else raw
    n_cols = len(first.split())
    if n_cols != len(_WASHINGTON_FIELDS):
        raise CloudFormatError(
            path, f"no PCD header, and the first line has {n_cols} columns, not the 6 of a Washington PCD"
        )
    warnings.warn(
        f"{path}: PCD file without header; read as the Washington layout 'x y z rgb imX imY'",
        Dbn3dWarning, stacklevel=3,
    )
    n_rows = len([ln for ln in raw.split(b"\n") if ln.strip()])
    header = PcdHeader(list(_WASHINGTON_FIELDS), [4] * 6, ["F"] * 6, [1] * 6, n_rows, 1, n_rows, "ascii",
                       dtypes=[np.dtype("<f4")] * 6)
    return _columns_to_cloud(_decode_ascii(raw, header, path), header, path, keep_invalid)


MAX_PIXEL = 16383  # the largest imX / imY a pixel of a depth camera's image takes (16K columns)


def check_float32_range(values: np.ndarray, axis: str, path) -> None:
    """A coordinate column a float32 cloud cannot hold (beyond +-3.4e38) is the file's error,
    not an infinite point."""
    if values.dtype.kind == "f" and values.dtype.itemsize > 4:
        big = np.abs(values) > np.finfo(np.float32).max
        if big.any():
            raise CloudFormatError(path, f"{axis} of {int(big.sum())} point(s) (e.g. {values[big][0]:g}) lies beyond "
                                         "float32's range (+-3.4e38); coordinates are metres")


def read_pcd_header(path: str | os.PathLike) -> PcdHeader | None:
    """Parse only the header of a PCD file (None for a headerless Washington file)."""
    require_regular_file(path)
    try:
        with open(path, "rb") as fh:
            raw = fh.read(_MAX_HEADER_BYTES)
    except OSError as exc:
        raise CloudFormatError(path, f"cannot read file: {exc.strerror or exc}") from None
    if not raw.strip():
        raise CloudFormatError(path, "empty file")
    return _parse_header(raw, path)


def read_pcd(path: str | os.PathLike, *, keep_invalid: bool = False) -> PointCloud:
    """Read a PCD file.

    Parameters
    ----------
    path : str or path-like
        The ``.pcd`` file.
    keep_invalid : bool, default=False
        Keep points with non-finite coordinates (the cloud is then not ``dense`` and keeps
        its organisation); by default they are dropped, as ``pcl::removeNaNFromPointCloud``.

    Returns
    -------
    PointCloud

    Raises
    ------
    CloudFormatError
        If the file is empty, its header is incomplete or inconsistent, or its data is
        truncated, corrupt or disagrees with ``POINTS``.
    """
    require_regular_file(path)
    try:
        raw = Path(path).read_bytes()
    except OSError as exc:
        raise CloudFormatError(path, f"cannot read file: {exc.strerror or exc}") from None
    if not raw.strip():
        raise CloudFormatError(path, "empty file")
    header = _parse_header(raw, path)
    if header is None:
        return _read_headerless(raw, path, keep_invalid)
    if header.data == "ascii":
        columns = _decode_ascii(raw, header, path)
    elif header.data == "binary":
        columns = _decode_binary(raw, header, path)
    else:
        columns = _decode_compressed(raw, header, path)
    return _columns_to_cloud(columns, header, path, keep_invalid)


# ------------------------------------------------------------------------- writer
def _cloud_columns(cloud: PointCloud) -> list[tuple[str, np.ndarray, str]]:
    """The (name, values (N,) or (N, c), PCD type letter) columns to write."""
    cols: list[tuple[str, np.ndarray, str]] = [(a, cloud.xyz[:, i], "F") for i, a in enumerate("xyz")]
    if cloud.rgb is not None:
        rgb = cloud.rgb.astype(np.uint32)
        cols.append(("rgb", (rgb[:, 0] << 16) | (rgb[:, 1] << 8) | rgb[:, 2], "U"))
    if cloud.normals is not None:
        cols += [(f"normal_{a}", cloud.normals[:, i], "F") for i, a in enumerate("xyz")]
    if cloud.curvature is not None:
        cols.append(("curvature", cloud.curvature, "F"))
    if cloud.intensity is not None:
        cols.append(("intensity", cloud.intensity, "F"))
    if cloud.pixels is not None:
        # float32 like the Washington release, so tools written for it read ours.
        cols += [("imX", cloud.pixels[:, 0].astype(np.float32), "F"),
                 ("imY", cloud.pixels[:, 1].astype(np.float32), "F")]
    for name, values in cloud.extra.items():
        if values.dtype.kind not in "iuf" or values.ndim > 2 or values.dtype.itemsize not in (1, 2, 4, 8):
            continue
        letter = {"f": "F", "i": "I", "u": "U"}[values.dtype.kind]
        cols.append((name, values, letter))
    return cols


def _format_ascii(columns, n: int) -> bytes:
    parts = []
    for _, values, letter in columns:
        v = values.reshape(n, -1)
        for j in range(v.shape[1]):
            col = v[:, j]
            if letter == "F":
                # 9 significant digits round-trip float32 exactly (17 for float64)
                fmt = "%.17g" if col.dtype.itemsize == 8 else "%.9g"
                parts.append(np.char.mod(fmt, col.astype(np.float64)))
            else:
                parts.append(col.astype(str))
    if n == 0:
        return b""
    lines = parts[0].astype(object)
    for p in parts[1:]:
        lines = lines + " " + p.astype(object)
    return ("\n".join(lines.tolist()) + "\n").encode("ascii")


def write_pcd(path: str | os.PathLike, cloud: PointCloud, *, data: str = "binary") -> None:
    """Write ``cloud`` to a PCD file, atomically.

    Parameters
    ----------
    path : str or path-like
        Target ``.pcd`` file; replaced only once the new file is complete.
    cloud : PointCloud
    data : {"binary", "ascii", "binary_compressed"}, default="binary"

    Notes
    -----
    Colour is written as PCL's packed ``rgb`` (uint32 0x00RRGGBB), pixel coordinates as
    float32 ``imX``/``imY`` as in the Washington release. Every file written loads in
    ``pcl::io::loadPCDFile`` and reads back through :func:`read_pcd` bit-exactly.
    """
    if data not in _DATA_KINDS:
        raise ValueError(f"write_pcd: data must be one of {_DATA_KINDS}, got {data!r}")
    n = len(cloud)
    columns = _cloud_columns(cloud)
    height, width = cloud.shape if cloud.shape is not None else (1, n)
    sizes, types, counts = [], [], []
    for _, values, letter in columns:
        sizes.append(values.dtype.itemsize)
        types.append(letter)
        counts.append(1 if values.ndim == 1 else values.shape[1])
    vp = " ".join(f"{v:.9g}" for v in cloud.viewpoint)
    header = (
        "# .PCD v0.7 - Point Cloud Data file format\n"
        "VERSION 0.7\n"
        f"FIELDS {' '.join(c[0] for c in columns)}\n"
        f"SIZE {' '.join(map(str, sizes))}\n"
        f"TYPE {' '.join(types)}\n"
        f"COUNT {' '.join(map(str, counts))}\n"
        f"WIDTH {width}\nHEIGHT {height}\nVIEWPOINT {vp}\nPOINTS {n}\nDATA {data}\n"
    ).encode("ascii")
    if data == "ascii":
        body = _format_ascii(columns, n)
    else:
        dtype = np.dtype({
            "names": [c[0] for c in columns],
            "formats": [(v.dtype.newbyteorder("<"), (v.shape[1],)) if v.ndim == 2 else v.dtype.newbyteorder("<")
                        for _, v, _ in columns],
        })
        if data == "binary":
            table = np.empty(n, dtype=dtype)
            for name, values, _ in columns:
                table[name] = values
            body = table.tobytes()
        else:
            raw = b"".join(np.ascontiguousarray(v, dtype=v.dtype.newbyteorder("<")).tobytes() for _, v, _ in columns)
            packed = lzf_compress(raw) if raw else b""
            body = np.array([len(packed), len(raw)], dtype="<u4").tobytes() + packed
    with atomic_path(path) as tmp:
        tmp.write_bytes(header + body)
