"""The point cloud container shared by every dbn3d module."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

from ._arrays import column_max, column_min, take_rows

__all__ = ["PointCloud"]

_DEFAULT_VIEWPOINT = (0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0)


def _as_array(name: str, value: Any, n: int | None, width: int | None, dtype) -> np.ndarray:
    """Convert ``value`` to a C-contiguous array of shape (n,) or (n, width)."""
    arr = np.asarray(value)
    if arr.dtype.kind not in "biuf":
        raise ValueError(f"PointCloud: {name} must be numeric, got dtype {arr.dtype}")
    expected = (n,) if width is None else (n, width)
    if n is None:
        expected = ("N",) if width is None else ("N", width)
    ok = arr.ndim == len(expected) and (width is None or arr.shape[1] == width)
    if n is not None:
        ok = ok and arr.shape[0] == n
    if not ok:
        shape = "(N,)" if width is None else f"(N, {width})"
        raise ValueError(
            f"PointCloud: {name} must have shape {shape} with N = {n if n is not None else 'len(xyz)'},"
            f" got {arr.shape}"
        )
    return np.ascontiguousarray(arr, dtype=dtype)


class PointCloud:
    """A set of 3D points with optional per-point colour, normals and pixel coordinates.

    Parameters
    ----------
    xyz : array-like of shape (n_points, 3)
        Positions in metres, stored as float32.
    rgb : array-like of shape (n_points, 3), optional
        Colour, integers in 0..255, stored as uint8.
    normals : array-like of shape (n_points, 3), optional
        Unit surface normals, float32 (NaN where undefined).
    curvature : array-like of shape (n_points,), optional
        Surface variation lambda0 / (lambda0 + lambda1 + lambda2), float32.
    pixels : array-like of shape (n_points, 2), optional
        (imX, imY): the 0-based column and row of each point in the 640x480 frame, int32.
    intensity : array-like of shape (n_points,), optional
        Scalar intensity, float32.
    extra : mapping of str to array of shape (n_points, ...), optional
        Fields that dbn3d does not interpret, kept by name (for example from a PCD file).
    dense : bool, default=True
        PCL's ``is_dense``: when True every xyz must be finite. A cloud read with
        ``keep_invalid=True`` is not dense and may hold NaN points.
    shape : tuple of (height, width), optional
        The organisation of the cloud when it came from an organised PCD file.
    viewpoint : array-like of shape (7,), optional
        PCD ``VIEWPOINT``: sensor origin (tx, ty, tz) and orientation (qw, qx, qy, qz).

    Raises
    ------
    ValueError
        If an array has the wrong shape or type, rgb is out of 0..255, or a dense cloud has
        non-finite coordinates.

    Examples
    --------
    >>> import numpy as np
    >>> from dbn3d import PointCloud
    >>> cloud = PointCloud(np.zeros((4, 3)), rgb=np.full((4, 3), 200))
    >>> len(cloud), cloud.has_color
    (4, True)
    >>> len(cloud.select(np.array([True, False, True, False])))
    2
    """

    _POINT_FIELDS = ("rgb", "normals", "curvature", "pixels", "intensity")

    def __init__(
        self,
        xyz,
        rgb=None,
        normals=None,
        curvature=None,
        pixels=None,
        intensity=None,
        *,
        extra: Mapping[str, Any] | None = None,
        dense: bool = True,
        shape: tuple[int, int] | None = None,
        viewpoint=None,
    ):
        xyz = _as_array("xyz", xyz, None, 3, np.float32)
        n = xyz.shape[0]
        if dense and not np.isfinite(xyz).all():
            bad = int((~np.isfinite(xyz).all(axis=1)).sum())
            raise ValueError(
                f"PointCloud: xyz has {bad} non-finite point(s); drop them or pass dense=False"
            )
        self.xyz = xyz
        self.dense = bool(dense)
        if rgb is not None:
            rgb_arr = np.asarray(rgb)
            if rgb_arr.dtype.kind == "f":
                raise ValueError("PointCloud: rgb must be integers in 0..255 (uint8), got floats")
            if rgb_arr.dtype != np.uint8 and rgb_arr.size and (rgb_arr.min() < 0 or rgb_arr.max() > 255):
                raise ValueError("PointCloud: rgb values must lie in 0..255")
            rgb = _as_array("rgb", rgb_arr, n, 3, np.uint8)
        self.rgb = rgb
        self.normals = None if normals is None else _as_array("normals", normals, n, 3, np.float32)
        self.curvature = (
            None if curvature is None else _as_array("curvature", curvature, n, None, np.float32)
        )
        self.pixels = None if pixels is None else _as_array("pixels", pixels, n, 2, np.int32)
        self.intensity = (
            None if intensity is None else _as_array("intensity", intensity, n, None, np.float32)
        )
        self.extra: dict[str, np.ndarray] = {}
        for name, values in (extra or {}).items():
            arr = np.asarray(values)
            if arr.ndim < 1 or arr.shape[0] != n:
                raise ValueError(f"PointCloud: extra field {name!r} must have {n} rows, got {arr.shape}")
            self.extra[str(name)] = arr
        if shape is not None:
            height, width = (int(s) for s in shape)
            if height * width != n:
                raise ValueError(f"PointCloud: shape {shape} does not hold {n} points")
            shape = (height, width)
        self.shape = shape
        vp = np.asarray(_DEFAULT_VIEWPOINT if viewpoint is None else viewpoint, dtype=np.float64)
        if vp.shape != (7,):
            raise ValueError(f"PointCloud: viewpoint must have 7 values, got shape {vp.shape}")
        self.viewpoint = vp

    # ------------------------------------------------------------------ queries
    def __len__(self) -> int:
        return int(self.xyz.shape[0])

    @property
    def has_color(self) -> bool:
        """True when the cloud carries per-point RGB colour."""
        return self.rgb is not None

    @property
    def has_normals(self) -> bool:
        """True when the cloud carries per-point normals."""
        return self.normals is not None

    @property
    def is_organized(self) -> bool:
        """True for an organised (image-shaped) cloud, as PCL's ``isOrganized``."""
        return self.shape is not None and self.shape[0] > 1

    def fields(self) -> list[str]:
        """Names of the fields present, in a fixed order (``xyz`` first)."""
        names = ["xyz"] + [f for f in self._POINT_FIELDS if getattr(self, f) is not None]
        return names + list(self.extra)

    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """Minimum and maximum corner of the finite points, each of shape (3,), in metres."""
        finite = self.xyz[np.isfinite(self.xyz).all(axis=1)]
        if len(finite) == 0:
            nan = np.full(3, np.nan, dtype=np.float32)
            return nan, nan.copy()
        return column_min(finite), column_max(finite)

    def finite_mask(self) -> np.ndarray:
        """Boolean mask of shape (n_points,): True where all three coordinates are finite."""
        return np.isfinite(self.xyz).all(axis=1)

    # --------------------------------------------------------------- transforms
    def select(self, mask_or_indices) -> PointCloud:
        """Return a new cloud with the points chosen by a boolean mask or an index array.

        The result is unorganised (``shape`` is None) unless every point is kept in order.
        """
        sel = np.asarray(mask_or_indices)
        if sel.dtype == bool:
            if sel.shape != (len(self),):
                raise ValueError(f"select: mask must have shape ({len(self)},), got {sel.shape}")
        elif sel.dtype.kind in "iu":
            if sel.ndim != 1:
                raise ValueError("select: indices must be one-dimensional")
            if sel.size and (sel.min() < -len(self) or sel.max() >= len(self)):
                raise ValueError(f"select: index out of range for a cloud of {len(self)} points")
        else:
            raise ValueError(f"select: expected a boolean mask or integer indices, got {sel.dtype}")
        rows = np.flatnonzero(sel) if sel.dtype == bool else sel  # taken by index: faster than a mask
        kept = {f: (None if getattr(self, f) is None else take_rows(getattr(self, f), rows)) for f in self._POINT_FIELDS}
        xyz = take_rows(self.xyz, rows)
        return PointCloud(
            xyz,
            **kept,
            extra={k: take_rows(v, rows) for k, v in self.extra.items()},
            dense=self.dense or bool(np.isfinite(xyz).all()),
            viewpoint=self.viewpoint,
        )

    def with_fields(self, **fields) -> PointCloud:
        """Return a copy with some per-point fields replaced (e.g. ``normals=...``)."""
        unknown = set(fields) - set(self._POINT_FIELDS)
        if unknown:
            raise ValueError(f"with_fields: unknown field(s) {sorted(unknown)}")
        current = {f: getattr(self, f) for f in self._POINT_FIELDS}
        current.update(fields)
        return PointCloud(
            self.xyz, **current, extra=self.extra, dense=self.dense, shape=self.shape,
            viewpoint=self.viewpoint,
        )

    # ------------------------------------------------------------------ Open3D
    @classmethod
    def from_open3d(cls, pcd) -> PointCloud:
        """A cloud from an ``open3d.geometry.PointCloud``: points (metres), colours (Open3D's
        ``[0, 1]`` floats -> uint8) and normals when it has them. Non-finite points are kept
        (the cloud is then not dense). Open3D stores float64 and dbn3d float32 and uint8, so a
        round trip through :meth:`to_open3d` gives the same numbers."""
        if not is_open3d_cloud(pcd):
            raise ValueError(f"from_open3d: expected an open3d.geometry.PointCloud, got {type(pcd).__name__}")
        xyz = np.asarray(pcd.points, dtype=np.float64)
        rgb = np.clip(np.round(np.asarray(pcd.colors) * 255.0), 0, 255).astype(np.uint8) if pcd.has_colors() else None
        normals = np.asarray(pcd.normals, dtype=np.float32) if pcd.has_normals() else None
        return cls(xyz.astype(np.float32), rgb=rgb, normals=normals, dense=bool(np.isfinite(xyz).all()))

    def to_open3d(self):
        """An ``open3d.geometry.PointCloud`` with this cloud's points, colours and normals
        (needs Open3D: ``pip install 'dbn3d[open3d]'``)."""
        try:
            import open3d as o3d
        except ModuleNotFoundError:  # pragma: no cover - only without the extra
            raise ImportError("to_open3d needs Open3D: pip install 'dbn3d[open3d]' (or open3d-cpu)") from None
        except ImportError as err:  # installed, but a system library it links is missing
            raise ImportError(f"to_open3d: Open3D is installed but cannot load ({err}); on Debian or Ubuntu "
                              "its wheel needs libusb: apt install libusb-1.0-0") from None
        pcd = o3d.geometry.PointCloud()
        pcd.points = o3d.utility.Vector3dVector(self.xyz.astype(np.float64))
        if self.rgb is not None:
            pcd.colors = o3d.utility.Vector3dVector(self.rgb.astype(np.float64) / 255.0)
        if self.normals is not None:
            pcd.normals = o3d.utility.Vector3dVector(self.normals.astype(np.float64))
        return pcd

    def __repr__(self) -> str:
        org = f", shape={self.shape}" if self.is_organized else ""
        return f"PointCloud(n_points={len(self)}, fields={self.fields()}{org})"


def is_open3d_cloud(obj) -> bool:
    """True for an ``open3d.geometry.PointCloud`` (checked without importing Open3D)."""
    kind = type(obj)
    return kind.__name__ == "PointCloud" and kind.__module__.split(".")[0] == "open3d"


def as_cloud(obj, where: str) -> PointCloud:
    """The :class:`PointCloud` argument of a public function: a PointCloud as it is, an Open3D
    point cloud converted (:meth:`PointCloud.from_open3d`); anything else is a ValueError naming
    ``where``."""
    if isinstance(obj, PointCloud):
        return obj
    if is_open3d_cloud(obj):
        return PointCloud.from_open3d(obj)
    raise ValueError(f"{where}: expected a dbn3d.PointCloud or an open3d.geometry.PointCloud, got {type(obj).__name__}")
