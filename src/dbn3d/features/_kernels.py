"""Numba kernels of :mod:`dbn3d.features` (SHOT frames and descriptors).

Each kernel walks the shared :class:`~dbn3d.search.RadiusSearch` grid in place, one keypoint
per loop iteration (``prange``), with per-chunk scratch buffers: no neighbour list is stored.
Arithmetic follows PCL 1.13 (``features/impl/shot_lrf.hpp``, ``features/impl/shot.hpp``)
operation by operation where the precision matters: float32 dot products summed as Eigen's
SSE reduction does, float64 for the bin coordinates.
"""

from __future__ import annotations

import math

import numba as nb
import numpy as np

from .._linalg import eigh3
from ..search import count_within, query_cell, row_range, sqdist

_CHUNK = 16
NAN = np.float32(np.nan)

PST_RAD_45 = 0.78539816339744830961566084581988
PST_RAD_90 = 1.5707963267948966192313216916398
PST_RAD_135 = 2.3561944901923449288469825374596
PST_RAD_PI_7_8 = 2.7488935718910690836548129603691
N_SECTORS = 32  # 8 azimuth x 2 elevation x 2 radial
MAX_ANGULAR_SECTORS = 32
N_SHAPE_BINS = 10
N_COLOR_BINS = 30


@nb.njit(cache=True, error_model="numpy", inline="always")
def dot3f(ax, ay, az, bx, by, bz):
    """float32 dot product summed as Eigen's 4-wide reduction: (x*x' + z*z') + y*y'."""
    return nb.float32(nb.float32(nb.float32(ax * bx) + nb.float32(az * bz)) + nb.float32(ay * by))


# ----------------------------------------------------------------------------- LRF
@nb.njit(cache=True, error_model="numpy", nogil=True)
def _lrf_neighbours(qx, qy, qz, r2, ring, pts, cell_keys, cell_start, origin, cell, dims, buf):
    """Neighbours of a keypoint other than itself, as rows (dx, dy, dz, d2) of ``buf`` (grid
    order); returns their number, which may exceed the buffer (then only a count)."""
    cx, cy, cz = query_cell(qx, qy, qz, origin, cell)
    cap = buf.shape[0]
    m = 0
    for iz in range(cz - ring, cz + ring + 1):
        for iy in range(cy - ring, cy + ring + 1):
            s, e = row_range(cell_keys, cell_start, dims, cx, iy, iz, ring)
            for j in range(s, e):
                px, py, pz = pts[j, 0], pts[j, 1], pts[j, 2]
                d2 = sqdist(px, py, pz, qx, qy, qz)
                if d2 >= r2 or (px == qx and py == qy and pz == qz):
                    continue
                if m < cap:
                    buf[m, 0] = np.float64(nb.float32(px - qx))
                    buf[m, 1] = np.float64(nb.float32(py - qy))
                    buf[m, 2] = np.float64(nb.float32(pz - qz))
                    buf[m, 3] = np.float64(d2)
                m += 1
    return m


@nb.njit(cache=True, error_model="numpy", nogil=True)
def _disambiguate(buf, m, ax0, ax1, ax2, plus):
    """PCL's sign rule: point the axis to where most neighbours lie; on a tie, look at the
    5 neighbours around the median distance."""
    plus = 2 * plus - m
    if plus == 0:
        order = np.argsort(buf[:m, 3], kind="mergesort")
        med = m // 2
        for t in range(-2, 3):
            row = order[med - t]
            if buf[row, 0] * ax0 + buf[row, 1] * ax1 + buf[row, 2] * ax2 > 0:
                plus += 1
        if plus < 3:
            return -ax0, -ax1, -ax2
        return ax0, ax1, ax2
    if plus < 0:
        return -ax0, -ax1, -ax2
    return ax0, ax1, ax2


@nb.njit(cache=True, error_model="numpy", nogil=True)
def _lrf_one(k, kps, radius, r2, ring, pts, cell_keys, cell_start, origin, cell, dims, buf, a, w, v, frames):
    """Frame of keypoint k; returns 0, or the buffer capacity it needs."""
    qx, qy, qz = kps[k, 0], kps[k, 1], kps[k, 2]
    m = _lrf_neighbours(qx, qy, qz, r2, ring, pts, cell_keys, cell_start, origin, cell, dims, buf)
    if m > buf.shape[0]:
        return m
    if m < 5:
        frames[k, :, :] = NAN
        return 0
    c00 = c01 = c02 = c11 = c12 = c22 = 0.0
    total = 0.0
    for i in range(m):
        dx, dy, dz = buf[i, 0], buf[i, 1], buf[i, 2]
        wgt = radius - math.sqrt(buf[i, 3])
        c00 += wgt * dx * dx
        c01 += wgt * dx * dy
        c02 += wgt * dx * dz
        c11 += wgt * dy * dy
        c12 += wgt * dy * dz
        c22 += wgt * dz * dz
        total += wgt
    a[0, 0] = c00 / total
    a[0, 1] = a[1, 0] = c01 / total
    a[0, 2] = a[2, 0] = c02 / total
    a[1, 1] = c11 / total
    a[1, 2] = a[2, 1] = c12 / total
    a[2, 2] = c22 / total
    eigh3(a, w, v)
    if not (math.isfinite(w[0]) and math.isfinite(w[1]) and math.isfinite(w[2])):
        frames[k, :, :] = NAN
        return 0
    x0, x1, x2 = v[0, 2], v[1, 2], v[2, 2]  # largest eigenvalue: x axis
    z0, z1, z2 = v[0, 0], v[1, 0], v[2, 0]  # smallest: z axis (normal)
    plus_x = 0
    plus_z = 0
    for i in range(m):
        if buf[i, 0] * x0 + buf[i, 1] * x1 + buf[i, 2] * x2 >= 0:
            plus_x += 1
        if buf[i, 0] * z0 + buf[i, 1] * z1 + buf[i, 2] * z2 >= 0:
            plus_z += 1
    x0, x1, x2 = _disambiguate(buf, m, x0, x1, x2, plus_x)
    z0, z1, z2 = _disambiguate(buf, m, z0, z1, z2, plus_z)
    fx0, fx1, fx2 = nb.float32(x0), nb.float32(x1), nb.float32(x2)
    fz0, fz1, fz2 = nb.float32(z0), nb.float32(z1), nb.float32(z2)
    frames[k, 0, 0], frames[k, 0, 1], frames[k, 0, 2] = fx0, fx1, fx2
    frames[k, 2, 0], frames[k, 2, 1], frames[k, 2, 2] = fz0, fz1, fz2
    # y = z x x, in float32
    frames[k, 1, 0] = nb.float32(nb.float32(fz1 * fx2) - nb.float32(fz2 * fx1))
    frames[k, 1, 1] = nb.float32(nb.float32(fz2 * fx0) - nb.float32(fz0 * fx2))
    frames[k, 1, 2] = nb.float32(nb.float32(fz0 * fx1) - nb.float32(fz1 * fx0))
    return 0


@nb.njit(cache=True, error_model="numpy", parallel=True)
def lrf_kernel(kps, radius, r2, ring, pts, order, cell_keys, cell_start, origin, cell, dims, frames):
    """SHOT local reference frames (PCL ``SHOTLocalReferenceFrameEstimation::getLocalRF``).

    ``frames[k]`` rows are the x, y, z axes; NaN where fewer than 5 neighbours differ from the
    keypoint. One grid walk per keypoint gathers its neighbours into a per-chunk buffer.
    """
    n = kps.shape[0]
    n_chunks = (n + _CHUNK - 1) // _CHUNK
    for c in nb.prange(n_chunks):
        a = np.empty((3, 3))
        w = np.empty(3)
        v = np.empty((3, 3))
        buf = np.empty((4096, 4))
        for k in range(c * _CHUNK, min(n, (c + 1) * _CHUNK)):
            need = _lrf_one(k, kps, radius, r2, ring, pts, cell_keys, cell_start, origin, cell, dims,
                            buf, a, w, v, frames)
            while need > 0:  # a dense neighbourhood: retry with room enough
                need = _lrf_one(k, kps, radius, r2, ring, pts, cell_keys, cell_start, origin, cell, dims,
                                np.empty((need, 4)), a, w, v, frames)


# ------------------------------------------------------------------------ colour
@nb.njit(cache=True, error_model="numpy")
def rgb_to_lab(r, g, b, srgb_lut, xyz_lut):
    """PCL's ``SHOTColorEstimation::RGB2CIELAB`` (float32 tables, D65), normalised L, a, b."""
    fr = srgb_lut[r]
    fg = srgb_lut[g]
    fb = srgb_lut[b]
    x = nb.float32(nb.float32(nb.float32(fr * nb.float32(0.412453)) + nb.float32(fg * nb.float32(0.357580)))
                   + nb.float32(fb * nb.float32(0.180423)))
    y = nb.float32(nb.float32(nb.float32(fr * nb.float32(0.212671)) + nb.float32(fg * nb.float32(0.715160)))
                   + nb.float32(fb * nb.float32(0.072169)))
    z = nb.float32(nb.float32(nb.float32(fr * nb.float32(0.019334)) + nb.float32(fg * nb.float32(0.119193)))
                   + nb.float32(fb * nb.float32(0.950227)))
    vx = nb.float32(x / nb.float32(0.95047))
    vy = y
    vz = nb.float32(z / nb.float32(1.08883))
    # the table has 4001 entries: entry 4000 stands for what PCL reads past its 4000 (see shot.py)
    vx = xyz_lut[min(int(nb.float32(vx * nb.float32(4000.0))), 4000)]
    vy = xyz_lut[min(int(nb.float32(vy * nb.float32(4000.0))), 4000)]
    vz = xyz_lut[min(int(nb.float32(vz * nb.float32(4000.0))), 4000)]
    L = nb.float32(nb.float32(nb.float32(116.0) * vy) - nb.float32(16.0))
    if L > 100:
        L = nb.float32(100.0)
    A = nb.float32(nb.float32(500.0) * nb.float32(vx - vy))
    if A > 120:
        A = nb.float32(120.0)
    elif A < -120:
        A = nb.float32(-120.0)
    B = nb.float32(nb.float32(200.0) * nb.float32(vy - vz))
    if B > 120:
        B = nb.float32(120.0)
    elif B < -120:
        B = nb.float32(-120.0)
    return (nb.float32(L / nb.float32(100.0)), nb.float32(A / nb.float32(120.0)),
            nb.float32(B / nb.float32(120.0)))


@nb.njit(cache=True, error_model="numpy", parallel=True)
def lab_kernel(rgb, srgb_lut, xyz_lut, out):
    """Normalised CIELab of every colour, once per point (the descriptor looks them up)."""
    for i in nb.prange(rgb.shape[0]):
        out[i, 0], out[i, 1], out[i, 2] = rgb_to_lab(rgb[i, 0], rgb[i, 1], rgb[i, 2], srgb_lut, xyz_lut)


# --------------------------------------------------------------------------- SHOT
@nb.njit(cache=True, error_model="numpy")
def _volume(x, y, z, distance, radius1_2):
    """PCL's spatial volume index (0..31) of a neighbour in the frame (x, y, z)."""
    bit4 = 1 if (y > 0 or (y == 0.0 and x < 0)) else 0
    if x > 0 or (x == 0.0 and y > 0):
        bit3 = 1 - bit4
    else:
        bit3 = bit4
    desc_index = ((bit4 << 3) + (bit3 << 2)) << 1
    if x * y > 0 or x == 0.0:
        desc_index += 0 if abs(x) >= abs(y) else 4
    else:
        desc_index += 4 if abs(x) > abs(y) else 0
    desc_index += 1 if z > 0 else 0
    desc_index += 2 if distance > radius1_2 else 0
    return desc_index


@nb.njit(cache=True, error_model="numpy")
def _local_coordinates(px, py, pz, qx, qy, qz, fx0, fx1, fx2, fy0, fy1, fy2, fz0, fz1, fz2):
    """A neighbour's coordinates in the keypoint's frame, float32 dot products widened to
    float64, values below 1e-30 set to 0 (PCL ``interpolateSingleChannel``'s first lines)."""
    dx = nb.float32(px - qx)
    dy = nb.float32(py - qy)
    dz = nb.float32(pz - qz)
    x = np.float64(dot3f(dx, dy, dz, fx0, fx1, fx2))
    y = np.float64(dot3f(dx, dy, dz, fy0, fy1, fy2))
    z = np.float64(dot3f(dx, dy, dz, fz0, fz1, fz2))
    return (0.0 if abs(x) < 1e-30 else x), (0.0 if abs(y) < 1e-30 else y), (0.0 if abs(z) < 1e-30 else z)


@nb.njit(cache=True, error_model="numpy")
def _clip_unit(v, lo):
    return max(lo, min(v, 1.0))


@nb.njit(cache=True, error_model="numpy")
def _colour_distance(l_ref, a_ref, b_ref, lum, ca, cb):
    """PCL's CIELab distance of a neighbour's colour to the keypoint's, float32, in [0, 1]:
    (|dL| + (|da| + |db|) / 2) / 3."""
    d = nb.float32(nb.float32(abs(nb.float32(l_ref - lum))
                              + nb.float32(nb.float32(abs(nb.float32(a_ref - ca)) + abs(nb.float32(b_ref - cb)))
                                           / nb.float32(2.0)))
                   / nb.float32(3.0))
    return _clip_unit(np.float64(d), 0.0)


@nb.njit(cache=True, error_model="numpy")
def _radial(distance, radius):
    """Interpolation between the two shells: (weight added to the own volume, the neighbouring
    volume's offset (+-2, or 0 for none), the value added there)."""
    radius1_2 = radius / 2
    if distance > radius1_2:
        rd = (distance - (radius * 3) / 4) / radius1_2
        if distance > (radius * 3) / 4:
            return 1 - rd, 0, 0.0
        return 1 + rd, -2, -rd
    rd = (distance - radius / 4) / radius1_2
    if distance < radius / 4:
        return 1 + rd, 0, 0.0
    return 1 - rd, 2, rd


@nb.njit(cache=True, error_model="numpy")
def _elevation(z, distance):
    """Interpolation between the upper and lower volumes: as :func:`_radial` (offset +-1)."""
    inclination = math.acos(_clip_unit(z / distance, -1.0))
    if inclination > PST_RAD_90 or (abs(inclination - PST_RAD_90) < 1e-30 and z <= 0):
        idist = (inclination - PST_RAD_135) / PST_RAD_90
        if inclination > PST_RAD_135:
            return 1 - idist, 0, 0.0
        return 1 + idist, 1, -idist
    idist = (inclination - PST_RAD_45) / PST_RAD_90
    if inclination < PST_RAD_45:
        return 1 + idist, 0, 0.0
    return 1 - idist, -1, idist


@nb.njit(cache=True, error_model="numpy")
def _azimuth(x, y, volume):
    """Interpolation between neighbouring azimuth sectors: (weight added to the own volume, the
    neighbouring volume (absolute, -1 for none), the value added there)."""
    if y == 0.0 and x == 0.0:
        return 0.0, -1, 0.0
    sel = volume >> 2
    adist = max(-0.5, min((math.atan2(y, x) - (-PST_RAD_PI_7_8 + PST_RAD_45 * sel)) / PST_RAD_45, 0.5))
    if adist > 0:
        return 1 - adist, (volume + 4) % MAX_ANGULAR_SECTORS, adist
    return 1 + adist, (volume - 4 + MAX_ANGULAR_SECTORS) % MAX_ANGULAR_SECTORS, -adist


@nb.njit(cache=True, error_model="numpy")
def _deposit(row, base, n_bins, volume, value, radial, elevation, azimuth):
    """One channel's share of a neighbour (PCL ``interpolateSingleChannel``): ``value`` in
    [0, n_bins] is the bin coordinate (the normal's cosine for shape, the colour distance for
    colour), spread over the two nearest bins and, by the (weight, offset, value) triples of
    :func:`_radial`, :func:`_elevation`, :func:`_azimuth`, to the neighbouring volumes.
    ``base`` is the channel's first bin in ``row``; every volume has ``n_bins + 1`` bins."""
    step = int(math.floor(value + 0.5))
    frac = value - step
    own = base + volume * (n_bins + 1)
    if frac > 0:  # the next bin, wrapping (step is in 0..n_bins)
        row[own + (step + 1 if step + 1 < n_bins else step + 1 - n_bins)] += nb.float32(frac)
    else:
        row[own + (step - 1 if step >= 1 else n_bins - 1)] -= nb.float32(frac)
    weight = 1.0 - abs(frac)
    weight += radial[0]
    if radial[1] != 0:
        row[base + (volume + radial[1]) * (n_bins + 1) + step] += nb.float32(radial[2])
    weight += elevation[0]
    if elevation[1] != 0:
        row[base + (volume + elevation[1]) * (n_bins + 1) + step] += nb.float32(elevation[2])
    weight += azimuth[0]
    if azimuth[1] >= 0:
        row[base + azimuth[1] * (n_bins + 1) + step] += nb.float32(azimuth[2])
    row[own + step] += nb.float32(weight)


@nb.njit(cache=True, error_model="numpy")
def _normalise(row):
    """Divide by the L2 norm: float32 squares summed in float64 (PCL's Eigen ``norm``)."""
    acc = 0.0
    for d in range(row.shape[0]):
        acc += np.float64(nb.float32(row[d] * row[d]))
    norm = nb.float32(math.sqrt(acc))
    for d in range(row.shape[0]):
        row[d] = row[d] / norm


@nb.njit(cache=True, error_model="numpy", parallel=True)
def shot_kernel(kps, kp_lab, query, grid, normals, lab, frames, use_color, out):
    """SHOT (352) or SHOT-colour (1344) of each keypoint (PCL ``SHOTEstimation`` /
    ``SHOTColorEstimation::computePointSHOT``), one step a helper: the neighbour's frame
    coordinates, its volume (:func:`_volume`), its shape bin (the cosine between its normal
    and the frame's z) and colour bin (:func:`_colour_distance`), and the quadrilinear spread of
    both (:func:`_deposit`); then the L2 normalisation.

    ``query`` is (radius, squared radius, ring) and ``grid`` the search's
    :meth:`~dbn3d.search.RadiusSearch.grid` tuple; ``normals`` and ``lab`` (from
    :func:`lab_kernel`) are in sorted-point order; ``kp_lab`` holds the keypoints' own colours;
    ``frames`` (n, 3, 3) the local reference frames, rows x, y, z."""
    radius, r2, ring = query
    pts, order, cell_keys, cell_start, origin, cell, dims = grid
    n = kps.shape[0]
    colour_base = N_SECTORS * (N_SHAPE_BINS + 1)
    n_chunks = (n + _CHUNK - 1) // _CHUNK
    for c in nb.prange(n_chunks):
        for k in range(c * _CHUNK, min(n, (c + 1) * _CHUNK)):
            row = out[k]
            fx0, fx1, fx2 = frames[k, 0, 0], frames[k, 0, 1], frames[k, 0, 2]
            fy0, fy1, fy2 = frames[k, 1, 0], frames[k, 1, 1], frames[k, 1, 2]
            fz0, fz1, fz2 = frames[k, 2, 0], frames[k, 2, 1], frames[k, 2, 2]
            qx, qy, qz = kps[k, 0], kps[k, 1], kps[k, 2]
            cx, cy, cz = query_cell(qx, qy, qz, origin, cell)
            if not (math.isfinite(fx0) and math.isfinite(fy0) and math.isfinite(fz0)):
                row[:] = NAN
                continue
            # PCL gives NaN when the neighbourhood holds fewer than 5 points
            if count_within(qx, qy, qz, r2, ring, pts, cell_keys, cell_start, origin, cell, dims) < 5:
                row[:] = NAN
                continue
            row[:] = 0
            l_ref = a_ref = b_ref = nb.float32(0.0)
            if use_color:
                l_ref, a_ref, b_ref = kp_lab[k, 0], kp_lab[k, 1], kp_lab[k, 2]
            for iz in range(cz - ring, cz + ring + 1):
                for iy in range(cy - ring, cy + ring + 1):
                    s, e = row_range(cell_keys, cell_start, dims, cx, iy, iz, ring)
                    for j in range(s, e):
                        px, py, pz = pts[j, 0], pts[j, 1], pts[j, 2]
                        d2 = sqdist(px, py, pz, qx, qy, qz)
                        if d2 >= r2:
                            continue
                        nx, ny, nz = normals[j, 0], normals[j, 1], normals[j, 2]
                        if not (math.isfinite(nx) and math.isfinite(ny) and math.isfinite(nz)):
                            continue
                        distance = math.sqrt(np.float64(d2))
                        if abs(distance) < 1e-15:
                            continue
                        x, y, z = _local_coordinates(px, py, pz, qx, qy, qz, fx0, fx1, fx2, fy0, fy1, fy2,
                                                     fz0, fz1, fz2)
                        volume = _volume(x, y, z, distance, radius / 2)
                        radial = _radial(distance, radius)
                        elevation = _elevation(z, distance)
                        azimuth = _azimuth(x, y, volume)
                        cos_normal = _clip_unit(np.float64(dot3f(nx, ny, nz, fz0, fz1, fz2)), -1.0)
                        _deposit(row, 0, N_SHAPE_BINS, volume, ((1.0 + cos_normal) * N_SHAPE_BINS) / 2,
                                 radial, elevation, azimuth)
                        if use_color:
                            cdist = _colour_distance(l_ref, a_ref, b_ref, lab[j, 0], lab[j, 1], lab[j, 2])
                            _deposit(row, colour_base, N_COLOR_BINS, volume, cdist * N_COLOR_BINS,
                                     radial, elevation, azimuth)
            _normalise(row)
