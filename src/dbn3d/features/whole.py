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
* :func:`colour_shape`: both, 172 values (the default global descriptor).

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

import numpy as np

from ..cloud import PointCloud, as_cloud
from .shot import _lab

__all__ = ["lab_histogram", "shape_statistics", "colour_shape", "LAB_HISTOGRAM_LENGTH",
           "SHAPE_STATISTICS_LENGTH", "COLOUR_SHAPE_LENGTH"]

LAB_BINS = (4, 6, 6)
LAB_RANGE = ((0.0, 1.0), (-0.6, 0.6), (-0.6, 0.6))  # normalised L, a, b; values outside go to the end bins
D2_BINS = 16
D2_MAX = 0.4  # metres: a tabletop object's diameter; longer pairs fall in the last bin
D2_PAIRS = 4096
LAB_HISTOGRAM_LENGTH = int(np.prod(LAB_BINS)) + 6
SHAPE_STATISTICS_LENGTH = 6 + D2_BINS
COLOUR_SHAPE_LENGTH = LAB_HISTOGRAM_LENGTH + SHAPE_STATISTICS_LENGTH


def _finite_xyz(cloud: PointCloud) -> tuple[np.ndarray, np.ndarray]:
    mask = np.isfinite(cloud.xyz).all(axis=1)
    return np.asarray(cloud.xyz[mask], dtype=np.float64), mask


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
    cloud = as_cloud(cloud, "lab_histogram")
    if not cloud.has_color:
        raise ValueError("lab_histogram needs colour; this cloud has none")
    _, mask = _finite_xyz(cloud)
    rgb = np.ascontiguousarray(cloud.rgb[mask])
    if len(rgb) == 0:
        return np.full(LAB_HISTOGRAM_LENGTH, np.nan, np.float32)
    lab = _lab(rgb, "clamp").astype(np.float64)
    index = np.zeros(len(lab), np.int64)
    for axis, (bins, (lo, hi)) in enumerate(zip(LAB_BINS, LAB_RANGE, strict=True)):
        k = np.clip(((lab[:, axis] - lo) / (hi - lo) * bins).astype(np.int64), 0, bins - 1)
        index = index * bins + k
    hist = np.bincount(index, minlength=int(np.prod(LAB_BINS))) / len(lab)
    return np.concatenate([np.sqrt(hist), lab.mean(axis=0), lab.std(axis=0)]).astype(np.float32)


def shape_statistics(cloud: PointCloud) -> np.ndarray:
    """Size and shape of a view in metres.

    Returns
    -------
    ndarray of shape (22,), float32
        sqrt of the covariance eigenvalues (3, m, largest first), the 2-98 % extents along the
        principal axes (3, m), and the square-rooted D2 histogram (16 bins over 0-0.4 m).
        NaN everywhere for fewer than 3 points.
    """
    cloud = as_cloud(cloud, "shape_statistics")
    xyz, _ = _finite_xyz(cloud)
    if len(xyz) < 3:
        return np.full(SHAPE_STATISTICS_LENGTH, np.nan, np.float32)
    centred = xyz - xyz.mean(axis=0)
    evals, evecs = np.linalg.eigh(centred.T @ centred / len(xyz))
    order = np.argsort(evals)[::-1]
    evals, evecs = np.maximum(evals[order], 0.0), evecs[:, order]
    proj = centred @ evecs
    lo, hi = np.percentile(proj, [2.0, 98.0], axis=0)
    i, j = np.random.default_rng(len(xyz)).integers(0, len(xyz), (2, D2_PAIRS))
    diff = xyz[i] - xyz[j]
    d = np.sqrt(np.einsum("ij,ij->i", diff, diff))
    k = np.minimum((d / D2_MAX * D2_BINS).astype(np.int64), D2_BINS - 1)
    d2 = np.bincount(k, minlength=D2_BINS) / D2_PAIRS
    return np.concatenate([np.sqrt(evals), hi - lo, np.sqrt(d2)]).astype(np.float32)


def colour_shape(cloud: PointCloud) -> np.ndarray:
    """:func:`lab_histogram` and :func:`shape_statistics` of a view, (172,) float32."""
    return np.concatenate([lab_histogram(cloud), shape_statistics(cloud)])
