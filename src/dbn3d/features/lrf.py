"""SHOT local reference frames (Tombari, Salti, Di Stefano, ECCV 2010; PCL 1.13
``SHOTLocalReferenceFrameEstimation``).

For a keypoint p and the surface points q_i within the support radius R (points equal to p
excluded): M = sum_i (R - |q_i - p|) (q_i - p)(q_i - p)^T / sum_i (R - |q_i - p|); x is the
eigenvector of the largest eigenvalue, z of the smallest, each made to point to where most
neighbours lie (ties broken on the 5 neighbours around the median distance, as PCL does), and
y = z x x. Fewer than 5 neighbours give a NaN frame.
"""

from __future__ import annotations

import numpy as np

from .._validation import check_radius, keypoint_array, surface_points
from ..cloud import PointCloud, as_cloud
from ..search import RadiusSearch, squared_radius
from ._kernels import lrf_kernel

__all__ = ["shot_lrf"]


def _surface_search(surface: PointCloud, radius: float, search: RadiusSearch | None, where: str):
    """The finite surface points, their mask, and a search over them."""
    xyz, finite = surface_points(surface, where)
    pts = xyz if finite.all() else xyz[finite]
    if search is None:
        search = RadiusSearch(pts, radius)
    elif search.n_points != len(pts):
        raise ValueError(f"{where}: search was built over a different point set")
    return pts, finite, search


def shot_lrf(surface: PointCloud, keypoints, radius: float, *, search: RadiusSearch | None = None) -> np.ndarray:
    """Local reference frame of each keypoint over the surface within ``radius``.

    Parameters
    ----------
    surface : PointCloud
        The points used as neighbours (NaN points are ignored).
    keypoints : array-like of shape (n_keypoints, 3) or PointCloud
        Positions in metres; they need not be points of the surface.
    radius : float
        Support radius in metres.
    search : RadiusSearch, optional
        A search over the surface's finite points, to share with the descriptor.

    Returns
    -------
    ndarray of shape (n_keypoints, 3, 3), float32
        Rows are the x, y and z axes; all NaN where the frame is undefined.
    """
    radius = check_radius(radius, "radius")
    kps = keypoint_array(keypoints, "shot_lrf")
    frames = np.full((len(kps), 3, 3), np.nan, dtype=np.float32)
    surface = as_cloud(surface, "shot_lrf")
    if len(kps) == 0 or len(surface) == 0:
        return frames
    pts, _, search = _surface_search(surface, radius, search, "shot_lrf")
    if len(pts) == 0:
        return frames
    lrf_kernel(kps, radius, squared_radius(radius), search.ring(radius), *search.grid(), frames)
    return frames
