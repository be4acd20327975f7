"""3D SIFT keypoints with PCL 1.13 ``SIFTKeypoint`` semantics.

Octave o (o = 0, 1, ...) voxel-grids the previous octave's cloud with leaf ``min_scale * 2**o``
and stops once fewer than 25 points remain. In an octave with base scale b, the scales are
``b * 2**((i - 1) / n)`` for i = 0 .. n + 2 (n = ``n_scales_per_octave``); each point's value is
smoothed with a normalised Gaussian over its neighbours within 3 sigma, consecutive scales are
subtracted (DoG), and a point is a keypoint at scale i (1 <= i <= n) when its DoG is the
minimum (maximum) over its 25 nearest neighbours at that scale, strictly below (above) their
minimum (maximum) at scales i - 1 and i + 1, and at least ``min_contrast`` in magnitude.
Source: PCL 1.13 ``keypoints/impl/sift_keypoint.hpp``; the Gaussian and extrema arithmetic is
float32 as PCL's (the Gaussian sums visit neighbours in grid order rather than by distance,
which changes nothing but float rounding and saves PCL's per-point sort).
"""

from __future__ import annotations

import math
import warnings

import numpy as np

from ..cloud import PointCloud, as_cloud
from ..errors import Dbn3dWarning
from ..filters import remove_nan, voxel_grid
from ..search import RadiusSearch, knn, squared_radius
from ._kernels import dog_kernel, extrema_kernel

__all__ = ["sift_keypoints", "sift_field_values"]

_MIN_OCTAVE_POINTS = 25
_N_NEIGHBOURS = 25


def sift_field_values(cloud: PointCloud, field: str) -> np.ndarray:
    """The scalar SIFT works on, per point (float32): PCL's ``IntensityFieldAccessor``.

    ``"rgb"``: luma ``(299 R + 587 G + 114 B) * 0.001`` (0-255); ``"intensity"``;
    ``"curvature"`` (the PointNormal path); ``"z"`` (PCL's accessor for PointXYZ).
    """
    if field == "rgb":
        rgb = cloud.rgb.astype(np.int32)
        return ((299 * rgb[:, 0] + 587 * rgb[:, 1] + 114 * rgb[:, 2]).astype(np.float32) * np.float32(0.001))
    if field == "intensity":
        return cloud.intensity.astype(np.float32)
    if field == "curvature":
        return cloud.curvature.astype(np.float32)
    if field == "z":
        return cloud.xyz[:, 2].copy()
    raise ValueError(f"sift_keypoints: unknown field {field!r}")


def _resolve_field(cloud: PointCloud, field: str, min_scale: float) -> tuple[str, PointCloud]:
    if field == "auto":
        field = "rgb" if cloud.has_color else "intensity" if cloud.intensity is not None else "curvature"
    required = {"rgb": "rgb", "intensity": "intensity", "curvature": None, "z": None}
    if field not in required:
        raise ValueError(f"sift_keypoints: field must be 'auto', 'rgb', 'intensity', 'curvature' or 'z', got {field!r}")
    if field == "rgb" and not cloud.has_color:
        raise ValueError("sift_keypoints: field='rgb' but the cloud has no colour")
    if field == "intensity" and cloud.intensity is None:
        raise ValueError("sift_keypoints: field='intensity' but the cloud has no intensity")
    if field == "curvature" and cloud.curvature is None:
        from ..normals import estimate_normals

        # PointNormal path: curvature from normals over twice the smallest scale
        normals, curvature = estimate_normals(cloud, 2.0 * min_scale)
        keep = np.isfinite(curvature)
        cloud = cloud.with_fields(normals=normals, curvature=curvature).select(keep)
    return field, cloud


def _check(name, value, minimum, strict, integer=False):
    try:
        v = int(value) if integer else float(value)
    except (TypeError, ValueError):
        raise ValueError(f"sift_keypoints: {name} must be a number, got {value!r}") from None
    if integer and v != value:
        raise ValueError(f"sift_keypoints: {name} must be an integer, got {value!r}")
    if not math.isfinite(v) or (v <= minimum if strict else v < minimum):
        op = ">" if strict else ">="
        raise ValueError(f"sift_keypoints: {name} must be {op} {minimum}, got {value!r}")
    return v


def sift_keypoints(cloud: PointCloud, *, min_scale: float, n_octaves: int, n_scales_per_octave: int,
                   min_contrast: float, field: str = "auto") -> np.ndarray:
    """Detect 3D SIFT keypoints.

    Parameters
    ----------
    cloud : PointCloud
        NaN points are ignored.
    min_scale : float
        Standard deviation of the smallest scale, and leaf of the first voxel grid (metres).
    n_octaves : int
        Number of octaves (each doubles the scale), at least 1.
    n_scales_per_octave : int
        Scales per octave, at least 1.
    min_contrast : float
        DoG threshold, in the field's units (0-255 for RGB luma), at least 0.
    field : {"auto", "rgb", "intensity", "curvature", "z"}
        The scalar to detect on; ``"auto"``: rgb if the cloud has colour, else intensity, else
        curvature.

    Returns
    -------
    ndarray of shape (n_keypoints, 4), float32
        x, y, z (voxel centroids, metres) and the scale PCL reports, in PCL's order.

    Warns
    -----
    Dbn3dWarning
        When the cloud is too small for even one octave (zero keypoints are returned).

    Examples
    --------
    >>> import dbn3d, numpy as np
    >>> rng = np.random.default_rng(0)
    >>> pts = rng.uniform(-0.1, 0.1, size=(5000, 3))
    >>> cloud = dbn3d.PointCloud(pts, intensity=(pts[:, 0] > 0) * 100.0)
    >>> kps = dbn3d.sift_keypoints(cloud, min_scale=0.01, n_octaves=3, n_scales_per_octave=3, min_contrast=1)
    >>> kps.shape[1]
    4
    """
    cloud = as_cloud(cloud, "sift_keypoints")
    min_scale = _check("min_scale", min_scale, 0, strict=True)
    n_octaves = _check("n_octaves", n_octaves, 1, strict=False, integer=True)
    n_scales_per_octave = _check("n_scales_per_octave", n_scales_per_octave, 1, strict=False, integer=True)
    min_contrast = _check("min_contrast", min_contrast, 0, strict=False)
    field, cloud = _resolve_field(remove_nan(cloud), field, min_scale)
    octave = cloud
    scale = np.float32(min_scale)
    found = []
    for i_octave in range(n_octaves):
        octave = voxel_grid(octave, float(scale))
        if len(octave) < _MIN_OCTAVE_POINTS:
            if i_octave == 0:
                warnings.warn(f"sift_keypoints: {len(octave)} points after the first voxel grid "
                              f"(leaf {min_scale}), fewer than the {_MIN_OCTAVE_POINTS} an octave needs: "
                              "no keypoints", Dbn3dWarning, stacklevel=2)
            break
        found.append(_detect_octave(octave, sift_field_values(octave, field), scale, n_scales_per_octave,
                                    np.float32(min_contrast)))
        scale = np.float32(scale * np.float32(2))
    return np.concatenate(found) if found else np.empty((0, 4), dtype=np.float32)


def _detect_octave(octave: PointCloud, values: np.ndarray, base_scale: np.float32, n_scales: int,
                   min_contrast: np.float32) -> np.ndarray:
    steps = (np.arange(n_scales + 3, dtype=np.float32) - np.float32(1)) / np.float32(n_scales)
    scales = (base_scale * np.power(np.float32(2), steps)).astype(np.float32)
    max_radius = np.float32(3) * scales[-1]
    xyz = octave.xyz
    search = RadiusSearch(xyz, float(max_radius))
    dog = np.empty((len(xyz), len(scales) - 1), dtype=np.float32)
    dog_kernel(xyz, np.ascontiguousarray(values), scales, squared_radius(float(max_radius)), *search.grid(), dog)
    # the 25 nearest voxels lie within ~3 leaves (a surface of 1-leaf spacing): cells of 3 leaves
    # find them in one pass over few candidates
    nn, _ = knn(RadiusSearch(xyz, 3.0 * float(base_scale)), xyz, _N_NEIGHBOURS)
    flags = np.zeros(dog.shape, dtype=np.bool_)
    extrema_kernel(dog, nn, min_contrast, flags)
    point, scale_index = np.nonzero(flags)  # row-major: PCL's (point, scale) order
    return np.c_[xyz[point], scales[scale_index]].astype(np.float32)
