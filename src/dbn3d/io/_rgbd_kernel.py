"""Numba kernel of :func:`dbn3d.io.rgbd.depth_to_cloud`: a depth image back-projected in one pass."""

from __future__ import annotations

import numba as nb
import numpy as np


@nb.njit(cache=True, nogil=True)
def backproject(depth, valid, offset_u, offset_v, fx, fy, cx, cy, depth_scale, rgb):
    """The points (n, 3) float32, pixels (n, 2) int32 and colours (n, c) uint8 of the ``valid``
    (H, W) pixels of ``depth`` (H, W), in row-major order, with ``depth_to_cloud``'s arithmetic:
    the depth in metres rounded to float32, then x and z in float64 rounded to float32. ``rgb``
    (H, W, c) uint8 is the image the colours come from (c = 0: none)."""
    h, w = depth.shape
    n = 0
    for v in range(h):
        for u in range(w):
            if valid[v, u]:
                n += 1
    xyz = np.empty((n, 3), np.float32)
    pixels = np.empty((n, 2), np.int32)
    c = rgb.shape[2]
    colours = np.empty((n, c), np.uint8)
    k = 0
    for v in range(h):
        for u in range(w):
            if not valid[v, u]:
                continue
            y = np.float64(np.float32(np.float64(depth[v, u]) / depth_scale))
            uu = u + offset_u
            vv = v + offset_v
            xyz[k, 0] = (uu - cx) * y / fx
            xyz[k, 1] = y
            xyz[k, 2] = (cy - vv) * y / fy
            pixels[k, 0] = uu
            pixels[k, 1] = vv
            for a in range(c):
                colours[k, a] = rgb[v, u, a]
            k += 1
    return xyz, pixels, colours
