"""The support plane, its table, and the objects on it (split where the depth image shows an edge)."""

from __future__ import annotations

import time

import numba as nb
import numpy as np

from .._arrays import column_max, column_min, take_rows, unique_inverse
from ..errors import SceneError
from ..filters import MAX_OBJECT_EXTENT, best_plane_hypothesis, euclidean_clusters, refine_plane
from ..search import find_root
from .types import SceneFrame, SceneParams

MIN_PLANE_POINTS = 500  # fewer valid points hold no support plane


def _beyond_max_depth(path, xyz, n_near, max_depth):
    """The frame's error when too few of its points lie within ``max_depth``: it names how far they
    lie, and a cloud in millimetres when they lie hundreds of metres away."""
    distance = float(np.median(np.linalg.norm(xyz[:: max(1, len(xyz) // 10000)].astype(np.float64), axis=1)))
    hint = ("dbn3d works in metres: is the cloud in millimetres? (divide xyz by 1000)" if distance > MAX_OBJECT_EXTENT
            else f"the scene step ignores points beyond {max_depth:g} m (SceneParams.max_depth)")
    raise SceneError(path, f"{n_near} of its points lie within {max_depth:g} m of the camera, too few for a support "
                           f"plane (their median distance: {distance:,.3g} m); {hint}")


def find_support_plane(xyz: np.ndarray, *, threshold: float = 0.012, up=None, max_tilt: float = 75.0,
                       iterations: int = 300, seed: int = 0, path=None):
    """The table: the largest plane (within ``max_tilt`` degrees of ``up`` when given), as PCL's
    tabletop segmentation takes it.

    Returns
    -------
    normal : ndarray of shape (3,)
        Unit normal pointing to the camera's side (the origin's), so heights above it are
        ``xyz @ normal + d > 0``.
    d : float
        Offset (metres): the plane is ``normal . p + d = 0``.
    inliers : ndarray of shape (n_points,), bool

    Raises
    ------
    SceneError
        When no plane of at least 1 % of the sampled points is found.
    """
    pts = np.asarray(xyz, dtype=np.float64)
    if len(pts) < MIN_PLANE_POINTS:
        raise SceneError(path, f"too few valid points ({len(pts)}) to find a support plane")
    rng = np.random.default_rng(seed)
    sample = pts[rng.choice(len(pts), size=min(len(pts), 20000), replace=False)]
    # spare triples for the hypotheses the tilt rule refuses
    triples = rng.integers(0, len(sample), size=(int(iterations) * 4, 3))
    normal, d, count = best_plane_hypothesis(sample, triples, sample, threshold, iterations=iterations, axis=up,
                                             max_tilt=max_tilt if up is not None else 90.0, adaptive=True)
    if normal is None or count < max(0.01 * len(sample), 50):
        what = f" within {max_tilt:g} degrees of horizontal" if up is not None else ""
        raise SceneError(path, f"no support plane{what} found (the largest holds {count} of "
                         f"{len(sample)} sampled points)")
    inliers = np.abs(pts @ normal + d) < threshold
    normal, d = refine_plane(pts, inliers, step=max(1, int(inliers.sum()) // 50000))
    return normal, d, np.abs(pts @ normal + d) < threshold


@nb.njit(cache=True, error_model="numpy")
def _near_points(xyz, max_depth):
    """The indices of the points of ``xyz`` (n, 3) float32 at most ``max_depth`` (float32)
    from the origin (the norm in float32, as ``np.linalg.norm``), and those points as float64."""
    n = xyz.shape[0]
    keep = np.empty(n, np.int64)
    m = 0
    for i in range(n):
        if np.sqrt(xyz[i, 0] * xyz[i, 0] + xyz[i, 1] * xyz[i, 1] + xyz[i, 2] * xyz[i, 2]) <= max_depth:
            keep[m] = i
            m += 1
    pts = np.empty((m, 3))
    for r in range(m):
        for k in range(3):
            pts[r, k] = xyz[keep[r], k]
    return keep[:m].copy(), pts


def plane_basis(normal):
    """Two unit vectors (3,) that span the plane of unit ``normal`` (3,), with it a right-handed frame."""
    helper = np.array([1.0, 0.0, 0.0]) if abs(normal[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    e1 = np.cross(normal, helper)
    e1 /= np.linalg.norm(e1)
    return e1, np.cross(normal, e1)


def _table_hull(xyz_in, normal, margin, path):
    """2D convex hulls (plane coordinates) of the plane inliers' largest Euclidean part: the
    table's visible outline and the outline grown by ``margin``, counter-clockwise vertices (k, 2)
    each, and the plane basis (e1, e2)."""
    from scipy.spatial import ConvexHull, QhullError

    # the table's pieces are linked across the occlusion shadows objects cast on it
    labels = euclidean_clusters(xyz_in, 0.1, leaf=0.02)
    table = take_rows(xyz_in, np.flatnonzero(labels == 0))
    table = table[:: max(1, len(table) // 50000)]
    e1, e2 = plane_basis(normal)
    uv = np.c_[table @ e1, table @ e2]
    try:
        uv = uv[_not_deep_inside(uv)]  # the hull's vertices are among these
        hull = ConvexHull(uv)
        outline = uv[hull.vertices]
        # grown by ``margin``: an object at the image border stands partly beyond the visible table
        ring = margin * np.c_[np.cos(np.linspace(0, 2 * np.pi, 16, endpoint=False)),
                              np.sin(np.linspace(0, 2 * np.pi, 16, endpoint=False))]
        grown = (uv[hull.vertices][:, None, :] + ring[None]).reshape(-1, 2)
        hull = ConvexHull(grown)
    except (QhullError, ValueError):
        raise SceneError(path, "the support plane is degenerate (a line of points)") from None
    return np.ascontiguousarray(outline), np.ascontiguousarray(grown[hull.vertices]), (e1, e2)


@nb.njit(cache=True)
def _edge_side(poly, k, x, y):
    """Twice the signed area of (vertex k, vertex k + 1, (x, y)): >= 0 on the inner side of edge k."""
    m = poly.shape[0]
    ax, ay = poly[k, 0], poly[k, 1]
    bx, by = poly[(k + 1) % m, 0], poly[(k + 1) % m, 1]
    return (bx - ax) * (y - ay) - (by - ay) * (x - ax)


@nb.njit(cache=True)
def _edge_lengths(poly):
    """The length (k,) of each edge k -> k + 1 of a closed polygon (k, 2): :func:`_edge_side` is
    that times a point's distance from the edge's line."""
    m = poly.shape[0]
    out = np.empty(m)
    for k in range(m):
        out[k] = np.hypot(poly[(k + 1) % m, 0] - poly[k, 0], poly[(k + 1) % m, 1] - poly[k, 1])
    return out


def _not_deep_inside(uv):
    """The points (n, 2) that can be vertices of their convex hull: all but those deep inside the
    polygon of the extreme points in eight directions (Akl and Toussaint, "A fast convex hull
    algorithm", Information Processing Letters 7, 1978), which lie inside the hull and are none of
    its vertices. The polygon is shrunk by a micrometre, so a point on or near its edges stays."""
    if len(uv) < 16:
        return np.ones(len(uv), bool)
    directions = np.array([[1, 0], [1, 1], [0, 1], [-1, 1], [-1, 0], [-1, -1], [0, -1], [1, -1]], float)
    extreme = np.argmax(uv @ directions.T, axis=0)  # counter-clockwise, as the directions
    ring = extreme[np.sort(np.unique(extreme, return_index=True)[1])]  # each point once
    if len(ring) < 3:
        return np.ones(len(uv), bool)
    return ~_inside_by(np.ascontiguousarray(uv), np.ascontiguousarray(uv[ring]), 1e-6)


@nb.njit(cache=True)
def _inside_by(uv, poly, margin):
    """Points more than ``margin`` (metres) inside every edge of the counter-clockwise convex ``poly``."""
    n = uv.shape[0]
    m = poly.shape[0]
    depth = margin * _edge_lengths(poly)  # the margin as an edge test's value
    out = np.ones(n, dtype=np.bool_)
    for i in range(n):
        for k in range(m):
            if _edge_side(poly, k, uv[i, 0], uv[i, 1]) <= depth[k]:
                out[i] = False
                break
    return out


@nb.njit(cache=True)
def _inner_box(poly, margin):
    """An axis-aligned box (x0, x1, y0, y1) whose corners are inside every edge of the convex
    ``poly`` by more than ``margin`` (times the edge's length): the polygon's bounding box shrunk
    towards its vertices' mean; an empty box (x0 > x1) when none is found."""
    m = poly.shape[0]
    cx, cy = poly[:, 0].mean(), poly[:, 1].mean()
    x0, x1, y0, y1 = poly[:, 0].min(), poly[:, 0].max(), poly[:, 1].min(), poly[:, 1].max()
    depth = margin * _edge_lengths(poly)
    for step in range(19, 0, -1):
        f = step / 20.0
        bx0, bx1 = cx + f * (x0 - cx), cx + f * (x1 - cx)
        by0, by1 = cy + f * (y0 - cy), cy + f * (y1 - cy)
        ok = True
        for k in range(m):
            for qx, qy in ((bx0, by0), (bx1, by0), (bx0, by1), (bx1, by1)):
                if _edge_side(poly, k, qx, qy) <= depth[k]:
                    ok = False
            if not ok:
                break
        if ok:
            return bx0, bx1, by0, by1
    return 1.0, 0.0, 1.0, 0.0


@nb.njit(cache=True)
def _inside_convex(uv, poly):
    """Points inside a counter-clockwise convex polygon (Qhull's 2D vertex order): on the inner
    side of every edge, or within 1e-9 m outside it, so that a point on an edge (a vertex of the
    polygon, its coordinates computed in another order) is inside whatever their last bit. Points
    in a box well inside the polygon (or well outside its bounding box) are answered without the
    edge tests: the same answers, the polygon being convex."""
    n = uv.shape[0]
    m = poly.shape[0]
    margin = 1e-9  # metres: far above the rounding of an edge test on table-sized coordinates
    ix0, ix1, iy0, iy1 = _inner_box(poly, margin)
    ox0, ox1 = poly[:, 0].min() - margin, poly[:, 0].max() + margin
    oy0, oy1 = poly[:, 1].min() - margin, poly[:, 1].max() + margin
    slack = -margin * _edge_lengths(poly)  # the margin as an edge test's value
    out = np.ones(n, dtype=np.bool_)
    for i in range(n):
        x, y = uv[i, 0], uv[i, 1]
        if ix0 <= x <= ix1 and iy0 <= y <= iy1:
            continue
        if x < ox0 or x > ox1 or y < oy0 or y > oy1:
            out[i] = False
            continue
        for k in range(m):
            if _edge_side(poly, k, x, y) < slack[k]:
                out[i] = False
                break
    return out


# ------------------------------------------------------------------------ segmentation
@nb.njit(cache=True)
def _edge_components(index_img, depth, jump):
    """Connected parts of the points in ``index_img`` (-1 = none), 8-neighbours joined unless
    their depths differ by more than ``jump`` x depth. Returns the root of every point."""
    h, w = index_img.shape
    n = depth.shape[0]
    parent = np.arange(n)
    for v in range(h):
        for u in range(w):
            i = index_img[v, u]
            if i < 0:
                continue
            for dv, du in ((0, 1), (1, -1), (1, 0), (1, 1)):
                vv = v + dv
                uu = u + du
                if vv >= h or uu < 0 or uu >= w:
                    continue
                j = index_img[vv, uu]
                if j < 0:
                    continue
                if abs(depth[i] - depth[j]) <= jump * min(depth[i], depth[j]):
                    ri = find_root(parent, i)
                    rj = find_root(parent, j)
                    if ri != rj:
                        parent[max(ri, rj)] = min(ri, rj)
    for i in range(n):
        parent[i] = find_root(parent, i)
    return parent


def _members(labels, n_labels: int) -> list[np.ndarray]:
    """For each label 0 .. n_labels - 1, the indices (ascending) where ``labels`` holds it:
    ``[np.flatnonzero(labels == k) for k in range(n_labels)]`` in one sort."""
    order = np.argsort(labels, kind="stable")
    bounds = np.searchsorted(labels[order], np.arange(n_labels + 1))
    return [order[bounds[k]:bounds[k + 1]] for k in range(n_labels)]


def _footprints_overlap(a, b, share=0.2) -> bool:
    """Whether over ``share`` of either 2D point set lies inside the other's convex hull."""
    from scipy.spatial import ConvexHull, QhullError

    for p, q in ((a, b), (b, a)):
        try:
            hull = ConvexHull(q[:: max(1, len(q) // 2000)])
        except (QhullError, ValueError):
            continue
        poly = np.ascontiguousarray(hull.points[hull.vertices])
        if _inside_convex(np.ascontiguousarray(p[:: max(1, len(p) // 2000)]), poly).mean() > share:
            return True
    return False


def _join_stacked(objects, xyz, normal, max_extent):
    """Objects whose footprints on the table overlap (:func:`_footprints_overlap`) joined into one,
    when the joined object is no larger than ``max_extent``: the pieces of one thing that the depth
    image left apart (a bowl's inside, seen past its rim through missing depth), which
    :func:`_split_at_edges` joins within a cluster. Objects side by side keep apart."""
    if len(objects) < 2:
        return objects
    e1, e2 = plane_basis(normal)
    basis = np.c_[e1, e2]
    feet = [xyz[g[:: max(1, len(g) // 2000)]].astype(np.float64) @ basis for g in objects]  # as the hull test samples
    lo = np.array([f.min(axis=0) for f in feet])
    hi = np.array([f.max(axis=0) for f in feet])
    owner = np.arange(len(objects))
    for i in range(len(objects)):
        for j in range(i + 1, len(objects)):
            if owner[i] == owner[j] or (lo[i] > hi[j]).any() or (lo[j] > hi[i]).any():
                continue  # already one, or footprints' boxes apart: no hull test needed
            if not _footprints_overlap(feet[i], feet[j]):
                continue
            joined = np.concatenate([objects[k] for k in np.flatnonzero((owner == owner[i]) | (owner == owner[j]))])
            if (column_max(xyz[joined]) - column_min(xyz[joined])).max() <= max_extent:
                owner[owner == owner[j]] = owner[i]
    return [np.sort(np.concatenate([objects[k] for k in np.flatnonzero(owner == o)])) for o in np.unique(owner)]


def _split_at_edges(pixels, depth, xyz, normal, params, min_points):
    """Labels (0..k-1) of the parts of one cluster cut at depth edges; crumbs join the nearest part.

    Parts whose footprints on the table overlap are one object seen in two pieces (a bowl's
    inside behind its front rim) and are joined again: only objects standing side by side split."""
    from scipy.spatial import cKDTree

    u0, v0 = column_min(pixels)
    u1, v1 = column_max(pixels)
    index_img = np.full((v1 - v0 + 1, u1 - u0 + 1), -1, np.int64)
    index_img[pixels[:, 1] - v0, pixels[:, 0] - u0] = np.arange(len(pixels))
    roots = _edge_components(index_img, depth.astype(np.float64), float(params.edge_jump))
    inverse, counts = unique_inverse(roots, len(roots))
    big = np.flatnonzero(counts >= min_points)
    if len(big) <= 1:
        return np.zeros(len(pixels), np.int64)
    e1, e2 = plane_basis(normal)
    members = _members(inverse, len(counts))
    feet = [take_rows(xyz, members[b]) for b in big]
    feet = [np.c_[f @ e1, f @ e2] for f in feet]
    owner = np.arange(len(big))
    for i in range(len(big)):
        for j in range(i + 1, len(big)):
            if owner[i] != owner[j] and _footprints_overlap(feet[i], feet[j]):
                owner[owner == owner[j]] = owner[i]
    _, owner = np.unique(owner, return_inverse=True)
    if owner.max() == 0:
        return np.zeros(len(pixels), np.int64)
    owner_of = np.full(len(counts), -1, np.int64)
    owner_of[big] = owner
    part = owner_of[inverse]
    crumbs = part < 0
    if crumbs.any():
        tree = cKDTree(xyz[~crumbs])
        _, nearest = tree.query(xyz[crumbs])
        part[crumbs] = part[~crumbs][nearest]
    return part


@nb.njit(cache=True)
def _on_grid(pixels, stride):
    """The indices of the points whose pixel (u, v) lies on every ``stride``-th column and row."""
    n = pixels.shape[0]
    keep = np.empty(n, np.int64)
    m = 0
    for i in range(n):
        if pixels[i, 0] % stride == 0 and pixels[i, 1] % stride == 0:
            keep[m] = i
            m += 1
    return keep[:m].copy()


@nb.njit(cache=True)
def _grow_to_blocks(xyz, pixels, stride, owner, seed_xyz, normal, d, min_height, max_height, max_depth, reach2,
                    n_objects):
    """Every point of the frame to an object segmented on the pixel grid.

    ``owner`` (rows, columns) holds the object (-1: none) of each block of ``stride`` x
    ``stride`` pixels, ``seed_xyz`` (rows, columns, 3) its segmented point. A point (float32
    ``xyz`` (n, 3), ``pixels`` (n, 2) u, v) within ``max_depth`` of the camera and within the
    heights of an object above the plane (``normal``, ``d``) goes to the object of the nearest
    seed of its block and the 8 around it, when that lies within ``sqrt(reach2)`` metres.

    Returns the points' indices grouped by object, ascending within each, and each object's
    first position in them (``n_objects + 1`` bounds).
    """
    rows, cols = owner.shape
    near = np.zeros((rows, cols), np.bool_)  # blocks with an owned block around them
    for v in range(rows):
        for u in range(cols):
            if owner[v, u] >= 0:
                for vv in range(max(v - 1, 0), min(v + 2, rows)):
                    for uu in range(max(u - 1, 0), min(u + 2, cols)):
                        near[vv, uu] = True
    n = xyz.shape[0]
    part = np.full(n, -1, np.int64)
    counts = np.zeros(n_objects + 1, np.int64)
    for i in range(n):
        bu = pixels[i, 0] // stride
        bv = pixels[i, 1] // stride
        if bv >= rows or bu >= cols or not near[bv, bu]:
            continue
        x, y, z = np.float64(xyz[i, 0]), np.float64(xyz[i, 1]), np.float64(xyz[i, 2])
        h = x * normal[0] + y * normal[1] + z * normal[2] + d
        if not (min_height < h < max_height) or np.sqrt(xyz[i, 0] * xyz[i, 0] + xyz[i, 1] * xyz[i, 1]
                                                        + xyz[i, 2] * xyz[i, 2]) > max_depth:
            continue
        best = reach2
        for v in range(max(bv - 1, 0), min(bv + 2, rows)):
            for u in range(max(bu - 1, 0), min(bu + 2, cols)):
                k = owner[v, u]
                if k < 0:
                    continue
                d2 = (x - seed_xyz[v, u, 0]) ** 2 + (y - seed_xyz[v, u, 1]) ** 2 + (z - seed_xyz[v, u, 2]) ** 2
                if d2 <= best:
                    best = d2
                    part[i] = k
        if part[i] >= 0:
            counts[part[i] + 1] += 1
    for k in range(n_objects):
        counts[k + 1] += counts[k]
    fill = counts[:n_objects].copy()
    order = np.empty(counts[n_objects], np.int64)
    for i in range(n):
        if part[i] >= 0:
            order[fill[part[i]]] = i
            fill[part[i]] += 1
    return order, counts


@nb.njit(cache=True, error_model="numpy")
def _cluster_measures(xyz, g, normal, d, e1, e2, outline, max_extent):
    """What the not-object rules read of one cluster (the points ``g`` of float32 ``xyz`` (n, 3)):
    its largest extent along the camera's axes, the distance of its centroid from the camera
    (metres, the sums in float64), its base (the 2 % quantile of the heights above the plane
    ``normal . p + d = 0``) and the share of its points over the convex ``outline`` (k, 2) in the
    plane basis (``e1``, ``e2``). A cluster larger than ``max_extent`` is not an object whatever
    the rest: NaN for its base and share."""
    m = g.shape[0]
    lo = np.full(3, np.inf, np.float32)
    hi = np.full(3, -np.inf, np.float32)
    mean = np.zeros(3)
    for r in range(m):
        for k in range(3):
            lo[k] = min(lo[k], xyz[g[r], k])
            hi[k] = max(hi[k], xyz[g[r], k])
            mean[k] += np.float64(xyz[g[r], k])
    extent = 0.0
    for k in range(3):
        extent = max(extent, np.float64(hi[k] - lo[k]))
    mean /= m
    distance = np.sqrt(mean[0] * mean[0] + mean[1] * mean[1] + mean[2] * mean[2])
    if extent > max_extent:
        return extent, distance, np.nan, np.nan
    heights = np.empty(m)
    uv = np.empty((m, 2))
    for r in range(m):
        x, y, z = np.float64(xyz[g[r], 0]), np.float64(xyz[g[r], 1]), np.float64(xyz[g[r], 2])
        heights[r] = x * normal[0] + y * normal[1] + z * normal[2] + d
        uv[r, 0] = x * e1[0] + y * e1[1] + z * e1[2]
        uv[r, 1] = x * e2[0] + y * e2[1] + z * e2[2]
    return extent, distance, np.quantile(heights, 0.02), _inside_convex(uv, outline).mean()


def segment_scene(frame: SceneFrame, params: SceneParams = SceneParams(), *, seconds: dict | None = None,
                  not_objects: list | None = None):
    """The support plane and the objects on it.

    An image frame is segmented on every ``params.stride``-th pixel of each row and column; each
    object then takes the frame's points of its pixel blocks (``stride`` x ``stride``) that stand
    within the heights of an object and within the cluster tolerance of the block's segmented
    point, so that it keeps the frame's full resolution.

    Returns
    -------
    plane : (ndarray of shape (3,), float)
        Normal (towards the camera) and offset (metres).
    objects : list of ndarray of int64
        Indices into ``frame.cloud`` of each object's points, largest first.

    ``seconds``, when given, receives the time of each stage (plane, table, clusters);
    ``not_objects``, when given, receives a ``(indices, reason)`` pair for each cluster of at least
    ``min_points`` that is not an object (too large, beyond the working range or the table's edge, or held
    above the table).

    Raises
    ------
    SceneError
        When the frame has no support plane.
    """
    seconds = {} if seconds is None else seconds
    t = time.perf_counter()
    cloud = frame.cloud
    xyz = cloud.xyz
    stride = int(params.stride)
    if stride <= 1 or frame.size is None or cloud.pixels is None:
        stride, grid = 1, None
    else:  # the points on the pixel grid
        grid = _on_grid(cloud.pixels, stride)
    idx_near, pts = _near_points(np.ascontiguousarray(xyz if grid is None else take_rows(xyz, grid), dtype=np.float32),
                                 np.float32(params.max_depth))
    if len(pts) < MIN_PLANE_POINTS and len(xyz):
        _beyond_max_depth(frame.path, xyz, len(pts), params.max_depth)
    if grid is not None:
        idx_near = grid[idx_near]
    # on the grid a cluster keeps about 1 / stride^2 of its points (a part cut at an edge too), fewer at
    # its rim: a cluster of half that is grown, and its full-resolution count below decides
    min_points = max(3, int(np.ceil(params.min_points / stride ** 2)))
    min_cluster = max(3, int(np.ceil(min_points / (2 if stride > 1 else 1))))
    normal, d, inliers = find_support_plane(pts, threshold=params.plane_threshold, up=frame.up,
                                            max_tilt=params.max_tilt, iterations=params.plane_iterations,
                                            seed=params.seed, path=frame.path)
    seconds["plane"] = time.perf_counter() - t
    t = time.perf_counter()
    height = pts @ normal + d
    candidate = (height > params.min_height) & (height < params.max_height)
    outline, poly, (e1, e2) = _table_hull(take_rows(pts, np.flatnonzero(inliers)), normal, params.table_margin,
                                          frame.path)
    cand_idx = np.flatnonzero(candidate)
    cand = take_rows(pts, cand_idx)
    inside = _inside_convex(np.c_[cand @ e1, cand @ e2], poly)
    cand_idx = cand_idx[inside]
    above = take_rows(cand, np.flatnonzero(inside))
    seconds["table"] = time.perf_counter() - t
    t = time.perf_counter()
    labels = euclidean_clusters(above, params.cluster_tolerance, min_size=min_cluster,
                                leaf=params.cluster_tolerance / 4)
    found = []  # (indices into the near points on the grid, of one object or one cluster that is not)
    for members in _members(labels, labels.max() + 1 if len(labels) else 0):
        if frame.size is not None and cloud.pixels is not None and params.edge_jump > 0:
            sub = idx_near[cand_idx[members]]
            parts = _split_at_edges(take_rows(cloud.pixels, sub).astype(np.int64) // stride,
                                    distance_from_camera(take_rows(xyz, sub)), take_rows(above, members), normal, params,
                                    min_points)
            found += [cand_idx[members[p]] for p in _members(parts, parts.max() + 1)]
        else:
            found.append(cand_idx[members])
    if grid is None:
        groups = [idx_near[g] for g in found]
    else:  # every point of the frame to the object of its pixel block
        shape = (int(frame.size[1]) // stride + 1, int(frame.size[0]) // stride + 1)
        owner = np.full(shape, -1, np.int64)
        seed_xyz = np.zeros((*shape, 3))
        for k, g in enumerate(found):
            px = take_rows(cloud.pixels, idx_near[g]) // stride
            owner[px[:, 1], px[:, 0]] = k
            seed_xyz[px[:, 1], px[:, 0]] = take_rows(pts, g)
        order, bounds = _grow_to_blocks(np.ascontiguousarray(xyz, dtype=np.float32), cloud.pixels, stride, owner,
                                        seed_xyz, normal, float(d), params.min_height, params.max_height,
                                        params.max_depth, params.cluster_tolerance ** 2, len(found))
        groups = [order[bounds[k]:bounds[k + 1]] for k in range(len(found))]
    objects = []
    for g in groups:
        if len(g) < params.min_points:
            continue
        extent, distance, base, on_table = _cluster_measures(xyz, g, normal, float(d), e1, e2, outline,
                                                             float(params.max_extent))
        on_table = on_table if params.min_on_table else 1.0
        if extent > params.max_extent:
            reason = f"{extent * 100:.0f} cm across, larger than an object ({params.max_extent * 100:g} cm)"
        elif distance > params.max_object_distance:
            reason = (f"{distance:.2f} m from the camera, beyond the working range of object views "
                      f"({params.max_object_distance:g} m)")
        elif on_table < params.min_on_table:
            reason = (f"beyond the table's edge: {on_table:.0%} of it over the table (an object stands on it: at "
                      f"least {params.min_on_table:.0%})")
        elif base > params.max_base_height:
            reason = (f"held above the table: its base is {base * 100:.0f} cm above it "
                      f"(an object stands within {params.max_base_height * 100:g} cm)")
        else:
            objects.append(g)
            continue
        if not_objects is not None:
            not_objects.append((g, reason))
    objects = _join_stacked(objects, xyz, normal, params.max_extent)
    objects.sort(key=len, reverse=True)
    seconds["clusters"] = time.perf_counter() - t
    return (normal, d), objects


def distance_from_camera(xyz):
    """The distance (N,) float64 of each point (N, 3) from the camera at the origin, metres."""
    return np.linalg.norm(xyz.astype(np.float64), axis=1)
