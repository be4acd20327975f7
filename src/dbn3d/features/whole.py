"""Whole-view (global) descriptors: one row per view, for the view-level half of the Recognizer.

Local SHOT/CSHOT descriptors see a 5 cm patch; what tells two apples or two balls apart is often
the colour and the size of the whole object, which no patch sees. These descriptors give that
half, in metres and PCL's CIELab:

* :func:`lab_histogram`: a 4 x 6 x 6 joint histogram of the points' CIELab colour (PCL's
  normalised L/100, a/120, b/120, the colour space CSHOT uses), square-rooted (Hellinger), plus
  the colour's mean and standard deviation: 150 values;
* :func:`shape_statistics`: the square roots of the covariance eigenvalues and the 2-98 %
  extents along the principal axes (metres, largest first), and the D2 shape distribution of
  Osada et al. (2002) -- the histogram of distances between random point pairs, over 0-0.4 m
  in 16 bins, square-rooted: 22 values;
* :func:`colour_shape`: both, 172 values (the default global descriptor);
* :func:`shape_upright`: :func:`shape_statistics` and how the view stands to the camera's up
  (the cloud's z axis, as in the Washington axes): its flattest axis's up component, turned to
  the camera and weighted by how flat the view is, and its longest axis's, weighted by how long:
  24 values. A lying notebook and a standing cereal box, or an oblate tomato and a round apple,
  have the same sizes and D2 and stand otherwise; a round view's axes, which its noise decides,
  weigh nothing.

Lai et al. (2011), the dataset's own baselines, described views by colour histograms and sizes
in the same spirit. Both are deterministic: D2's pairs come from a generator seeded by the
view's point count.

References
----------
Osada, R., Funkhouser, T., Chazelle, B. and Dobkin, D. (2002). Shape distributions. ACM
Transactions on Graphics 21(4).
Lai, K., Bo, L., Ren, X. and Fox, D. (2011). A large-scale hierarchical multi-view RGB-D
object dataset. ICRA.
"""

from __future__ import annotations

import math

import numba as nb
import numpy as np

from ..cloud import PointCloud, as_cloud
from .shot import _lab

__all__ = ["lab_histogram", "shape_statistics", "colour_shape", "shape_upright", "LAB_HISTOGRAM_LENGTH",
           "SHAPE_STATISTICS_LENGTH", "SHAPE_EXTENTS", "COLOUR_SHAPE_LENGTH", "SHAPE_UPRIGHT_LENGTH"]

LAB_BINS = (4, 6, 6)
LAB_RANGE = ((0.0, 1.0), (-0.6, 0.6), (-0.6, 0.6))  # normalised L, a, b; values outside go to the end bins
D2_BINS = 16
D2_MAX = 0.4  # metres: a tabletop object's diameter; longer pairs fall in the last bin
D2_PAIRS = 4096
LAB_HISTOGRAM_LENGTH = int(np.prod(LAB_BINS)) + 6
SHAPE_EXTENTS = 3  # the column of the 2-98 % extents in shape_statistics
SHAPE_STATISTICS_LENGTH = 6 + D2_BINS
COLOUR_SHAPE_LENGTH = LAB_HISTOGRAM_LENGTH + SHAPE_STATISTICS_LENGTH
SHAPE_UPRIGHT_LENGTH = SHAPE_STATISTICS_LENGTH + 2


def _finite_xyz(cloud: PointCloud) -> tuple[np.ndarray, np.ndarray]:
    mask = np.isfinite(cloud.xyz).all(axis=1)
    return np.asarray(cloud.xyz[mask], dtype=np.float64), mask


@nb.njit(cache=True, error_model="numpy", nogil=True)
def _lab_histogram_kernel(lab, bins, lo, hi, out):
    """Joint histogram (square-rooted fractions), mean and standard deviation of ``lab`` (n, 3)
    into ``out`` (prod(bins) + 6,), float64 arithmetic as numpy's (truncate, then clip)."""
    n = lab.shape[0]
    n_hist = bins[0] * bins[1] * bins[2]
    out[:] = 0.0
    mean = np.zeros(3)
    for p in range(n):
        index = 0
        for a in range(3):
            v = np.float64(lab[p, a])
            k = int((v - lo[a]) / (hi[a] - lo[a]) * bins[a])
            index = index * bins[a] + min(max(k, 0), bins[a] - 1)
            mean[a] += v
        out[index] += 1.0
    for b in range(n_hist):
        out[b] = math.sqrt(out[b] / n)
    for a in range(3):
        mean[a] /= n
        var = 0.0
        for p in range(n):
            d = np.float64(lab[p, a]) - mean[a]
            var += d * d
        out[n_hist + a] = mean[a]
        out[n_hist + 3 + a] = math.sqrt(var / n)


@nb.njit(cache=True, error_model="numpy", nogil=True)
def _select(a, k):
    """Reorder ``a`` in place so that ``a[k]`` is its k-th smallest value, none before it larger
    and none after it smaller (Hoare's FIND, as in Wirth, "Algorithms + Data Structures =
    Programs", 1976); returns ``a[k]``. numba's ``np.partition`` does the same but takes 10 s
    to compile."""
    lo, hi = 0, a.shape[0] - 1
    while lo < hi:
        pivot = a[k]
        i, j = lo, hi
        while i <= j:
            while a[i] < pivot:
                i += 1
            while pivot < a[j]:
                j -= 1
            if i <= j:
                a[i], a[j] = a[j], a[i]
                i += 1
                j -= 1
        if j < k:
            lo = i
        if k < i:
            hi = j
    return a[k]


@nb.njit(cache=True, error_model="numpy", nogil=True)
def _at(a, virtual):
    """numpy's ``percentile`` method "linear" at ``virtual`` = q (n - 1) of ``a`` (reordered)."""
    n = a.shape[0]
    below = int(math.floor(virtual))
    x = _select(a, below)
    y = x
    if below + 1 < n:  # the next order statistic: the smallest of what lies after a[below]
        y = a[below + 1]
        for p in range(below + 2, n):
            if a[p] < y:
                y = a[p]
    gamma = virtual - below
    diff = y - x
    return y - diff * (1.0 - gamma) if gamma >= 0.5 else x + diff * gamma


@nb.njit(cache=True, error_model="numpy", nogil=True)
def _percentile_range(values, q_lo, q_hi):
    """``percentile(values, q_hi) - percentile(values, q_lo)`` of a 1-d float64 array (numpy's
    method "linear", the same lerp) by selection; ``values`` is reordered."""
    n = values.shape[0]
    return _at(values, q_hi / 100.0 * (n - 1)) - _at(values, q_lo / 100.0 * (n - 1))


@nb.njit(cache=True, error_model="numpy", nogil=True)
def _shape_kernel(centred, axes, xyz, first, second, d2_max, out):
    """2-98 % extents of ``centred`` (n, 3) along ``axes`` (3, 3 columns) into ``out[:3]``, and
    the square-rooted D2 histogram of the pairs (first[i], second[i]) into ``out[3:]``."""
    n = centred.shape[0]
    column = np.empty(n)
    for a in range(3):
        for p in range(n):
            column[p] = centred[p, 0] * axes[0, a] + centred[p, 1] * axes[1, a] + centred[p, 2] * axes[2, a]
        out[a] = _percentile_range(column, 2.0, 98.0)
    n_bins = out.shape[0] - 3
    for b in range(n_bins):
        out[3 + b] = 0.0
    for k in range(first.shape[0]):
        dx = xyz[first[k], 0] - xyz[second[k], 0]
        dy = xyz[first[k], 1] - xyz[second[k], 1]
        dz = xyz[first[k], 2] - xyz[second[k], 2]
        out[3 + min(int(math.sqrt(dx * dx + dy * dy + dz * dz) / d2_max * n_bins), n_bins - 1)] += 1.0
    for b in range(n_bins):
        out[3 + b] = math.sqrt(out[3 + b] / first.shape[0])


_LAB_BINS = np.array(LAB_BINS, np.int64)
_LAB_LO = np.array([r[0] for r in LAB_RANGE])
_LAB_HI = np.array([r[1] for r in LAB_RANGE])


def _lab_part(rgb: np.ndarray) -> np.ndarray:
    if len(rgb) == 0:
        return np.full(LAB_HISTOGRAM_LENGTH, np.nan, np.float32)
    out = np.empty(LAB_HISTOGRAM_LENGTH)
    _lab_histogram_kernel(_lab(np.ascontiguousarray(rgb), "clamp"), _LAB_BINS, _LAB_LO, _LAB_HI, out)
    return out.astype(np.float32)


def _shape_part(xyz: np.ndarray, upright: bool = False) -> np.ndarray:
    length = SHAPE_UPRIGHT_LENGTH if upright else SHAPE_STATISTICS_LENGTH
    if len(xyz) < 3:
        return np.full(length, np.nan, np.float32)
    mean = xyz.mean(axis=0)
    centred = xyz - mean
    evals, evecs = np.linalg.eigh(centred.T @ centred / len(xyz))
    order = np.argsort(evals)[::-1]
    evals, evecs = np.maximum(evals[order], 0.0), np.ascontiguousarray(evecs[:, order])
    first, second = np.random.default_rng(len(xyz)).integers(0, len(xyz), (2, D2_PAIRS))
    out = np.empty(length)
    out[:3] = np.sqrt(evals)
    _shape_kernel(centred, evecs, xyz, first, second, D2_MAX, out[SHAPE_EXTENTS:SHAPE_STATISTICS_LENGTH])
    if upright:
        s1, s2, s3 = out[:3]
        flat = evecs[:, 2] if evecs[:, 2] @ mean <= 0 else -evecs[:, 2]  # turned to the camera at the origin
        out[SHAPE_STATISTICS_LENGTH] = (s2 - s3) / s2 * flat[2] if s2 > 0 else 0.0
        out[SHAPE_STATISTICS_LENGTH + 1] = (s1 - s2) / s1 * abs(evecs[2, 0]) if s1 > 0 else 0.0
    return out.astype(np.float32)


def _coloured(cloud, where: str) -> PointCloud:
    cloud = as_cloud(cloud, where)
    if not cloud.has_color:
        raise ValueError(f"{where} needs colour; this cloud has none")
    return cloud


def lab_histogram(cloud: PointCloud) -> np.ndarray:
    """CIELab colour histogram of a view with the colour's mean and spread.

    Parameters
    ----------
    cloud : PointCloud with colour

    Returns
    -------
    ndarray of shape (150,), float32
        144 square-rooted bin fractions (L in 4 bins, a and b in 6), then mean and standard
        deviation of L, a, b (normalised units). NaN everywhere for a cloud without points.
    """
    cloud = _coloured(cloud, "lab_histogram")
    return _lab_part(cloud.rgb[_finite_xyz(cloud)[1]])


def shape_statistics(cloud: PointCloud) -> np.ndarray:
    """Size and shape of a view in metres.

    Returns
    -------
    ndarray of shape (22,), float32
        sqrt of the covariance eigenvalues (3, m, largest first), the 2-98 % extents along the
        principal axes (3, m), and the square-rooted D2 histogram (16 bins over 0-0.4 m).
        NaN everywhere for fewer than 3 points.
    """
    return _shape_part(_finite_xyz(as_cloud(cloud, "shape_statistics"))[0])


def shape_upright(cloud: PointCloud) -> np.ndarray:
    """:func:`shape_statistics` of a view and how it stands to the camera's up (+z).

    Returns
    -------
    ndarray of shape (24,), float32
        The 22 values of :func:`shape_statistics`; then, with s1 >= s2 >= s3 the standard
        deviations along the principal axes, ``(s2 - s3) / s2`` times the up (z) component of the
        flattest axis turned towards the camera (the origin): near 1 for a surface lying on a table
        under a camera looking down, below 0 for one standing; and ``(s1 - s2) / s1`` times the
        absolute up component of the longest axis. NaN everywhere for fewer than 3 points.
        Orientation-dependent: the cloud must be in axes whose z is the camera's up (the
        Washington axes every RGB-D view is read in: x right, y forward, z up).
    """
    return _shape_part(_finite_xyz(as_cloud(cloud, "shape_upright"))[0], upright=True)


def colour_shape(cloud: PointCloud) -> np.ndarray:
    """:func:`lab_histogram` and :func:`shape_statistics` of a view, (172,) float32."""
    cloud = _coloured(cloud, "colour_shape")
    xyz, mask = _finite_xyz(cloud)
    return np.concatenate([_lab_part(cloud.rgb[mask]), _shape_part(xyz)])


SHADOW_ANGLE = 70.0  # degrees: the veil a Kinect leaves behind a silhouette lies beyond it
SILHOUETTE_POINTS = 2000  # at most this many points estimate the normals of veil_free_silhouette


def veil_free_silhouette(cloud: PointCloud) -> np.ndarray:
    """The two largest 2-98 % extents (metres) along a view's principal axes, without its shadow
    points: the veil of mixed depth pixels a range sensor leaves behind an object's rim
    (:func:`dbn3d.filters.remove_shadow_points` at :data:`SHADOW_ANGLE`, normals of radius 1 cm
    on at most :data:`SILHOUETTE_POINTS` of its points, an even stride of them).

    Returns
    -------
    ndarray of shape (2,), float64
        Largest first; NaN for fewer than 3 points left.
    """
    from ..filters import remove_shadow_points
    from ..normals import estimate_normals

    cloud = as_cloud(cloud, "veil_free_silhouette")
    finite = np.flatnonzero(cloud.finite_mask())
    step = max(1, -(-len(finite) // SILHOUETTE_POINTS))
    sub = cloud.select(finite[::step])
    if len(sub) < 3:
        return np.full(2, np.nan)
    kept = remove_shadow_points(sub, estimate_normals(sub, 0.01, viewpoint=tuple(sub.viewpoint[:3]))[0],
                                max_angle=SHADOW_ANGLE)
    if len(kept) < 3:
        return np.full(2, np.nan)
    extents = np.sort(_shape_part(kept.xyz.astype(np.float64))[SHAPE_EXTENTS:SHAPE_EXTENTS + 3])[::-1]
    return extents[:2].astype(np.float64)
