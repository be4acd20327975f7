"""FPFH: Fast Point Feature Histograms (Rusu, Blodow, Beetz, ICRA 2009), 33 values a keypoint,
as PCL 1.13's ``FPFHEstimation`` / ``FPFHEstimationOMP`` compute them.

For every surface point needed, its SPFH: over its neighbours within the radius, the Darboux-frame
angles of each pair (``pcl::computePairFeatures``, ``features/src/pfh.cpp``) -- f1 = atan2 of the
second normal in the (u, w) plane, f2 = v . n2, f3 = the first normal's angle to the pair's line,
the pair ordered so that the point whose normal is more aligned with the line comes first --
each binned into 11 bins (f1 over [-pi, pi], f2 and f3 over [-1, 1]) with a weight of
100 / (neighbours - 1). A keypoint's FPFH is the sum over its neighbours (the keypoint itself and
coincident points excluded) of their SPFH weighted by 1 / squared distance, each of the three
sub-histograms scaled to sum to 100 (``features/impl/fpfh.hpp``: the keypoint's own SPFH is not
added, unlike the paper's formula). Arithmetic follows PCL where it decides a bin: float32
Eigen 4-vector dot products, bin coordinates in double; a pair with an undefined (NaN) normal
falls in bin 0 of each feature, as PCL's integer conversion of NaN does on x86.
"""

from __future__ import annotations

import math

import numba as nb
import numpy as np

from .._validation import check_radius, keypoint_array
from ..cloud import PointCloud, as_cloud
from ..normals import estimate_normals
from ..search import RadiusSearch, query_cell, row_range, sqdist, squared_radius
from ._kernels import dot3f

__all__ = ["fpfh", "FPFH_LENGTH"]

FPFH_LENGTH = 33
_BINS = 11
_D_PI = float(np.float32(1.0) / (np.float32(2.0) * np.float32(math.pi)))  # PCL's float d_pi_


@nb.njit(cache=True, error_model="numpy", inline="always")
def _bin(value, offset, scale):
    """PCL's bin index: floor(11 * ((value + offset) * scale)) in double, clamped; NaN -> 0."""
    if value != value:
        return 0
    h = math.floor(_BINS * ((np.float64(value) + offset) * scale))
    if h < 0:
        return 0
    if h >= _BINS:
        return _BINS - 1
    return int(h)


@nb.njit(cache=True, error_model="numpy", inline="always")
def _pair(p1x, p1y, p1z, n1x, n1y, n1z, p2x, p2y, p2z, n2x, n2y, n2z):
    """``pcl::computePairFeatures`` in float32: (ok, f1, f2, f3)."""
    dx = nb.float32(p2x - p1x)
    dy = nb.float32(p2y - p1y)
    dz = nb.float32(p2z - p1z)
    f4 = nb.float32(math.sqrt(dot3f(dx, dy, dz, dx, dy, dz)))
    if f4 == 0:
        return False, nb.float32(0), nb.float32(0), nb.float32(0)
    angle1 = nb.float32(dot3f(n1x, n1y, n1z, dx, dy, dz) / f4)
    angle2 = nb.float32(dot3f(n2x, n2y, n2z, dx, dy, dz) / f4)
    ux, uy, uz = n1x, n1y, n1z
    mx, my, mz = n2x, n2y, n2z
    # the same point first in every pair: PCL compares acos(|angle1|) > acos(|angle2|); acos is
    # decreasing, so only |angle1| < |angle2| can pass, and the acos themselves settle near-ties
    a1, a2 = abs(angle1), abs(angle2)
    if a1 < a2 and math.acos(a1) > math.acos(a2):
        ux, uy, uz = n2x, n2y, n2z
        mx, my, mz = n1x, n1y, n1z
        dx, dy, dz = -dx, -dy, -dz
        f3 = -angle2
    else:
        f3 = angle1
    # Darboux frame: u = n1, v = dp x u / |dp x u|, w = u x v
    vx = nb.float32(nb.float32(dy * uz) - nb.float32(dz * uy))
    vy = nb.float32(nb.float32(dz * ux) - nb.float32(dx * uz))
    vz = nb.float32(nb.float32(dx * uy) - nb.float32(dy * ux))
    v_norm = nb.float32(math.sqrt(dot3f(vx, vy, vz, vx, vy, vz)))
    if v_norm == 0:
        return False, nb.float32(0), nb.float32(0), nb.float32(0)
    vx = nb.float32(vx / v_norm)
    vy = nb.float32(vy / v_norm)
    vz = nb.float32(vz / v_norm)
    wx = nb.float32(nb.float32(uy * vz) - nb.float32(uz * vy))
    wy = nb.float32(nb.float32(uz * vx) - nb.float32(ux * vz))
    wz = nb.float32(nb.float32(ux * vy) - nb.float32(uy * vx))
    f2 = dot3f(vx, vy, vz, mx, my, mz)
    f1 = nb.float32(math.atan2(dot3f(wx, wy, wz, mx, my, mz), dot3f(ux, uy, uz, mx, my, mz)))
    return True, f1, f2, f3


@nb.njit(cache=True, error_model="numpy", parallel=True)
def _spfh_kernel(needed, r2, ring, pts, order, cell_keys, cell_start, origin, cell, dims, normals, hist):
    """SPFH (33 bins) of each needed sorted point, over its neighbours within the radius."""
    for t in nb.prange(needed.shape[0]):
        i = needed[t]
        qx, qy, qz = pts[i, 0], pts[i, 1], pts[i, 2]
        cx, cy, cz = query_cell(qx, qy, qz, origin, cell)
        n = 0
        for iz in range(cz - ring, cz + ring + 1):
            for iy in range(cy - ring, cy + ring + 1):
                s, e = row_range(cell_keys, cell_start, dims, cx, iy, iz, ring)
                for j in range(s, e):
                    if sqdist(pts[j, 0], pts[j, 1], pts[j, 2], qx, qy, qz) < r2:
                        n += 1
        if n < 2:
            continue
        incr = nb.float32(nb.float32(100.0) / nb.float32(n - 1))
        n1x, n1y, n1z = normals[i, 0], normals[i, 1], normals[i, 2]
        for iz in range(cz - ring, cz + ring + 1):
            for iy in range(cy - ring, cy + ring + 1):
                s, e = row_range(cell_keys, cell_start, dims, cx, iy, iz, ring)
                for j in range(s, e):
                    if j == i or not sqdist(pts[j, 0], pts[j, 1], pts[j, 2], qx, qy, qz) < r2:
                        continue
                    ok, f1, f2, f3 = _pair(qx, qy, qz, n1x, n1y, n1z, pts[j, 0], pts[j, 1], pts[j, 2],
                                           normals[j, 0], normals[j, 1], normals[j, 2])
                    if not ok:
                        continue
                    b1 = _bin(f1, math.pi, _D_PI)
                    b2 = _bin(f2, 1.0, 0.5)
                    b3 = _bin(f3, 1.0, 0.5)
                    hist[i, b1] = nb.float32(hist[i, b1] + incr)
                    hist[i, _BINS + b2] = nb.float32(hist[i, _BINS + b2] + incr)
                    hist[i, 2 * _BINS + b3] = nb.float32(hist[i, 2 * _BINS + b3] + incr)


@nb.njit(cache=True, error_model="numpy", parallel=True)
def _mark_kernel(kps, r2, ring, pts, order, cell_keys, cell_start, origin, cell, dims, needed):
    """Flag every sorted point within the radius of a keypoint (its SPFH will be needed)."""
    for k in nb.prange(kps.shape[0]):
        qx, qy, qz = kps[k, 0], kps[k, 1], kps[k, 2]
        cx, cy, cz = query_cell(qx, qy, qz, origin, cell)
        for iz in range(cz - ring, cz + ring + 1):
            for iy in range(cy - ring, cy + ring + 1):
                s, e = row_range(cell_keys, cell_start, dims, cx, iy, iz, ring)
                for j in range(s, e):
                    if sqdist(pts[j, 0], pts[j, 1], pts[j, 2], qx, qy, qz) < r2:
                        needed[j] = True


@nb.njit(cache=True, error_model="numpy", parallel=True)
def _weight_kernel(kps, r2, ring, pts, order, cell_keys, cell_start, origin, cell, dims, hist, out):
    """FPFH of each keypoint: its neighbours' SPFH weighted by 1 / squared distance, each third
    scaled to 100 (``weightPointSPFHSignature``: float terms, double sums). The neighbours are
    walked in grid order; PCL's (an unsorted kd-tree search in pclref) is the tree's, so the
    sums agree to their last digits, not to the bit."""
    for k in nb.prange(kps.shape[0]):
        qx, qy, qz = kps[k, 0], kps[k, 1], kps[k, 2]
        cx, cy, cz = query_cell(qx, qy, qz, origin, cell)
        acc = np.zeros(3 * _BINS, dtype=np.float64)
        sums = np.zeros(3, dtype=np.float64)
        found = 0
        for iz in range(cz - ring, cz + ring + 1):
            for iy in range(cy - ring, cy + ring + 1):
                s, e = row_range(cell_keys, cell_start, dims, cx, iy, iz, ring)
                for j in range(s, e):
                    d2 = sqdist(pts[j, 0], pts[j, 1], pts[j, 2], qx, qy, qz)
                    if not d2 < r2:
                        continue
                    found += 1
                    if d2 == 0:  # the keypoint itself, or a point on it
                        continue
                    weight = nb.float32(nb.float32(1.0) / d2)
                    for part in range(3):
                        total = 0.0
                        for c in range(part * _BINS, (part + 1) * _BINS):
                            val = nb.float32(hist[j, c] * weight)
                            total += val
                            acc[c] += val
                        sums[part] += total
        if found == 0:
            for c in range(3 * _BINS):
                out[k, c] = np.nan
            continue
        for part in range(3):
            factor = 100.0 / sums[part] if sums[part] != 0 else 1.0
            for c in range(part * _BINS, (part + 1) * _BINS):
                out[k, c] = nb.float32(acc[c] * factor)


def fpfh(surface: PointCloud, keypoints, radius: float, *, normals=None, search: RadiusSearch | None = None) -> np.ndarray:
    """FPFH (33 values) of each keypoint (PCL ``FPFHEstimation``, FPFHSignature33).

    Parameters
    ----------
    surface : PointCloud
        The search surface; NaN points are ignored as PCL ignores them.
    keypoints : array-like of shape (n_keypoints, 3) or PointCloud
        Positions in metres (need not be surface points).
    radius : float
        Feature radius in metres (both the keypoints' neighbourhoods and the SPFH ones; PCL's
        ``setRadiusSearch``). It should exceed the normals' radius.
    normals : ndarray of shape (n_surface, 3), optional
        Surface normals; default: ``surface.normals`` or :func:`dbn3d.estimate_normals` with
        ``radius / 2``.
    search : RadiusSearch, optional
        A search over the surface's finite points (reused if its cells suit ``radius``).

    Returns
    -------
    ndarray of shape (n_keypoints, 33), float32
        Three 11-bin histograms, each summing to 100; a NaN row for a keypoint without any
        surface point within the radius.
    """
    radius = check_radius(radius, "radius")
    surface = as_cloud(surface, "fpfh")
    kps = keypoint_array(keypoints, "fpfh")
    if normals is None:
        normals = surface.normals if surface.normals is not None else estimate_normals(surface, radius / 2)[0]
    normals = np.asarray(normals, dtype=np.float32)
    if normals.shape != (len(surface), 3):
        raise ValueError(f"fpfh: normals must have shape ({len(surface)}, 3), got {normals.shape}")
    out = np.full((len(kps), FPFH_LENGTH), np.nan, dtype=np.float32)
    finite = np.isfinite(surface.xyz).all(axis=1)
    if len(kps) == 0 or not finite.any():
        return out
    pts = np.ascontiguousarray(surface.xyz[finite], dtype=np.float32)
    if search is None or search.n_points != len(pts):
        search = RadiusSearch(pts, radius)
    r2, ring = squared_radius(radius), search.ring(radius)
    needed = np.zeros(len(pts), bool)
    _mark_kernel(kps, r2, ring, *search.grid(), needed)
    normals_sorted = np.ascontiguousarray(normals[np.flatnonzero(finite)][search.order])
    hist = np.zeros((len(pts), FPFH_LENGTH), np.float32)  # by sorted position
    _spfh_kernel(np.flatnonzero(needed), r2, ring, *search.grid(), normals_sorted, hist)
    _weight_kernel(kps, r2, ring, *search.grid(), hist, out)
    return out
