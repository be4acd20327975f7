"""Numba kernels of :mod:`dbn3d.keypoints.sift` (PCL 1.13 ``keypoints/impl/sift_keypoint.hpp``)."""

from __future__ import annotations

import numba as nb
import numpy as np

from ..search import query_cell, row_range, sqdist


@nb.njit(cache=True, error_model="numpy", parallel=True)
def dog_kernel(q, values, scales, r2, pts, order, cell_keys, cell_start, origin, cell, dims, dog):
    """Difference of Gaussians of ``values`` at every point (``computeScaleSpace``).

    For each scale sigma: the Gaussian-weighted mean of the values of the neighbours within
    3 sigma (``d2 <= 9 sigma^2``), float32 arithmetic as PCL. PCL sums in increasing distance;
    here each neighbour is visited once, in grid order, and added to every scale that covers
    it: the same terms, summed in another order (agreement to float rounding, ~1e-7).
    """
    n = q.shape[0]
    n_scales = scales.shape[0]
    n_chunks = (n + 63) // 64
    for c in nb.prange(n_chunks):
        sigma_sqr = np.empty(n_scales, dtype=np.float32)
        limit = np.empty(n_scales, dtype=np.float32)
        num = np.empty(n_scales, dtype=np.float32)
        den = np.empty(n_scales, dtype=np.float32)
        for s_i in range(n_scales):
            sigma_sqr[s_i] = nb.float32(scales[s_i] * scales[s_i])
            limit[s_i] = nb.float32(nb.float32(9.0) * sigma_sqr[s_i])
        for i in range(c * 64, min(n, (c + 1) * 64)):
            qx, qy, qz = q[i, 0], q[i, 1], q[i, 2]
            cx, cy, cz = query_cell(qx, qy, qz, origin, cell)
            num[:] = 0
            den[:] = 0
            for iz in range(cz - 1, cz + 2):
                for iy in range(cy - 1, cy + 2):
                    s, e = row_range(cell_keys, cell_start, dims, cx, iy, iz, 1)
                    for j in range(s, e):
                        d2 = sqdist(pts[j, 0], pts[j, 1], pts[j, 2], qx, qy, qz)
                        if d2 >= r2:
                            continue
                        v = values[order[j]]
                        for s_i in range(n_scales - 1, -1, -1):  # limits shrink with s_i
                            if d2 > limit[s_i]:
                                break
                            w = np.exp(nb.float32(nb.float32(nb.float32(-0.5) * d2) / sigma_sqr[s_i]))
                            num[s_i] = nb.float32(num[s_i] + nb.float32(v * w))
                            den[s_i] = nb.float32(den[s_i] + w)
            response = nb.float32(num[0] / den[0])
            for s_i in range(1, n_scales):
                previous = response
                response = nb.float32(num[s_i] / den[s_i])
                dog[i, s_i - 1] = nb.float32(response - previous)


@nb.njit(cache=True, error_model="numpy", parallel=True)
def extrema_kernel(dog, nn, min_contrast, is_extremum):
    """Scale-space extrema over the 25 nearest neighbours and the adjacent scales
    (``findScaleSpaceExtrema``): strict beyond, equal to the extreme within the scale."""
    n, n_dog = dog.shape
    k = nn.shape[1]
    for i in nb.prange(n):
        mins = np.empty(n_dog, dtype=np.float32)
        maxs = np.empty(n_dog, dtype=np.float32)
        for s in range(n_dog):
            lo = np.float32(3.4028235e38)
            hi = np.float32(-3.4028235e38)
            for t in range(k):
                d = dog[nn[i, t], s]
                lo = min(lo, d)
                hi = max(hi, d)
            mins[s] = lo
            maxs[s] = hi
        for s in range(1, n_dog - 1):
            val = dog[i, s]
            if abs(val) >= min_contrast:
                if val == mins[s] and val < mins[s - 1] and val < mins[s + 1]:
                    is_extremum[i, s] = True
                elif val == maxs[s] and val > maxs[s - 1] and val > maxs[s + 1]:
                    is_extremum[i, s] = True
