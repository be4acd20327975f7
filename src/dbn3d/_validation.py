"""Argument checks shared by the public algorithm functions."""

from __future__ import annotations

import math

import numpy as np

from .cloud import PointCloud, as_cloud


def is_number(v) -> bool:
    """Whether ``v`` is a finite int or float (not a bool)."""
    return isinstance(v, int | float) and not isinstance(v, bool) and bool(np.isfinite(v))


def is_count(v) -> bool:
    """Whether ``v`` is an int >= 1 (not a bool)."""
    return isinstance(v, int) and not isinstance(v, bool) and v >= 1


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


def class_noun(task: str, n: int) -> str:
    """The word for ``n`` classes of ``task``: ``class`` / ``classes``, ``category`` / ``categories``,
    ``instance`` / ``instances``: how every error counts classes."""
    return task if n == 1 else {"class": "classes", "category": "categories"}.get(task, task + "s")


def shown_names(names) -> str:
    """The first five of ``names``, comma-separated, and how many more: how an error lists classes."""
    names = [str(n) for n in names]
    return ", ".join(names[:5]) + (f" and {len(names) - 5} more" if len(names) > 5 else "")


def check_training_classes(labels, *, task: str = "class", where: str = "", model: str = "a model") -> None:
    """ValueError when the training ``labels`` hold fewer than two classes (of ``task``: ``"instance"``
    or ``"category"``), naming ``where`` (a store and its split) when given: nothing can be learnt."""
    kinds = np.unique(np.asarray(labels))
    if len(kinds) >= 2:
        return
    names = f" ({shown_names(kinds)})" if len(kinds) else ""
    raise ValueError(f"{where}{': ' if where else ''}{len(labels)} training views of {len(kinds)} "
                     f"{class_noun(task, len(kinds))}{names}; "
                     f"{model} needs views of two or more")


def warn_single_view_classes(labels) -> None:
    """A warning naming the classes taught from a single view: one view of an object is one
    side of it, and its class may claim any object that looks like that side."""
    classes, counts = np.unique(labels, return_counts=True)
    single = classes[counts == 1]
    if len(single):
        import warnings

        from .errors import Dbn3dWarning

        warnings.warn(f"{len(single)} of {len(classes)} classes have a single training view ({shown_names(single)}): "
                      "a class taught from one view knows one side of its object; teach it from several views",
                      Dbn3dWarning, stacklevel=3)
