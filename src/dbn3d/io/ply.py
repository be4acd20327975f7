"""PLY files (ascii and binary) through ``plyfile``, with colour and normals.

``plyfile`` is a small, well-kept NumPy-based reader/writer that handles every PLY
variant; its exceptions are turned into :class:`~dbn3d.CloudFormatError` here.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import plyfile

from .._atomic import atomic_path
from .._files import require_regular_file
from ..cloud import PointCloud
from ..errors import CloudFormatError
from .pcd import check_float32_range

__all__ = ["read_ply", "write_ply"]

_COLOR_NAMES = (("red", "green", "blue"), ("r", "g", "b"), ("diffuse_red", "diffuse_green", "diffuse_blue"))
_NORMAL_NAMES = (("nx", "ny", "nz"), ("normal_x", "normal_y", "normal_z"))


def _first(names_options, available):
    for names in names_options:
        if all(n in available for n in names):
            return names
    return None


def read_ply(path: str | os.PathLike, *, keep_invalid: bool = False) -> PointCloud:
    """Read the ``vertex`` element of a PLY file as a point cloud.

    Colour (``red green blue``, 8-bit or float in 0..1), normals (``nx ny nz``),
    ``curvature``, ``intensity`` (or ``scalar_intensity``) are recognised; other vertex
    properties are kept in ``PointCloud.extra``.

    Raises
    ------
    CloudFormatError
        If the file is not a valid PLY file or has no vertex x, y, z.
    """
    require_regular_file(path)
    try:
        if Path(path).stat().st_size == 0:
            raise CloudFormatError(path, "empty file")
        ply = plyfile.PlyData.read(os.fspath(path))
        vertex = ply["vertex"]
        data = vertex.data
    except CloudFormatError:
        raise
    except KeyError:
        raise CloudFormatError(path, "PLY file has no 'vertex' element") from None
    except OSError as exc:
        raise CloudFormatError(path, f"cannot read file: {exc.strerror or exc}") from None
    except Exception as exc:  # plyfile raises PlyParseError, ValueError, struct errors ...
        raise CloudFormatError(path, f"malformed PLY file: {exc}") from None
    names = set(data.dtype.names or ())
    if not {"x", "y", "z"} <= names:
        raise CloudFormatError(path, "PLY vertex element has no x, y, z properties")
    for a in "xyz":
        if data[a].dtype == object or data[a].dtype.kind not in "iuf":
            raise CloudFormatError(path, f"PLY vertex property {a} is a list; x, y and z must be numbers")
        check_float32_range(np.asarray(data[a]), a, path)
    xyz = np.stack([np.asarray(data[a], dtype=np.float32) for a in "xyz"], axis=1)
    used = {"x", "y", "z"}
    kwargs = {}
    color = _first(_COLOR_NAMES, names)
    if color:
        rgb = np.stack([np.asarray(data[c]) for c in color], axis=1)
        if rgb.dtype.kind == "f":
            rgb = np.rint(np.clip(rgb, 0.0, 1.0) * 255.0)
        kwargs["rgb"] = np.clip(rgb, 0, 255).astype(np.uint8)
        used.update(color)
        used.update(("alpha",))
    normals = _first(_NORMAL_NAMES, names)
    if normals:
        kwargs["normals"] = np.stack([np.asarray(data[c], dtype=np.float32) for c in normals], axis=1)
        used.update(normals)
    for name, key in (("curvature", "curvature"), ("intensity", "intensity"), ("intensity", "scalar_intensity")):
        if key in names and name not in kwargs:
            kwargs[name] = np.asarray(data[key], dtype=np.float32)
            used.add(key)
    extra = {n: np.asarray(data[n]) for n in data.dtype.names if n not in used and data[n].dtype != object}
    finite = np.isfinite(xyz).all(axis=1)
    cloud = PointCloud(xyz, **kwargs, extra=extra, dense=bool(finite.all()))
    return cloud if keep_invalid or finite.all() else cloud.select(finite)


def write_ply(path: str | os.PathLike, cloud: PointCloud, *, data: str = "binary") -> None:
    """Write ``cloud`` as a PLY file (``data="binary"`` little-endian, or ``"ascii"``), atomically."""
    if data not in ("binary", "ascii"):
        raise ValueError(f"write_ply: data must be 'binary' or 'ascii', got {data!r}")
    fields = [("x", "<f4"), ("y", "<f4"), ("z", "<f4")]
    if cloud.normals is not None:
        fields += [("nx", "<f4"), ("ny", "<f4"), ("nz", "<f4")]
    if cloud.rgb is not None:
        fields += [("red", "u1"), ("green", "u1"), ("blue", "u1")]
    if cloud.curvature is not None:
        fields.append(("curvature", "<f4"))
    if cloud.intensity is not None:
        fields.append(("intensity", "<f4"))
    table = np.empty(len(cloud), dtype=fields)
    for i, a in enumerate("xyz"):
        table[a] = cloud.xyz[:, i]
    if cloud.normals is not None:
        for i, a in enumerate(("nx", "ny", "nz")):
            table[a] = cloud.normals[:, i]
    if cloud.rgb is not None:
        for i, a in enumerate(("red", "green", "blue")):
            table[a] = cloud.rgb[:, i]
    if cloud.curvature is not None:
        table["curvature"] = cloud.curvature
    if cloud.intensity is not None:
        table["intensity"] = cloud.intensity
    ply = plyfile.PlyData([plyfile.PlyElement.describe(table, "vertex")], text=(data == "ascii"))
    with atomic_path(path) as tmp:
        ply.write(os.fspath(tmp))
