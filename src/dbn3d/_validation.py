"""Argument checks shared by the public algorithm functions."""

from __future__ import annotations

import math

import numpy as np

from .cloud import PointCloud, as_cloud


def check_radius(value, name: str) -> float:
    """A positive finite radius in metres, or ValueError naming the argument."""
    try:
        r = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a positive number (metres), got {value!r}") from None
    if not (r > 0 and math.isfinite(r)):
        raise ValueError(f"{name} must be a positive number (metres), got {value!r}")
    return r


def surface_points(cloud, where: str) -> tuple[np.ndarray, np.ndarray]:
    """(xyz float32 (N, 3), finite mask (N,)) of a PointCloud (or Open3D cloud) argument."""
    cloud = as_cloud(cloud, where)
    return cloud.xyz, cloud.finite_mask()


def keypoint_array(keypoints, where: str) -> np.ndarray:
    """Keypoint positions as a contiguous float32 (K, 3) array (first 3 columns of (K, >=3))."""
    if isinstance(keypoints, PointCloud):
        arr = keypoints.xyz
    else:
        arr = np.asarray(keypoints)
        if arr.dtype.kind not in "iuf":
            raise ValueError(f"{where}: keypoints must be numeric, got dtype {arr.dtype}")
        if arr.size == 0:
            return np.empty((0, 3), dtype=np.float32)
        if arr.ndim != 2 or arr.shape[1] < 3:
            raise ValueError(f"{where}: keypoints must have shape (K, 3), got {arr.shape}")
        arr = arr[:, :3]
    arr = np.ascontiguousarray(arr, dtype=np.float32)
    if not np.isfinite(arr).all():
        raise ValueError(f"{where}: keypoints must be finite")
    return arr


_PLURALS = {"class": "classes", "instance": "instances", "category": "categories"}


def check_training_classes(labels, *, task: str = "class", where: str = "", model: str = "a model") -> None:
    """ValueError when the training ``labels`` hold fewer than two classes (of ``task``: ``"instance"``
    or ``"category"``), naming ``where`` (a store and its split) when given: nothing can be learnt."""
    kinds = np.unique(np.asarray(labels))
    if len(kinds) >= 2:
        return
    noun = task if len(kinds) == 1 else _PLURALS.get(task, task)
    names = f" ({', '.join(map(str, kinds))})" if len(kinds) else ""
    raise ValueError(f"{where}{': ' if where else ''}{len(labels)} training views of {len(kinds)} {noun}{names}; "
                     f"{model} needs views of two or more")
