"""Surface normals and curvature by PCA over a radius neighbourhood (PCL ``NormalEstimation``).

For each point: the covariance of its neighbours within ``radius`` (the point included), the
eigenvector of the smallest eigenvalue as the normal, flipped to face the viewpoint, and the
surface variation ``lambda0 / (lambda0 + lambda1 + lambda2)`` as curvature; NaN where fewer
than 3 neighbours exist. Source of the semantics: PCL 1.13 ``features/normal_3d.h``
(``computePointNormal``, ``flipNormalTowardsViewpoint``). Sums run in float64 about the query
point, which is at least as accurate as PCL's shifted float32 accumulation.
"""

from __future__ import annotations

import numpy as np

from .._validation import check_radius, surface_points
from ..cloud import PointCloud
from ..search import RadiusSearch, squared_radius
from ._kernels import normals_kernel

__all__ = ["estimate_normals"]


def estimate_normals(cloud: PointCloud, radius: float, *, viewpoint=(0.0, 0.0, 0.0),
                     search: RadiusSearch | None = None):
    """Estimate a normal and a curvature at every point of ``cloud``.

    Parameters
    ----------
    cloud : PointCloud
        Positions in metres. Non-finite points get NaN and are never neighbours.
    radius : float
        Neighbourhood radius in metres (PCL ``setRadiusSearch``).
    viewpoint : sequence of 3 floats, default=(0, 0, 0)
        Normals are flipped to point towards it (the sensor origin).
    search : RadiusSearch, optional
        A search structure over the cloud's finite points, to share with later steps.

    Returns
    -------
    normals : ndarray of shape (n_points, 3), float32
        Unit normals, NaN where fewer than 3 neighbours.
    curvature : ndarray of shape (n_points,), float32

    Examples
    --------
    >>> import numpy as np, dbn3d
    >>> xy = np.stack(np.meshgrid(np.arange(10), np.arange(10)), -1).reshape(-1, 2) * 0.01
    >>> plane = dbn3d.PointCloud(np.c_[xy, np.full(100, 1.0)])
    >>> normals, curvature = dbn3d.estimate_normals(plane, 0.03)
    >>> np.round(normals[0], 6).tolist(), float(curvature[0])
    ([0.0, 0.0, -1.0], 0.0)
    """
    radius = check_radius(radius, "radius")
    vp = np.asarray(viewpoint, dtype=np.float64).reshape(-1)
    if vp.shape != (3,) or not np.isfinite(vp).all():
        raise ValueError(f"estimate_normals: viewpoint must be 3 finite numbers, got {viewpoint!r}")
    xyz, finite = surface_points(cloud, "estimate_normals")
    n = len(xyz)
    normals = np.full((n, 3), np.nan, dtype=np.float32)
    curvature = np.full(n, np.nan, dtype=np.float32)
    if n == 0 or not finite.any():
        return normals, curvature
    pts = xyz[finite]
    if search is None:
        search = RadiusSearch(pts, radius)
    elif search.n_points != len(pts):
        raise ValueError("estimate_normals: search was built over a different point set")
    out_n = np.empty((len(pts), 3), dtype=np.float32)
    out_c = np.empty(len(pts), dtype=np.float32)
    normals_kernel(pts, squared_radius(radius), search.ring(radius), vp, *search.grid(), out_n, out_c)
    normals[finite] = out_n
    curvature[finite] = out_c
    return normals, curvature
