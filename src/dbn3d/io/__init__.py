"""Readers and writers: PCD, PLY and Washington RGB-D images."""

from __future__ import annotations

import os
from pathlib import Path

from ..cloud import PointCloud, as_cloud
from ..errors import CloudFormatError
from .pcd import read_pcd, write_pcd
from .ply import read_ply, write_ply
from .ros import from_pointcloud2, to_pointcloud2

__all__ = ["read_cloud", "write_cloud", "read_pcd", "write_pcd", "read_ply", "write_ply", "from_pointcloud2",
           "to_pointcloud2"]


def read_cloud(path: str | os.PathLike, *, keep_invalid: bool = False) -> PointCloud:
    """Read a point cloud from a ``.pcd`` or ``.ply`` file, or a Washington crop set.

    Parameters
    ----------
    path : str or path-like
        A ``.pcd`` or ``.ply`` file; or a Washington RGB-D view given by any of its image
        files (``<name>_crop.png``, ``<name>_depthcrop.png``, ``<name>.png`` ...), which is
        read with :func:`dbn3d.io.washington.load_view`.
    keep_invalid : bool, default=False
        Keep non-finite points (see :func:`read_pcd`).

    Raises
    ------
    CloudFormatError
        For an unknown extension or any malformed file.
    """
    p = Path(path)
    suffix = p.suffix.lower()
    if suffix == ".pcd":
        return read_pcd(p, keep_invalid=keep_invalid)
    if suffix == ".ply":
        return read_ply(p, keep_invalid=keep_invalid)
    if suffix in (".png", ".txt"):
        from .washington import load_view, view_from_path

        return load_view(view_from_path(p))
    raise CloudFormatError(p, f"unknown extension {p.suffix or '(none)'!r}: expected .pcd or .ply")


def write_cloud(path: str | os.PathLike, cloud: PointCloud, *, data: str = "binary") -> None:
    """Write ``cloud`` to ``.pcd`` (ascii, binary, binary_compressed) or ``.ply`` (ascii, binary).

    The file is written to a temporary name and renamed, so a failed write leaves nothing.
    """
    cloud = as_cloud(cloud, "write_cloud")
    p = Path(path)
    suffix = p.suffix.lower()
    if suffix == ".pcd":
        write_pcd(p, cloud, data=data)
    elif suffix == ".ply":
        write_ply(p, cloud, data="ascii" if data == "ascii" else "binary")
    else:
        raise CloudFormatError(p, f"unknown extension {p.suffix or '(none)'!r}: expected .pcd or .ply")
