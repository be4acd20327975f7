"""Validation splits made from training data only, by the protocols' rule."""

from __future__ import annotations

import numpy as np

__all__ = ["holdout_split"]


def holdout_split(y, groups=None, *, fraction: float = 0.2, rng=None) -> tuple[np.ndarray, np.ndarray]:
    """Indices (train, validation) of samples: one whole group of each class that has two or more.

    Parameters
    ----------
    y : array-like of shape (n,)
        Class of each sample.
    groups : array-like of shape (n,), optional
        Group of each sample: its video for instance tasks, its instance for category tasks,
        so that a held-out group is what a protocol's test set is (a new sequence, a new
        object) and near-duplicate frames never sit on both sides.
    fraction : float, default=0.2
        Without groups, or when no class has two groups: this share of each class's samples
        is held out at random instead.
    rng : numpy Generator, int or None

    Returns
    -------
    train, validation : ndarray of int
    """
    rng = rng if isinstance(rng, np.random.Generator) else np.random.default_rng(rng)
    y = np.asarray(y)
    n = len(y)
    classes = np.unique(y)
    held = np.zeros(n, bool)
    if groups is not None:
        groups = np.asarray(groups)
        if len(groups) != n:
            raise ValueError(f"groups has {len(groups)} entries for {n} samples")
        for c in classes:
            rows = np.flatnonzero(y == c)
            names = np.unique(groups[rows])
            if len(names) >= 2:
                held[rows[groups[rows] == names[rng.integers(len(names))]]] = True
    if not held.any():
        for c in classes:
            rows = np.flatnonzero(y == c)
            n_val = int(round(len(rows) * float(fraction)))
            if len(rows) >= 2 and n_val >= 1:
                held[rng.choice(rows, n_val, replace=False)] = True
    if not held.any() or held.all():
        largest = max((int(np.sum(y == c)) for c in classes), default=0)
        need = next((k for k in range(2, 100_000) if round(k * float(fraction)) >= 1), None)  # the rule above
        need = f"at least {need}" if need else "more"
        raise ValueError(f"too few training samples to hold any out for validation: the largest of the {len(classes)} "
                         f"classes has {largest}, and holding out {fraction:g} of a class needs {need} "
                         "(or two groups of one class)")
    return np.flatnonzero(~held), np.flatnonzero(held)
