"""Viewpoint Feature Histogram (VFH, Rusu et al. 2010): one 308-value global descriptor per view.

Follows PCL 1.13 ``pcl::VFHEstimation`` with its defaults (``features/impl/vfh.hpp`` and
``pcl::computePairFeatures`` in ``features/src/pfh.cpp``), operation by operation in float32:

* the centroid ``c`` of the points (float32 running sums) and the mean ``n_c`` of the finite
  normals (not re-normalised);
* for every point ``p`` with normal ``n``, the pair features of (c, n_c) and (p, n): PCL's
  Darboux frame, with the two ends swapped when ``acos|n.d| < acos|n_c.d|`` (d = p - c
  normalised); f1 = atan2(w.n2, u.n2), f2 = v.n2, f3 = u.d, each binned into 45 bins as
  ``floor(45 (f + pi) / (2 pi))`` -- f2 and f3 lie in [-1, 1], so only their middle bins
  fill, exactly as in PCL -- with 100 / (N - 1) per point; the distance component f4 stays
  zero (``setFillSizeComponent`` is off by default);
* the viewpoint component: ``(n . d_vp + 1) / 2`` in 128 bins, 100 / N per point, with
  ``d_vp`` the direction from the centroid to the viewpoint normalised *as a 4-vector whose
  last entry is -1* (PCL subtracts the centroid's homogeneous 1 from the viewpoint's 0 before
  ``normalize()``), which we reproduce.

Non-finite normals behave as in PCL's x86-64 build: their f1/f2 bins are 0 (a NaN cast to int
is INT_MIN, clamped to 0) and their viewpoint bin is the last one (a NaN cast to size_t is
2^63, clamped to 127). Dot products are summed as Eigen's SSE reduction: (x x' + z z') + y y'.

References
----------
Rusu, R. B., Bradski, G., Thibaux, R. and Hsu, J. (2010). Fast 3D recognition and pose using
the Viewpoint Feature Histogram. IROS.
"""

from __future__ import annotations

import math

import numba as nb
import numpy as np

from ..cloud import PointCloud, as_cloud
from ._kernels import dot3f

__all__ = ["vfh", "VFH_LENGTH"]

N_BINS_F = 45
N_BINS_VP = 128
VFH_LENGTH = 4 * N_BINS_F + N_BINS_VP  # 308
_D_PI = np.float32(np.float32(1.0) / (np.float32(2.0) * np.float32(math.pi)))


@nb.njit(cache=True, error_model="numpy", inline="always")
def _f_bin(f):
    """PCL's bin of an angle-like feature; NaN goes to bin 0 (INT_MIN clamped)."""
    if f != f:
        return 0
    raw = math.floor(N_BINS_F * ((np.float64(f) + math.pi) * np.float64(_D_PI)))
    return int(min(max(raw, 0.0), N_BINS_F - 1))


@nb.njit(cache=True, error_model="numpy", nogil=True)
def vfh_kernel(pts, normals, vx, vy, vz, out):
    n = pts.shape[0]
    f32 = np.float32
    # centroid: float32 running sums, then a division per component (compute3DCentroid)
    cx = f32(0.0)
    cy = f32(0.0)
    cz = f32(0.0)
    for i in range(n):
        cx = f32(cx + pts[i, 0])
        cy = f32(cy + pts[i, 1])
        cz = f32(cz + pts[i, 2])
    cx = f32(cx / f32(n))
    cy = f32(cy / f32(n))
    cz = f32(cz / f32(n))
    # mean of the finite normals
    ux = f32(0.0)
    uy = f32(0.0)
    uz = f32(0.0)
    cp = 0
    for i in range(n):
        if math.isfinite(normals[i, 0]) and math.isfinite(normals[i, 1]) and math.isfinite(normals[i, 2]):
            ux = f32(ux + normals[i, 0])
            uy = f32(uy + normals[i, 1])
            uz = f32(uz + normals[i, 2])
            cp += 1
    ux = f32(ux / f32(cp))
    uy = f32(uy / f32(cp))
    uz = f32(uz / f32(cp))
    incr = f32(f32(100.0) / f32(n - 1)) if n > 1 else f32(0.0)
    for i in range(n):
        px, py, pz = pts[i, 0], pts[i, 1], pts[i, 2]
        mx, my, mz = normals[i, 0], normals[i, 1], normals[i, 2]
        dx = f32(px - cx)
        dy = f32(py - cy)
        dz = f32(pz - cz)
        f4 = f32(math.sqrt(dot3f(dx, dy, dz, dx, dy, dz)))
        if f4 == 0.0:
            continue
        angle1 = f32(dot3f(ux, uy, uz, dx, dy, dz) / f4)
        angle2 = f32(dot3f(mx, my, mz, dx, dy, dz) / f4)
        # u = first normal, w2 = second; swap when the second end makes the smaller angle
        if math.acos(abs(angle1)) > math.acos(abs(angle2)):
            ax, ay, az = mx, my, mz
            bx, by, bz = ux, uy, uz
            dx, dy, dz = -dx, -dy, -dz
            f3 = -angle2
        else:
            ax, ay, az = ux, uy, uz
            bx, by, bz = mx, my, mz
            f3 = angle1
        vx_ = f32(f32(dy * az) - f32(dz * ay))
        vy_ = f32(f32(dz * ax) - f32(dx * az))
        vz_ = f32(f32(dx * ay) - f32(dy * ax))
        v_norm = f32(math.sqrt(dot3f(vx_, vy_, vz_, vx_, vy_, vz_)))
        if v_norm == 0.0:
            continue
        vx_ = f32(vx_ / v_norm)
        vy_ = f32(vy_ / v_norm)
        vz_ = f32(vz_ / v_norm)
        wx = f32(f32(ay * vz_) - f32(az * vy_))
        wy = f32(f32(az * vx_) - f32(ax * vz_))
        wz = f32(f32(ax * vy_) - f32(ay * vx_))
        f2 = dot3f(vx_, vy_, vz_, bx, by, bz)
        f1 = f32(math.atan2(dot3f(wx, wy, wz, bx, by, bz), dot3f(ax, ay, az, bx, by, bz)))
        out[_f_bin(f1)] = f32(out[_f_bin(f1)] + incr)
        out[N_BINS_F + _f_bin(f2)] = f32(out[N_BINS_F + _f_bin(f2)] + incr)
        out[2 * N_BINS_F + _f_bin(f3)] = f32(out[2 * N_BINS_F + _f_bin(f3)] + incr)
    # viewpoint component: d_vp = (v - c) as a 4-vector (w = 0 - 1), normalised
    ex = f32(vx - cx)
    ey = f32(vy - cy)
    ez = f32(vz - cz)
    ew = f32(-1.0)
    sq = f32(f32(f32(ex * ex) + f32(ez * ez)) + f32(f32(ey * ey) + f32(ew * ew)))
    if sq > 0.0:
        norm = f32(math.sqrt(sq))
        ex = f32(ex / norm)
        ey = f32(ey / norm)
        ez = f32(ez / norm)
    vp_incr = f32(100.0 / np.float64(n))
    base = 4 * N_BINS_F
    for i in range(n):
        alpha = (np.float64(dot3f(normals[i, 0], normals[i, 1], normals[i, 2], ex, ey, ez)) + 1.0) * 0.5
        if alpha != alpha:
            k = N_BINS_VP - 1
        else:
            k = int(min(max(math.floor(alpha * N_BINS_VP), 0.0), N_BINS_VP - 1))
        out[base + k] = f32(out[base + k] + vp_incr)


def vfh(cloud: PointCloud, normals=None, *, viewpoint=(0.0, 0.0, 0.0), normal_radius: float = 0.01) -> np.ndarray:
    """VFH of a whole view (PCL ``VFHEstimation``, default settings).

    Parameters
    ----------
    cloud : PointCloud
        The object's points, metres (non-finite points are dropped).
    normals : array of shape (n_points, 3), optional
        Unit normals of the points (the cloud's own, else estimated over ``normal_radius``).
    viewpoint : 3 floats, default (0, 0, 0)
        The sensor's position, metres (PCL's default).

    Returns
    -------
    ndarray of shape (308,), float32
        f1, f2, f3 and f4 (45 bins each, f4 all zero) and the viewpoint component (128 bins).
        NaN everywhere for fewer than 2 points or no finite normal.
    """
    from ..normals import estimate_normals

    cloud = as_cloud(cloud, "vfh")
    if normals is None:
        normals = cloud.normals if cloud.normals is not None else estimate_normals(cloud, normal_radius)[0]
    normals = np.asarray(normals, dtype=np.float32)
    if normals.shape != (len(cloud), 3):
        raise ValueError(f"vfh: normals must have shape ({len(cloud)}, 3), got {normals.shape}")
    finite = np.isfinite(cloud.xyz).all(axis=1)
    pts = np.ascontiguousarray(cloud.xyz[finite], dtype=np.float32)
    nrm = np.ascontiguousarray(normals[finite], dtype=np.float32)
    out = np.zeros(VFH_LENGTH, np.float32)
    if len(pts) < 2 or not np.isfinite(nrm).all(axis=1).any():
        return np.full(VFH_LENGTH, np.nan, np.float32)
    vp = np.asarray(viewpoint, dtype=np.float32)
    vfh_kernel(pts, nrm, vp[0], vp[1], vp[2], out)
    return out
