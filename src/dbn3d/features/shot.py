"""SHOT (352) and SHOT-colour / CSHOT (1344) descriptors with PCL 1.13 semantics.

SHOT (Tombari, Salti, Di Stefano, ECCV 2010) splits the support sphere of radius R around a
keypoint, in its local reference frame, into 32 volumes (8 azimuth x 2 elevation x 2 radial)
and histograms in each the cosine between the neighbours' normals and the frame's z axis
(11 bins, the last unused), with quadrilinear interpolation. CSHOT (Tombari, Salti, Di Stefano,
ICIP 2011) adds, per volume, a 31-bin histogram of the L1 distance in CIELab between each
neighbour's colour and the keypoint's. The whole vector is L2-normalised once. Source of every
rule: PCL 1.13 ``features/impl/shot.hpp``.

A defect of PCL, copied by default
----------------------------------
``RGB2CIELAB`` indexes its 4000-entry f(t) table with ``int(v * 4000)``, which is 4000 for the
luminance of pure white (255, 255, 255): PCL 1.13 reads one float past ``sXYZ_LUT``. Measured
through pclref, that float is 0.0 (zeroed static storage), so PCL describes pure white as
L = -16, a = +120, b = -120, far from every near-white colour. ``cshot(..., white="pcl")`` (the
default) reproduces this, so descriptors equal PCL's; ``white="clamp"`` reads entry 3999 instead,
which gives white its true L = 100, a = b = 0 (``tests/features/test_shot.py`` shows both).
"""

from __future__ import annotations

import numpy as np

from .._validation import check_radius, keypoint_array
from ..cloud import PointCloud, as_cloud
from ..normals import estimate_normals
from ..search import RadiusSearch, squared_radius
from ._kernels import lab_kernel, shot_kernel
from .lrf import _surface_search, shot_lrf

__all__ = ["shot", "cshot", "SHOT_LENGTH", "CSHOT_LENGTH", "color_tables"]

SHOT_LENGTH = 352
CSHOT_LENGTH = 1344


def color_tables(past_end: float | None = None) -> tuple[np.ndarray, np.ndarray]:
    """PCL 1.13's float32 lookup tables (``common/colors.h``): ``RGB2sRGB_LUT<float, 8>``
    (256 entries) and ``XYZ2LAB_LUT<float, 4000>``, plus one entry past the end.

    The extra entry stands for the out-of-bounds read at ``t == 1`` (see module notes); by
    default it repeats the last entry (the clamp).
    """
    f = np.arange(256, dtype=np.float32) / np.float32(255)
    lin = np.power((f + np.float32(0.055)) / np.float32(1.055), np.float32(2.4))
    srgb = np.where(f.astype(np.float64) > 0.04045, lin, f / np.float32(12.92)).astype(np.float32)
    t = np.arange(4000, dtype=np.float32) / np.float32(4000)
    cube = np.power(t, np.float32(1) / np.float32(3))
    linear = np.float32(7.87) * t + np.float32(16) / np.float32(116)
    xyz = np.where(t > np.float32(0.008856), cube, linear).astype(np.float32)
    xyz = np.append(xyz, np.float32(xyz[-1] if past_end is None else past_end)).astype(np.float32)
    return np.ascontiguousarray(srgb), np.ascontiguousarray(xyz)


_TABLES = {"pcl": color_tables(past_end=0.0), "clamp": color_tables()}


def _prepare(surface, keypoints, radius, normals, lrf, search, where):
    radius = check_radius(radius, "radius")
    surface = as_cloud(surface, where)
    kps = keypoint_array(keypoints, where)
    if normals is None:
        normals = surface.normals if surface.normals is not None else estimate_normals(surface, radius)[0]
    normals = np.asarray(normals, dtype=np.float32)
    if normals.shape != (len(surface), 3):
        raise ValueError(f"{where}: normals must have shape ({len(surface)}, 3), got {normals.shape}")
    if lrf is not None:
        lrf = np.ascontiguousarray(lrf, dtype=np.float32)
        if lrf.shape != (len(kps), 3, 3):
            raise ValueError(f"{where}: lrf must have shape ({len(kps)}, 3, 3), got {lrf.shape}")
    return surface, radius, kps, normals, lrf


def _lab(rgb: np.ndarray, white: str) -> np.ndarray:
    """PCL's normalised CIELab (L/100, a/120, b/120) of colours (n, 3) uint8, float32 (n, 3)."""
    out = np.empty((len(rgb), 3), dtype=np.float32)
    if len(rgb):
        lab_kernel(np.ascontiguousarray(rgb, dtype=np.uint8), *_TABLES[white], out)
    return out


def _shot_rows(surface, kps, radius, normals, lrf, search, kp_rgb, length, where, white="pcl"):
    out = np.full((len(kps), length), np.nan, dtype=np.float32)
    if len(kps) == 0 or len(surface) == 0:
        return out
    pts, finite, search = _surface_search(surface, radius, search, where)
    if len(pts) == 0:
        return out
    if lrf is None:
        lrf = shot_lrf(surface, kps, radius, search=search)
    idx = np.flatnonzero(finite)[search.order]  # surface index of each sorted point
    normals_sorted = np.ascontiguousarray(normals[idx])
    use_color = length == CSHOT_LENGTH
    if use_color:
        lab_sorted = _lab(np.ascontiguousarray(surface.rgb[idx]), white)
        kp_lab = _lab(kp_rgb, white)
    else:
        lab_sorted = kp_lab = np.zeros((1, 3), np.float32)
    shot_kernel(kps, kp_lab, (float(radius), squared_radius(radius), search.ring(radius)), search.grid(),
                normals_sorted, lab_sorted, lrf, use_color, out)
    return out


def shot(surface: PointCloud, keypoints, radius: float, *, normals=None, lrf=None,
         search: RadiusSearch | None = None) -> np.ndarray:
    """SHOT352 descriptor of each keypoint (PCL ``SHOTEstimation``).

    Parameters
    ----------
    surface : PointCloud
        The search surface; NaN points are ignored as PCL ignores them.
    keypoints : array-like of shape (n_keypoints, 3) or PointCloud
        Positions in metres (need not be surface points).
    radius : float
        Support radius in metres (also the frame's radius).
    normals : ndarray of shape (n_surface, 3), optional
        Surface normals; default: ``surface.normals`` or :func:`estimate_normals` with ``radius``.
    lrf : ndarray of shape (n_keypoints, 3, 3), optional
        Precomputed frames from :func:`shot_lrf`.
    search : RadiusSearch, optional
        A search over the surface's finite points.

    Returns
    -------
    ndarray of shape (n_keypoints, 352), float32
        L2-normalised; a NaN row where PCL gives one (undefined frame, < 5 neighbours).

    Examples
    --------
    >>> import dbn3d, numpy as np
    >>> rng = np.random.default_rng(0)
    >>> sphere = rng.normal(size=(2000, 3)); sphere /= np.linalg.norm(sphere, axis=1, keepdims=True)
    >>> d = dbn3d.shot(dbn3d.PointCloud(sphere * 0.05), sphere[:3] * 0.05, 0.03)
    >>> d.shape, bool(np.allclose(np.linalg.norm(d, axis=1), 1, atol=1e-5))
    ((3, 352), True)
    """
    surface, radius, kps, normals, lrf = _prepare(surface, keypoints, radius, normals, lrf, search, "shot")
    return _shot_rows(surface, kps, radius, normals, lrf, search, None, SHOT_LENGTH, "shot")


def nearest_colors(surface: PointCloud, keypoints: np.ndarray) -> np.ndarray:
    """Colour of each keypoint's nearest surface point (pclref's ``--keypoint-color nearest``)."""
    surface = as_cloud(surface, "nearest_colors")
    from scipy.spatial import cKDTree

    finite = surface.finite_mask()
    tree = cKDTree(surface.xyz[finite])
    _, nearest = tree.query(keypoints, k=1)
    return np.ascontiguousarray(surface.rgb[finite][nearest])


def cshot(surface: PointCloud, keypoints, radius: float, *, normals=None, lrf=None, keypoint_rgb=None,
          white: str = "pcl", search: RadiusSearch | None = None) -> np.ndarray:
    """SHOT-colour (CSHOT, 1344 = 352 shape + 992 colour) of each keypoint (PCL ``SHOTColorEstimation``).

    Parameters are those of :func:`shot`, plus

    keypoint_rgb : ndarray of shape (n_keypoints, 3), uint8, optional
        The keypoints' colours (the reference of the colour histogram); default: the colour of
        each keypoint's nearest surface point.
    white : {"pcl", "clamp"}, default="pcl"
        How pure white is converted to CIELab: as PCL 1.13 does (an out-of-bounds table read,
        see the module notes) or correctly.

    Returns
    -------
    ndarray of shape (n_keypoints, 1344), float32

    Raises
    ------
    ValueError
        If the surface has no colour.
    """
    surface, radius, kps, normals, lrf = _prepare(surface, keypoints, radius, normals, lrf, search, "cshot")
    if not surface.has_color:
        raise ValueError("cshot: the surface cloud has no colour (rgb); use shot() for shape only")
    if white not in _TABLES:
        raise ValueError(f"cshot: white must be 'pcl' or 'clamp', got {white!r}")
    if keypoint_rgb is None:
        keypoint_rgb = nearest_colors(surface, kps) if len(kps) and len(surface) else np.zeros((len(kps), 3), np.uint8)
    keypoint_rgb = np.asarray(keypoint_rgb)
    if keypoint_rgb.shape != (len(kps), 3):
        raise ValueError(f"cshot: keypoint_rgb must have shape ({len(kps)}, 3), got {keypoint_rgb.shape}")
    keypoint_rgb = np.ascontiguousarray(keypoint_rgb, dtype=np.uint8)
    return _shot_rows(surface, kps, radius, normals, lrf, search, keypoint_rgb, CSHOT_LENGTH, "cshot", white)
