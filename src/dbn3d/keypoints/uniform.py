"""Simple detectors: uniform sampling (PCL ``UniformSampling``) and voxel centroids."""

from __future__ import annotations

import numpy as np

from .._arrays import column_max, column_min
from .._validation import check_radius
from ..cloud import PointCloud, as_cloud
from ..filters import remove_nan, voxel_grid

__all__ = ["uniform_keypoints", "voxel_keypoints"]


def uniform_keypoints(cloud: PointCloud, leaf: float) -> np.ndarray:
    """For every occupied voxel of edge ``leaf``, the cloud point nearest the voxel's centre.

    PCL ``UniformSampling`` semantics (voxel (i, j, k) = floor(p / leaf), output ordered by
    voxel index). Returns an (n_keypoints, 3) float32 array of cloud points.
    """
    leaf = check_radius(leaf, "leaf")
    cloud = as_cloud(cloud, "uniform_keypoints")
    xyz = remove_nan(cloud).xyz
    if len(xyz) == 0:
        return np.empty((0, 3), dtype=np.float32)
    inv = np.float32(1.0) / np.float32(leaf)
    ijk = np.floor(xyz * inv).astype(np.int64)
    ijk -= column_min(ijk)
    div = column_max(ijk) + 1
    idx = ijk[:, 0] + ijk[:, 1] * div[0] + ijk[:, 2] * div[0] * div[1]
    centre = (np.floor(xyz * inv) + np.float32(0.5)) * np.float32(leaf)
    dist = ((xyz - centre) ** 2).sum(axis=1)
    order = np.lexsort((dist, idx))  # by voxel, nearest to the centre first
    first = np.r_[True, idx[order][1:] != idx[order][:-1]]
    return np.ascontiguousarray(xyz[order[first]])


def voxel_keypoints(cloud: PointCloud, leaf: float) -> np.ndarray:
    """Voxel-grid centroids (PCL ``VoxelGrid``) as keypoints, (n_keypoints, 3) float32."""
    return np.ascontiguousarray(voxel_grid(cloud, leaf).xyz)
