"""Column-wise minimum, maximum and mean of a point array, its rows by index, and the inverse of
``np.unique`` on small keys.

numpy reduces a C-ordered (n, 3) array along axis 0 one row at a time; reducing each column alone
takes a twentieth of the time on a 640x480 frame. The results are the same (a minimum is exact).
"""

from __future__ import annotations

import numpy as np

__all__ = ["column_min", "column_max", "column_mean", "take_rows", "unique_inverse"]


def column_min(a: np.ndarray) -> np.ndarray:
    """``a.min(axis=0)`` of a 2-d array (n, d), n >= 1, as an array (d,) of ``a``'s dtype."""
    return np.array([a[:, k].min() for k in range(a.shape[1])], dtype=a.dtype)


def column_max(a: np.ndarray) -> np.ndarray:
    """``a.max(axis=0)`` of a 2-d array (n, d), n >= 1, as an array (d,) of ``a``'s dtype."""
    return np.array([a[:, k].max() for k in range(a.shape[1])], dtype=a.dtype)


def column_mean(a: np.ndarray, rows: np.ndarray | None = None) -> np.ndarray:
    """``a[rows].mean(axis=0, dtype=np.float64)`` of a 2-d array (n, d) (all rows when None), as an
    array (d,) of float64; each column summed pairwise, as numpy sums one column (the last digits
    may differ from the row-at-a-time sum)."""
    if rows is None:
        return np.array([a[:, k].mean(dtype=np.float64) for k in range(a.shape[1])])
    return np.array([a[rows, k].mean(dtype=np.float64) for k in range(a.shape[1])])


def take_rows(a: np.ndarray, indices: np.ndarray) -> np.ndarray:
    """``a[indices]`` of an array (n, ...) and integer indices (m,): ``np.take`` along axis 0, several
    times faster than numpy's fancy indexing of the rows of an (n, 3) array (307,200 rows: 3 ms
    against 16)."""
    return np.take(a, indices, axis=0)


def unique_inverse(keys: np.ndarray, size: int | None = None) -> tuple[np.ndarray, np.ndarray]:
    """``np.unique(keys, return_inverse=True, return_counts=True)[1:]`` for non-negative integer
    ``keys`` (n,): each key's rank among the distinct keys (ascending) and each distinct key's count.

    When the keys are below ``size`` (default: their maximum + 1) and ``size`` is at most a few
    times ``n``, they are counted instead of sorted (linear time); otherwise ``np.unique`` sorts.
    """
    keys = np.asarray(keys)
    if not len(keys):
        return np.empty(0, np.int64), np.empty(0, np.int64)
    size = int(keys.max()) + 1 if size is None else int(size)
    if size > 4 * len(keys) + 4096:
        _, inverse, counts = np.unique(keys, return_inverse=True, return_counts=True)
        return inverse.astype(np.int64, copy=False), counts.astype(np.int64, copy=False)
    counts = np.bincount(keys, minlength=size)
    present = np.flatnonzero(counts)
    rank = np.zeros(size, np.int64)
    rank[present] = np.arange(len(present))
    return rank[keys], counts[present].astype(np.int64, copy=False)
