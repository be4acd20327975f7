"""A whole-view descriptor made of the view's keypoint descriptors: their pooled statistics.

The mean (and spread) of a view's local descriptors is the oldest way to describe an image or a
cloud by its local features as one vector ("average pooling" of a bag of features; Csurka et
al., "Visual categorization with bags of keypoints", ECCV workshops 2004; Boureau, Ponce and
LeCun, "A theoretical analysis of feature pooling in visual recognition", ICML 2010). Each
histogram is square-rooted first (the Hellinger map, Arandjelovic and Zisserman, "Three things
everyone should know to improve object retrieval", CVPR 2012), as the DBN's inputs are.
"""

from __future__ import annotations

import numpy as np


def keypoint_statistics(descriptors, columns: slice = slice(None)) -> np.ndarray:
    """Mean and standard deviation over a view's keypoints of their square-rooted descriptors.

    Parameters
    ----------
    descriptors : array_like of shape (n_keypoints, D)
        One view's keypoint descriptors (SHOT: 352 histogram values, unit norm); rows with a NaN
        (an undefined descriptor) are left out.
    columns : slice, default=all
        The columns pooled (CSHOT: its SHOT part, ``LocalDescriptor.shape_columns()``).

    Returns
    -------
    ndarray of shape (2 d,), float32
        ``[mean_i s(x_i), std_i s(x_i)]`` with ``s(x) = sign(x) sqrt(|x|)`` elementwise and ``d``
        the number of columns pooled; all NaN for a view without a (defined) descriptor.
    """
    X = np.asarray(descriptors, dtype=np.float64)
    if X.ndim != 2:
        raise ValueError(f"descriptors must be (n, D), got shape {X.shape}")
    X = X[:, columns]
    X = X[np.isfinite(X).all(axis=1)]
    if len(X) == 0:
        return np.full(2 * X.shape[1], np.nan, dtype=np.float32)
    S = np.sign(X) * np.sqrt(np.abs(X))
    return np.concatenate([S.mean(axis=0), S.std(axis=0)]).astype(np.float32)
