"""Keypoint detectors: 3D SIFT (PCL semantics), uniform sampling, voxel centroids."""

from .sift import sift_keypoints
from .uniform import uniform_keypoints, voxel_keypoints

__all__ = ["sift_keypoints", "uniform_keypoints", "voxel_keypoints"]
