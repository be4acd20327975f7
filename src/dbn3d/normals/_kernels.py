"""Numba kernels of :mod:`dbn3d.normals`, beside their wrapper (clean float32 inputs assumed)."""

from __future__ import annotations

import numba as nb
import numpy as np

from .._linalg import eigh3
from ..search import query_cell, row_range, sqdist

_CHUNK = 256


@nb.njit(cache=True, error_model="numpy", parallel=True)
def normals_kernel(q, r2, ring, vp, pts, order, cell_keys, cell_start, origin, cell, dims,
                   normals, curvature):
    """PCA normal and curvature of every query over its radius neighbourhood."""
    n = q.shape[0]
    n_chunks = (n + _CHUNK - 1) // _CHUNK
    for c in nb.prange(n_chunks):
        a = np.empty((3, 3))
        w = np.empty(3)
        v = np.empty((3, 3))
        for i in range(c * _CHUNK, min(n, (c + 1) * _CHUNK)):
            qx, qy, qz = q[i, 0], q[i, 1], q[i, 2]
            cx, cy, cz = query_cell(qx, qy, qz, origin, cell)
            # moments about the query point (a shift that keeps float64 sums accurate)
            cnt = 0
            sx = sy = sz = 0.0
            sxx = sxy = sxz = syy = syz = szz = 0.0
            for iz in range(cz - ring, cz + ring + 1):
                for iy in range(cy - ring, cy + ring + 1):
                    s, e = row_range(cell_keys, cell_start, dims, cx, iy, iz, ring)
                    for j in range(s, e):
                        if sqdist(pts[j, 0], pts[j, 1], pts[j, 2], qx, qy, qz) < r2:
                            dx = np.float64(pts[j, 0]) - qx
                            dy = np.float64(pts[j, 1]) - qy
                            dz = np.float64(pts[j, 2]) - qz
                            cnt += 1
                            sx += dx
                            sy += dy
                            sz += dz
                            sxx += dx * dx
                            sxy += dx * dy
                            sxz += dx * dz
                            syy += dy * dy
                            syz += dy * dz
                            szz += dz * dz
            if cnt < 3:  # PCL: computePointNormal needs 3 neighbours
                normals[i, 0] = normals[i, 1] = normals[i, 2] = np.nan
                curvature[i] = np.nan
                continue
            inv = 1.0 / cnt
            mx, my, mz = sx * inv, sy * inv, sz * inv
            a[0, 0] = sxx * inv - mx * mx
            a[0, 1] = a[1, 0] = sxy * inv - mx * my
            a[0, 2] = a[2, 0] = sxz * inv - mx * mz
            a[1, 1] = syy * inv - my * my
            a[1, 2] = a[2, 1] = syz * inv - my * mz
            a[2, 2] = szz * inv - mz * mz
            trace = a[0, 0] + a[1, 1] + a[2, 2]
            eigh3(a, w, v)
            nx, ny, nz = v[0, 0], v[1, 0], v[2, 0]
            # flipNormalTowardsViewpoint: (vp - p) . n < 0 -> flip
            if (vp[0] - qx) * nx + (vp[1] - qy) * ny + (vp[2] - qz) * nz < 0:
                nx, ny, nz = -nx, -ny, -nz
            normals[i, 0] = nx
            normals[i, 1] = ny
            normals[i, 2] = nz
            curvature[i] = abs(w[0] / trace) if trace != 0.0 else 0.0
