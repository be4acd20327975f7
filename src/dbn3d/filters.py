"""Point-cloud filters with PCL semantics: voxel grid, NaN removal, crop box, outlier removal,
and tabletop object segmentation.

Sources: PCL 1.13 ``filters/impl/voxel_grid.hpp`` (voxel indexing, output order, centroids
through ``CentroidPoint``), ``statistical_outlier_removal.hpp``, ``radius_outlier_removal.hpp``,
``sample_consensus`` (plane RANSAC) and ``segmentation/extract_clusters.hpp``.
"""

from __future__ import annotations

import warnings

import numba as nb
import numpy as np

from ._arrays import column_max, column_min, unique_inverse
from ._validation import check_radius
from .cloud import PointCloud, as_cloud
from .errors import Dbn3dWarning
from .orientation import image_up, turn_up  # importable from here too: dbn3d.filters.turn_up
from .search import RadiusSearch

__all__ = ["voxel_grid", "remove_nan", "crop_box", "statistical_outlier_removal",
           "radius_outlier_removal", "segment_object", "fit_plane_ransac", "best_plane_hypothesis", "refine_plane", "euclidean_clusters", "remove_strays",
           "check_object_scale", "remove_shadow_points", "turn_up", "image_up", "MAX_OBJECT_EXTENT"]

MAX_OBJECT_EXTENT = 50.0  # metres: no object a recogniser labels is larger; a larger cloud is in other units


def remove_nan(cloud: PointCloud) -> PointCloud:
    """Drop the points whose x, y or z is not finite (``pcl::removeNaNFromPointCloud``)."""
    cloud = as_cloud(cloud, "remove_nan")
    mask = cloud.finite_mask()
    return cloud if mask.all() and cloud.dense else cloud.select(mask)


def voxel_grid(cloud: PointCloud, leaf: float) -> PointCloud:
    """Down-sample to one point per occupied voxel: the centroid of the points in it.

    PCL ``VoxelGrid`` semantics: voxel (i, j, k) = floor(p * (1 / leaf)) in float32, output in
    increasing voxel index ``i + j * nx + k * nx * ny``; x, y, z, intensity and curvature are
    averaged, colour channels averaged and truncated to integers, normals summed and normalised.

    Parameters
    ----------
    cloud : PointCloud
        Non-finite points are ignored.
    leaf : float
        Voxel edge in metres.

    Returns
    -------
    PointCloud
        Without pixel coordinates (a voxel has no single pixel). If the grid would overflow
        PCL's 32-bit voxel index, PCL's behaviour is kept: a warning and the cloud unchanged.
    """
    cloud = as_cloud(cloud, "voxel_grid")
    leaf = check_radius(leaf, "leaf")
    cloud = remove_nan(cloud)
    n = len(cloud)
    if n == 0:
        return cloud
    with np.errstate(over="ignore", divide="ignore"):
        inv = np.float32(1.0) / np.float32(leaf)  # inf for a leaf below float32's range
    with np.errstate(over="ignore", invalid="ignore"):
        extent = (column_max(cloud.xyz) - column_min(cloud.xyz)) * inv
    if not np.isfinite(extent).all() or \
            float(np.prod(extent.astype(np.float64).astype(np.int64) + 1)) > np.iinfo(np.int32).max:
        warnings.warn(f"voxel_grid: leaf {leaf} is too small for this cloud (voxel index would "
                      "overflow, as PCL reports); returning the cloud unchanged", Dbn3dWarning, stacklevel=2)
        return cloud
    scaled = cloud.xyz * inv
    min_b = np.floor(column_min(scaled)).astype(np.int64)
    div = np.floor(column_max(scaled)).astype(np.int64) - min_b + 1
    ijk = (np.floor(scaled) - min_b.astype(np.float32)).astype(np.int64)
    idx = ijk[:, 0] + ijk[:, 1] * div[0] + ijk[:, 2] * (div[0] * div[1])
    order = np.argsort(idx, kind="stable")
    sorted_idx = idx[order]
    starts = np.flatnonzero(np.r_[True, sorted_idx[1:] != sorted_idx[:-1]])
    counts = np.diff(np.r_[starts, n]).astype(np.float32)

    def mean(values):
        sums = np.add.reduceat(values[order].astype(np.float32), starts, axis=0)
        return (sums / (counts if sums.ndim == 1 else counts[:, None])).astype(np.float32)

    kwargs = {}
    if cloud.rgb is not None:
        kwargs["rgb"] = np.floor(mean(cloud.rgb)).astype(np.uint8)  # static_cast truncation
    if cloud.intensity is not None:
        kwargs["intensity"] = mean(cloud.intensity)
    if cloud.curvature is not None:
        kwargs["curvature"] = mean(cloud.curvature)
    if cloud.normals is not None:
        sums = np.add.reduceat(cloud.normals[order], starts, axis=0)
        norm = np.linalg.norm(sums, axis=1, keepdims=True)
        with np.errstate(invalid="ignore", divide="ignore"):
            kwargs["normals"] = np.where(norm > 0, sums / norm, 0.0).astype(np.float32)
    return PointCloud(mean(cloud.xyz), **kwargs, viewpoint=cloud.viewpoint)


def remove_shadow_points(cloud: PointCloud, normals: np.ndarray | None = None, *, max_angle: float = 70.0,
                         negative: bool = False) -> PointCloud:
    """Drop the points seen at a grazing angle: the veil of mixed depth pixels a range sensor
    leaves behind an object's silhouette, a surface stretched along the rays (PCL ``ShadowPoints``).

    A point is a shadow point when the angle between its normal and the ray from the cloud's
    viewpoint (``cloud.viewpoint[:3]``, the sensor origin) exceeds ``max_angle``. PCL keeps a
    point when ``|n . p| >= threshold``, the point's coordinates unscaled: the same test for a
    point 1 m from the sensor with ``threshold = cos(max_angle)`` (PCL's default 0.1 is 84.3
    degrees there, and its angle grows with the range); here the angle is the same at any range.
    The default, 70 degrees, removes the veil of the real Washington crops (which stretches an
    apple to twice its size behind its rim) and keeps the surfaces a Kinect returns, which it
    hardly sees beyond 75 degrees.

    Parameters
    ----------
    cloud : PointCloud
        Positions in metres, in the sensor's frame or with its ``viewpoint``.
    normals : ndarray of shape (n_points, 3), optional
        Unit normals (:func:`dbn3d.estimate_normals`, radius about 1 cm); default the cloud's own.
        A point whose normal is not finite is kept (nothing says it is a shadow), a point whose
        position is not finite is dropped.
    max_angle : float, default=70.0
        Degrees, in (0, 90].
    negative : bool, default=False
        Keep the shadow points instead (PCL ``setNegative``).

    Returns
    -------
    PointCloud
        The points kept, with every field.
    """
    cloud = as_cloud(cloud, "remove_shadow_points")
    if not (isinstance(max_angle, int | float) and not isinstance(max_angle, bool) and 0 < max_angle <= 90):
        raise ValueError(f"remove_shadow_points: max_angle must be degrees in (0, 90], got {max_angle!r}")
    n = cloud.normals if normals is None else np.asarray(normals)
    if n is None:
        raise ValueError("remove_shadow_points: the cloud has no normals; pass them (dbn3d.estimate_normals)")
    if n.shape != (len(cloud), 3):
        raise ValueError(f"remove_shadow_points: normals must be ({len(cloud)}, 3), got {n.shape}")
    ray = cloud.xyz.astype(np.float64) - cloud.viewpoint[:3].astype(np.float64)
    with np.errstate(invalid="ignore", divide="ignore"):
        cos = np.abs((n.astype(np.float64) * ray).sum(axis=1)) / np.linalg.norm(ray, axis=1)
    shadow = cos < np.cos(np.radians(max_angle))  # False where the normal (or the ray) is NaN
    finite = cloud.finite_mask()
    return cloud.select((shadow if negative else ~shadow) & finite)


def crop_box(cloud: PointCloud, min_point, max_point, *, negative: bool = False) -> PointCloud:
    """Keep the points inside the axis-aligned box [min_point, max_point] (PCL ``CropBox``)."""
    cloud = as_cloud(cloud, "crop_box")
    lo = np.asarray(min_point, dtype=np.float32).reshape(3)
    hi = np.asarray(max_point, dtype=np.float32).reshape(3)
    if not (lo <= hi).all():
        raise ValueError(f"crop_box: min_point {lo.tolist()} must be <= max_point {hi.tolist()}")
    inside = ((cloud.xyz >= lo) & (cloud.xyz <= hi)).all(axis=1)
    return cloud.select(~inside & cloud.finite_mask() if negative else inside)


def _neighbour_counts(xyz: np.ndarray, radius: float) -> np.ndarray:
    search = RadiusSearch(xyz, radius)
    offsets, _, _ = search.query(xyz, radius, sort=False)
    return np.diff(offsets) - 1  # the point itself is not its own neighbour


def radius_outlier_removal(cloud: PointCloud, radius: float, min_neighbours: int) -> PointCloud:
    """Keep points with at least ``min_neighbours`` other points within ``radius`` (PCL
    ``RadiusOutlierRemoval``)."""
    cloud = as_cloud(cloud, "radius_outlier_removal")
    radius = check_radius(radius, "radius")
    if int(min_neighbours) < 0:
        raise ValueError(f"radius_outlier_removal: min_neighbours must be >= 0, got {min_neighbours}")
    cloud = remove_nan(cloud)
    if len(cloud) == 0:
        return cloud
    return cloud.select(_neighbour_counts(cloud.xyz, radius) >= int(min_neighbours))


def statistical_outlier_removal(cloud: PointCloud, k: int, std_ratio: float) -> PointCloud:
    """Drop points whose mean distance to their ``k`` nearest neighbours exceeds the global mean
    by more than ``std_ratio`` standard deviations (PCL ``StatisticalOutlierRemoval``)."""
    from scipy.spatial import cKDTree

    cloud = as_cloud(cloud, "statistical_outlier_removal")
    if int(k) < 1:
        raise ValueError(f"statistical_outlier_removal: k must be >= 1, got {k}")
    cloud = remove_nan(cloud)
    if len(cloud) <= 1:
        return cloud
    kk = min(int(k) + 1, len(cloud))  # PCL asks for k + 1 neighbours: the first is the point itself
    dist, _ = cKDTree(cloud.xyz).query(cloud.xyz, k=kk)
    mean_d = dist[:, 1:].mean(axis=1)
    mu = mean_d.mean()
    sigma = mean_d.std(ddof=1)  # PCL's sample standard deviation
    return cloud.select(mean_d <= mu + float(std_ratio) * sigma)


def _robust_spread(xyz):
    centre = np.median(xyz, axis=0)
    dist = np.linalg.norm(xyz - centre, axis=1)
    return centre, dist, float(np.percentile(dist, 98)) if len(dist) else 0.0


def remove_strays(cloud: PointCloud, *, factor: float = 10.0, floor: float = 1.0,
                  check_scale: str | None = None) -> tuple[PointCloud, int]:
    """Drop stray points far from an object: farther from the cloud's median point than
    ``max(floor, factor x r98)`` metres, r98 the distance within which 98 % of the points lie.

    A segmented object is compact; a point a kilometre away is a sensor glitch or a
    segmentation slip, and one such point would dominate the whole-view statistics. Returns the
    cloud and how many points were dropped (0: the same cloud). ``check_scale``: a name for
    :func:`check_object_scale`'s error, which the same spread then decides first.
    """
    cloud = as_cloud(cloud, "remove_strays")
    if len(cloud) < 3:
        return cloud, 0
    _, dist, r98 = _robust_spread(cloud.xyz.astype(np.float64))
    if check_scale is not None:
        _check_span(r98, check_scale)
    keep = dist <= max(float(floor), float(factor) * r98)
    dropped = int(len(keep) - keep.sum())
    return (cloud.select(keep), dropped) if dropped else (cloud, 0)


def check_object_scale(cloud: PointCloud, where: str = "cloud") -> None:
    """Raise ``ValueError`` naming the likely unit mistake when most of the cloud spans more than
    :data:`MAX_OBJECT_EXTENT` metres (a cloud in millimetres spans 1,000 times its size)."""
    cloud = as_cloud(cloud, where)
    if len(cloud) < 3:
        return
    _check_span(_robust_spread(cloud.xyz.astype(np.float64))[2], where)


def _check_span(r98, where):
    if 2 * r98 > MAX_OBJECT_EXTENT:
        raise ValueError(f"{where}: 98% of its points span {2 * r98:,.0f} m; dbn3d works in metres and an object "
                         f"is under {MAX_OBJECT_EXTENT:.0f} m: is the cloud in millimetres? (divide xyz by 1000)")


def best_plane_hypothesis(points: np.ndarray, triples: np.ndarray, scored: np.ndarray, threshold: float, *,
                          iterations: int | None = None, axis=None, max_tilt: float = 90.0, adaptive: bool = False):
    """The RANSAC hypothesis loop: the plane through each triple of ``points`` rows that scores most
    ``scored`` points within ``threshold`` metres (PCL ``RandomSampleConsensus`` over
    ``SampleConsensusModelPlane``, or ``SampleConsensusModelPerpendicularPlane`` when ``axis`` is given).

    Parameters
    ----------
    points : ndarray of shape (n, 3)
        The points the triples index (metres).
    triples : ndarray of shape (m, 3), int
        Candidate triples of row indices into ``points``, tried in order.
    scored : ndarray of shape (k, 3)
        The points each hypothesis is scored on (a fixed subsample ranks planes as the whole cloud would).
    threshold : float
        Inlier distance (metres).
    iterations : int, optional
        At most this many admissible hypotheses are tried (default: every triple).
    axis : array-like of shape (3,), optional
        With it, a hypothesis whose normal is more than ``max_tilt`` degrees from ``axis`` is not admissible.
    adaptive : bool, default=False
        PCL's stopping rule: stop once enough hypotheses were tried for a 99 % chance that one was
        drawn from inliers alone, given the best inlier ratio so far (never before 50).

    Returns
    -------
    normal : ndarray of shape (3,) or None
        Unit normal oriented to the origin's (camera's) side: ``normal . p + d = 0``, ``d >= 0``.
    d : float or None
    count : int
        Scored points within ``threshold`` of the best plane (0: no admissible hypothesis held any).
    """
    best = np.zeros(4)
    has_axis = axis is not None
    axis = np.asarray((0.0, 0.0, 1.0) if axis is None else axis, dtype=np.float64)
    triples = np.ascontiguousarray(triples, dtype=np.int64)
    count = _hypothesis_kernel(np.ascontiguousarray(points, dtype=np.float64), triples,
                               np.ascontiguousarray(scored, dtype=np.float64), axis / np.linalg.norm(axis), has_axis,
                               float(np.cos(np.deg2rad(max_tilt))), float(threshold),
                               len(triples) if iterations is None else int(iterations), bool(adaptive), best)
    if count == 0:
        return None, None, 0
    return best[:3].copy(), float(best[3]), int(count)


@nb.njit(cache=True, error_model="numpy")
def _hypothesis_kernel(points, triples, scored, axis, has_axis, cos_tilt, threshold, iterations, adaptive, best):
    """The loop of :func:`best_plane_hypothesis`; the best (normal, d) goes to ``best`` (4,)."""
    n = scored.shape[0]
    best_count = 0
    tried = 0
    for t in range(triples.shape[0]):
        a, b, c = triples[t, 0], triples[t, 1], triples[t, 2]
        ux, uy, uz = points[b, 0] - points[a, 0], points[b, 1] - points[a, 1], points[b, 2] - points[a, 2]
        vx, vy, vz = points[c, 0] - points[a, 0], points[c, 1] - points[a, 1], points[c, 2] - points[a, 2]
        nx, ny, nz = uy * vz - uz * vy, uz * vx - ux * vz, ux * vy - uy * vx
        norm = np.sqrt(nx * nx + ny * ny + nz * nz)
        if norm < 1e-12:  # collinear or repeated points
            continue
        nx, ny, nz = nx / norm, ny / norm, nz / norm
        d = -(nx * points[a, 0] + ny * points[a, 1] + nz * points[a, 2])
        if d < 0:
            nx, ny, nz, d = -nx, -ny, -nz, -d
        if has_axis and nx * axis[0] + ny * axis[1] + nz * axis[2] < cos_tilt:
            continue
        tried += 1
        count = 0
        for i in range(n):
            if abs(scored[i, 0] * nx + scored[i, 1] * ny + scored[i, 2] * nz + d) < threshold:
                count += 1
        if count > best_count:
            best_count = count
            best[0], best[1], best[2], best[3] = nx, ny, nz, d
            if adaptive:
                w3 = (count / n) ** 3
                needed = 1.0
                if 0 < w3 < 1:
                    needed = np.log(0.01) / np.log1p(-w3)
                iterations = min(iterations, max(int(np.ceil(needed)), 50))
        if tried >= iterations:
            break
    return best_count


def refine_plane(points: np.ndarray, inliers: np.ndarray, *, step: int = 1):
    """Least-squares plane (normal (3,), d) of the ``inliers`` of ``points`` (n, 3), as PCL's
    ``optimizeModelCoefficients``: the centre of every inlier and the smallest principal axis of
    every ``step``-th one; the normal oriented to the origin's side (``d >= 0``)."""
    centre, spread = _inlier_centre_and_sample(points, inliers, step)
    _, _, vt = np.linalg.svd(spread - centre, full_matrices=False)
    normal = vt[-1]
    d = -normal @ centre
    if d < 0:
        normal, d = -normal, -d
    return normal, float(d)


@nb.njit(cache=True, error_model="numpy")
def _inlier_centre_and_sample(pts, inliers, step):
    """The mean (3,) of the rows of ``pts`` (n, 3) where ``inliers``, summed in row order (as
    numpy's ``mean(axis=0)``), and every ``step``-th of those rows."""
    centre = np.zeros(3)
    m = 0
    for i in range(pts.shape[0]):
        if inliers[i]:
            for k in range(3):
                centre[k] += pts[i, k]
            m += 1
    centre /= m
    sample = np.empty(((m + step - 1) // step, 3))
    j = 0
    r = 0
    for i in range(pts.shape[0]):
        if inliers[i]:
            if j % step == 0:
                sample[r] = pts[i]
                r += 1
            j += 1
    return centre, sample


def fit_plane_ransac(xyz: np.ndarray, threshold: float, *, iterations: int = 500, seed: int = 0):
    """RANSAC plane: (normal (3,), d, inlier mask) with ``normal . p + d = 0`` and ``d >= 0`` (the
    origin on the normal's side); hypotheses through triples of all points, scored on a fixed
    subset of 20,000, the best refined on all its inliers (:func:`refine_plane`)."""
    rng = np.random.default_rng(seed)
    pts = np.asarray(xyz, dtype=np.float64)
    n = len(pts)
    if n < 3:
        raise ValueError("fit_plane_ransac: need at least 3 points")
    subset = pts[rng.choice(n, size=min(n, 20000), replace=False)]
    normal, d, _ = best_plane_hypothesis(pts, rng.integers(0, n, size=(iterations, 3)), subset, threshold)
    if normal is None:
        raise ValueError(f"fit_plane_ransac: no plane through the points holds any of them within {threshold:g} m "
                         "(collinear points?)")
    normal, d = refine_plane(pts, np.abs(pts @ normal + d) < threshold)
    return normal, d, np.abs(pts @ normal + d) < threshold


def euclidean_clusters(xyz: np.ndarray, tolerance: float, *, min_size: int = 1, leaf: float | None = None) -> np.ndarray:
    """Label connected components of points closer than ``tolerance`` (PCL
    ``EuclideanClusterExtraction``); label 0 is the largest cluster, -1 marks clusters smaller
    than ``min_size`` points.

    ``leaf`` (metres), when given, clusters the centroids of a voxel grid of that leaf instead
    of the points, and gives each point its voxel's label: on a dense cloud (a 640x480 frame)
    it is many times faster, and the tolerance then holds to within a voxel's diagonal.
    """
    from .search import components_kernel, squared_radius

    pts = np.ascontiguousarray(xyz, dtype=np.float32)
    if len(pts) == 0:
        return np.empty(0, dtype=np.int64)
    voxel = None
    if leaf is not None:
        check_radius(leaf, "leaf")
        ijk = np.floor((pts - column_min(pts)) / np.float32(leaf)).astype(np.int64)
        span = column_max(ijk) + 1
        voxel, weight = unique_inverse(ijk[:, 0] + span[0] * (ijk[:, 1] + span[1] * ijk[:, 2]))
        centroids = np.empty((len(weight), 3), np.float32)
        for a in range(3):
            centroids[:, a] = np.bincount(voxel, weights=pts[:, a], minlength=len(weight)) / weight
        pts = centroids
    search = RadiusSearch(pts, tolerance)
    roots = np.empty(len(pts), dtype=np.int64)
    components_kernel(squared_radius(tolerance), search.ring(tolerance), *search.grid(), roots)
    if voxel is not None:
        roots = roots[voxel]
    labels, sizes = unique_inverse(roots, len(pts))
    rank = np.argsort(-sizes, kind="stable")
    relabel = np.empty_like(rank)
    relabel[rank] = np.arange(len(rank))
    out = relabel[labels]
    out[sizes[labels] < min_size] = -1
    return out


def segment_object(cloud: PointCloud, *, plane_threshold: float = 0.01, cluster_tolerance: float = 0.02,
                   min_cluster_size: int = 100, max_depth: float | None = 3.0, seed: int = 0,
                   image_center: tuple[float, float] = (320.0, 240.0)) -> PointCloud:
    """Turn a raw tabletop capture into the object's cloud.

    Removes the dominant plane (RANSAC with ``seed``, inliers within ``plane_threshold``
    metres), keeps the points on the camera's side of it, clusters the rest (Euclidean,
    ``cluster_tolerance``) and returns the cluster nearest the image centre (by pixel coordinates
    when the cloud has them, else by its angle to the optical axis).

    Raises
    ------
    ValueError
        If no cluster of at least ``min_cluster_size`` points remains.
    """
    cloud = as_cloud(cloud, "segment_object")
    check_radius(plane_threshold, "plane_threshold")
    check_radius(cluster_tolerance, "cluster_tolerance")
    cloud = remove_nan(cloud)
    if max_depth is not None:
        cloud = cloud.select(np.linalg.norm(cloud.xyz, axis=1) <= max_depth)
    if len(cloud) < 3:
        raise ValueError("segment_object: the cloud has fewer than 3 valid points")
    normal, d, inliers = fit_plane_ransac(cloud.xyz, plane_threshold, seed=seed)
    height = cloud.xyz.astype(np.float64) @ normal + d  # > 0 on the camera's (origin's) side
    above = cloud.select(~inliers & (height > 0))
    labels = euclidean_clusters(above.xyz, cluster_tolerance, min_size=min_cluster_size)
    if len(labels) == 0 or labels.max() < 0:
        raise ValueError(f"segment_object: no cluster of {min_cluster_size} points above the plane")
    best, best_score = None, np.inf
    for label in range(labels.max() + 1):
        part = labels == label
        if above.pixels is not None:
            centre = above.pixels[part].mean(axis=0)
            score = float(np.hypot(centre[0] - image_center[0], centre[1] - image_center[1]))
        else:
            c = above.xyz[part].mean(axis=0)
            score = float(np.arccos(abs(c[2]) / max(np.linalg.norm(c), 1e-12)))
        if score < best_score:
            best, best_score = part, score
    return above.select(best)
