"""One radius neighbour search, shared by normals, reference frames, descriptors and keypoints.

:class:`RadiusSearch` buckets the points of a cloud in a uniform grid (cells a little larger
than the largest radius it will serve, points sorted by cell). Numba kernels walk it in place
(:func:`row_range` gives the sorted-point range of one row of cells), so no neighbour list is
ever stored: memory stays O(N).

Radius semantics are those of PCL's ``pcl::search::KdTree`` (FLANN): a point is a neighbour of
``q`` when its squared distance, computed in float32 as ``((dx*dx) + dy*dy) + dz*dz``, is
*strictly* below ``float32(radius * radius)`` (FLANN's ``RadiusResultSet::addPoint``). The
query point itself is a neighbour when it belongs to the searched cloud.
"""

from __future__ import annotations

import math

import numba as nb
import numpy as np

from ._arrays import column_max, column_min

__all__ = ["RadiusSearch", "radius_search", "squared_radius"]

# cells are this much larger than the radius, so float rounding in the cell index can never
# push a neighbour closer than the radius two cells away
_CELL_MARGIN = 1.0 + 1e-6
_MAX_RING = 64  # cells a query walks on each side; a radius wider than that needs a search built for it


def squared_radius(radius: float) -> np.float32:
    """PCL's threshold: ``static_cast<float>(radius * radius)`` with the product in double."""
    return np.float32(float(radius) * float(radius))


class RadiusSearch:
    """A uniform grid over a point set for exact radius queries.

    Parameters
    ----------
    points : ndarray of shape (n_points, 3)
        Finite positions in metres (float32).
    max_radius : float
        The largest radius the structure will be queried with (metres); queries with a larger
        radius are still exact, only slower.

    Attributes
    ----------
    points_sorted : ndarray of shape (n_points, 3), float32
        The points in cell order.
    order : ndarray of shape (n_points,), int64
        ``points_sorted[i] == points[order[i]]``.
    cell_keys, cell_start : ndarray of int64
        The occupied cells' linear keys (ascending) and the first sorted point of each
        (``cell_start[-1] == n_points``).
    origin, cell, dims
        Grid origin (3,), cell edge (metres) and number of cells per axis (3,).
    """

    def __init__(self, points: np.ndarray, max_radius: float):
        pts = np.ascontiguousarray(points, dtype=np.float32)
        if pts.ndim != 2 or pts.shape[1] != 3:
            raise ValueError(f"RadiusSearch: points must have shape (N, 3), got {pts.shape}")
        if not (max_radius > 0 and math.isfinite(max_radius)):
            raise ValueError(f"RadiusSearch: max_radius must be a positive number, got {max_radius}")
        if len(pts) and not np.isfinite(pts).all():
            raise ValueError("RadiusSearch: points must be finite")
        self.max_radius = float(max_radius)
        self.cell = float(max_radius) * _CELL_MARGIN
        n = len(pts)
        self.origin = column_min(pts).astype(np.float64) if n else np.zeros(3)
        if n and float(np.prod(np.floor((column_max(pts) - self.origin) / self.cell) + 1)) > 2.0**62:
            raise ValueError(f"RadiusSearch: radius {max_radius:g} m too small for the extent of the cloud")
        ijk = np.floor((pts.astype(np.float64) - self.origin) / self.cell).astype(np.int64)
        self.dims = (column_max(ijk) + 1) if n else np.ones(3, dtype=np.int64)
        keys = ijk[:, 0] + self.dims[0] * (ijk[:, 1] + self.dims[1] * ijk[:, 2])
        self.order = np.argsort(keys, kind="stable").astype(np.int64)
        sorted_keys = keys[self.order]
        first = np.ones(n, dtype=bool)
        first[1:] = sorted_keys[1:] != sorted_keys[:-1]
        starts = np.flatnonzero(first)
        self.cell_keys = np.ascontiguousarray(sorted_keys[starts])
        self.cell_start = np.append(starts, n).astype(np.int64)
        self.points_sorted = np.ascontiguousarray(pts[self.order])
        self.n_points = n

    def grid(self):
        """The arrays a kernel needs, in the order the kernels take them."""
        return (self.points_sorted, self.order, self.cell_keys, self.cell_start,
                self.origin, np.float64(self.cell), self.dims.astype(np.int64))

    def ring(self, radius: float) -> int:
        """How many cells around a query's cell the kernels walk for ``radius`` (their ``ring``
        argument, beside :meth:`grid`)."""
        return _ring(radius, self.cell)

    def query(self, queries: np.ndarray, radius: float, *, sort: bool = True):
        """All neighbours of each query within ``radius``.

        Returns
        -------
        offsets : ndarray of shape (n_queries + 1,), int64
            Neighbours of query ``i`` are ``indices[offsets[i]:offsets[i + 1]]``.
        indices : ndarray of int64
            Indices into the original ``points``.
        sqr_distances : ndarray of float32
            Squared distances, ascending per query when ``sort`` (as PCL's sorted search).
        """
        q = np.ascontiguousarray(queries, dtype=np.float32).reshape(-1, 3)
        r2 = squared_radius(radius)
        ring = _ring(radius, self.cell)
        counts = _count_kernel(q, r2, ring, *self.grid())
        offsets = np.zeros(len(q) + 1, dtype=np.int64)
        np.cumsum(counts, out=offsets[1:])
        indices = np.empty(offsets[-1], dtype=np.int64)
        dists = np.empty(offsets[-1], dtype=np.float32)
        _fill_kernel(q, r2, ring, *self.grid(), offsets, indices, dists, sort)
        return offsets, indices, dists


def _ring(radius: float, cell: float) -> int:
    cells = float(radius) * _CELL_MARGIN / cell
    if not cells <= _MAX_RING:
        raise ValueError(f"radius search: radius {radius:g} m is {cells:.3g} cells of a grid of {cell:g} m cells "
                         f"(at most {_MAX_RING}); build the search for that radius")
    return max(1, int(math.ceil(cells - 1e-9)))


def radius_search(points: np.ndarray, queries: np.ndarray, radius: float, *, sort: bool = True):
    """Neighbours of ``queries`` among ``points`` within ``radius`` (see :meth:`RadiusSearch.query`)."""
    return RadiusSearch(points, radius).query(queries, radius, sort=sort)


# ------------------------------------------------------------------------- kernels
@nb.njit(cache=True, error_model="numpy", inline="always")
def sqdist(ax, ay, az, bx, by, bz):
    """Squared distance in float32, summed in FLANN's order."""
    dx = nb.float32(ax - bx)
    dy = nb.float32(ay - by)
    dz = nb.float32(az - bz)
    return nb.float32(nb.float32(nb.float32(dx * dx) + nb.float32(dy * dy)) + nb.float32(dz * dz))


@nb.njit(cache=True, error_model="numpy")
def _lower_bound(keys, value):
    lo = 0
    hi = keys.shape[0]
    while lo < hi:
        mid = (lo + hi) >> 1
        if keys[mid] < value:
            lo = mid + 1
        else:
            hi = mid
    return lo


@nb.njit(cache=True, error_model="numpy")
def query_cell(qx, qy, qz, origin, cell):
    """Integer cell coordinates of a query point (may lie outside the grid)."""
    cx = np.int64(math.floor((np.float64(qx) - origin[0]) / cell))
    cy = np.int64(math.floor((np.float64(qy) - origin[1]) / cell))
    cz = np.int64(math.floor((np.float64(qz) - origin[2]) / cell))
    return cx, cy, cz


@nb.njit(cache=True, error_model="numpy")
def _row_span(cell_keys, cell_start, dims, x0, x1, iy, iz):
    """Sorted-point range [start, end) of the cells (x0..x1, iy, iz), clipped to the grid."""
    if iy < 0 or iy >= dims[1] or iz < 0 or iz >= dims[2]:
        return 0, 0
    x0 = max(x0, 0)
    x1 = min(x1, dims[0] - 1)
    if x0 > x1:
        return 0, 0
    base = dims[0] * (iy + dims[1] * iz)
    a = _lower_bound(cell_keys, base + x0)
    b = _lower_bound(cell_keys, base + x1 + 1)
    return cell_start[a], cell_start[b]


@nb.njit(cache=True, error_model="numpy")
def row_range(cell_keys, cell_start, dims, cx, iy, iz, ring):
    """Sorted-point range [start, end) of the cells (cx-ring..cx+ring, iy, iz)."""
    return _row_span(cell_keys, cell_start, dims, cx - ring, cx + ring, iy, iz)


@nb.njit(cache=True, error_model="numpy")
def _slab_gap(q, index, origin, cell):
    """Distance from coordinate ``q`` to the slab of cells ``index`` along one axis (0 inside)."""
    lo = origin + index * cell
    return max(lo - np.float64(q), np.float64(q) - (lo + cell), 0.0)


@nb.njit(cache=True, error_model="numpy")
def row_within(cell_keys, cell_start, dims, qx, qy, qz, r2, cx, iy, iz, ring, origin, cell):
    """Sorted-point range [start, end) of the cells of row (iy, iz), among cx-ring..cx+ring, that
    can hold a point within squared radius ``r2`` of the query: (0, 0) for a row whose y-z slab
    lies beyond it, else the x cells in reach. Walked in the same order as :func:`row_range`, so a
    kernel that still tests each distance gets the same points in the same order, fewer candidates.
    The reach carries a 1e-5 relative margin: the kernels' float32 distances round."""
    gy = _slab_gap(qy, iy, origin[1], cell)
    gz = _slab_gap(qz, iz, origin[2], cell)
    rest = np.float64(r2) * (1.0 + 1e-5) - (gy * gy + gz * gz)
    if rest < 0.0:
        return 0, 0
    reach = math.sqrt(rest)
    x0 = max(cx - ring, np.int64(math.floor((np.float64(qx) - reach - origin[0]) / cell)))
    x1 = min(cx + ring, np.int64(math.floor((np.float64(qx) + reach - origin[0]) / cell)))
    return _row_span(cell_keys, cell_start, dims, x0, x1, iy, iz)


@nb.njit(cache=True, error_model="numpy")
def count_within(qx, qy, qz, r2, ring, pts, cell_keys, cell_start, origin, cell, dims):
    """Number of points strictly within the radius of (qx, qy, qz)."""
    cx, cy, cz = query_cell(qx, qy, qz, origin, cell)
    c = 0
    for iz in range(cz - ring, cz + ring + 1):
        for iy in range(cy - ring, cy + ring + 1):
            s, e = row_range(cell_keys, cell_start, dims, cx, iy, iz, ring)
            for j in range(s, e):
                if sqdist(pts[j, 0], pts[j, 1], pts[j, 2], qx, qy, qz) < r2:
                    c += 1
    return c


@nb.njit(cache=True, error_model="numpy", parallel=True)
def _count_kernel(q, r2, ring, pts, order, cell_keys, cell_start, origin, cell, dims):
    n = q.shape[0]
    counts = np.zeros(n, dtype=np.int64)
    for i in nb.prange(n):
        counts[i] = count_within(q[i, 0], q[i, 1], q[i, 2], r2, ring, pts, cell_keys, cell_start, origin, cell, dims)
    return counts


@nb.njit(cache=True, error_model="numpy", parallel=True)
def _fill_kernel(q, r2, ring, pts, order, cell_keys, cell_start, origin, cell, dims,
                 offsets, indices, dists, sort):
    n = q.shape[0]
    for i in nb.prange(n):
        qx, qy, qz = q[i, 0], q[i, 1], q[i, 2]
        cx, cy, cz = query_cell(qx, qy, qz, origin, cell)
        k = offsets[i]
        for iz in range(cz - ring, cz + ring + 1):
            for iy in range(cy - ring, cy + ring + 1):
                s, e = row_range(cell_keys, cell_start, dims, cx, iy, iz, ring)
                for j in range(s, e):
                    d2 = sqdist(pts[j, 0], pts[j, 1], pts[j, 2], qx, qy, qz)
                    if d2 < r2:
                        indices[k] = order[j]
                        dists[k] = d2
                        k += 1
        if sort:
            a, b = offsets[i], offsets[i + 1]
            perm = np.argsort(dists[a:b], kind="mergesort")
            indices[a:b] = indices[a:b][perm]
            dists[a:b] = dists[a:b][perm]


@nb.njit(cache=True, error_model="numpy")
def _keep_nearest(best_d, best_j, m, kk, d, j):
    """Insert candidate ``j`` at squared distance ``d`` into the ``m`` best so far (ascending,
    at most ``kk``; after equal distances: stable). Returns the new count."""
    if m < kk:
        pos = m
        m += 1
    elif d < best_d[kk - 1]:
        pos = kk - 1
    else:
        return m
    while pos > 0 and best_d[pos - 1] > d:
        best_d[pos] = best_d[pos - 1]
        best_j[pos] = best_j[pos - 1]
        pos -= 1
    best_d[pos] = d
    best_j[pos] = j
    return m


@nb.njit(cache=True, error_model="numpy")
def _cube_reach(qx, qy, qz, cx, cy, cz, ring, origin, cell):
    """Distance from a query in cell (cx, cy, cz) to the nearest face of the cube of cells
    ``ring`` around it: every point nearer than this lies in the cube (at least ``ring * cell``)."""
    reach = np.inf
    for q, c, o in ((qx, cx, origin[0]), (qy, cy, origin[1]), (qz, cz, origin[2])):
        lo = np.float64(q) - (o + (c - ring) * cell)
        hi = (o + (c + ring + 1) * cell) - np.float64(q)
        reach = min(reach, lo, hi)
    return max(reach, ring * cell)


@nb.njit(cache=True, error_model="numpy")
def _scan_cube(qx, qy, qz, kk, cx, cy, cz, ring, bound, pts, cell_keys, cell_start, origin, cell, dims, best_d, best_j):
    """Insert the points of the cube of cells ``ring`` around (cx, cy, cz) into (best_d, best_j), in
    grid order, skipping the cells that hold only points farther than ``bound`` (squared metres) or,
    once ``kk`` are held, than the current k-th: such points could not end up among the ``kk``
    nearest (insertion takes a point only when it is strictly nearer than the k-th), so the result
    is the one of a scan of every cell. Returns how many are held."""
    m = 0
    for iz in range(cz - ring, cz + ring + 1):
        for iy in range(cy - ring, cy + ring + 1):
            limit = bound if m < kk else min(bound, np.float64(best_d[kk - 1]))
            if limit < np.inf:
                s, e = row_within(cell_keys, cell_start, dims, qx, qy, qz, limit, cx, iy, iz, ring, origin, cell)
            else:
                s, e = row_range(cell_keys, cell_start, dims, cx, iy, iz, ring)
            for j in range(s, e):
                m = _keep_nearest(best_d, best_j, m, kk, sqdist(pts[j, 0], pts[j, 1], pts[j, 2], qx, qy, qz), j)
    return m


@nb.njit(cache=True, error_model="numpy", nogil=True)
def _knn_one(i, q, kk, pts, order, cell_keys, cell_start, origin, cell, dims, best_d, best_j, out_idx, out_d2):
    """k nearest of query i: a bounded insertion into (best_d, best_j), stable in grid order,
    over a cube of cells grown until the k-th distance lies inside it. No allocation.

    A grown cube is scanned again from its first cell, so ties keep the grid order of the
    whole cube; the previous cube's k-th distance bounds the search, so only the cells that
    could hold a nearer point are visited.

    A query far from every point (a stray point a kilometre away, a cloud in millimetres) would
    grow the cube ring after ring through empty space; once one pass over the cube would visit
    more rows of cells than there are occupied cells, the query scans all points instead: O(N)
    however far it is."""
    qx, qy, qz = q[i, 0], q[i, 1], q[i, 2]
    cx, cy, cz = query_cell(qx, qy, qz, origin, cell)
    max_ring = max(dims[0], max(dims[1], dims[2]))
    n_cells = cell_keys.shape[0]
    ring = 1
    bound = np.inf
    while True:
        if (2 * ring + 1) * (2 * ring + 1) > 4 * n_cells + 64:
            m = 0
            for j in range(pts.shape[0]):
                m = _keep_nearest(best_d, best_j, m, kk, sqdist(pts[j, 0], pts[j, 1], pts[j, 2], qx, qy, qz), j)
            for t in range(min(m, kk)):
                out_idx[i, t] = order[best_j[t]]
                out_d2[i, t] = best_d[t]
            return
        m = _scan_cube(qx, qy, qz, kk, cx, cy, cz, ring, bound, pts, cell_keys, cell_start, origin, cell, dims,
                       best_d, best_j)
        reach = _cube_reach(qx, qy, qz, cx, cy, cz, ring, origin, cell)
        if (m >= kk and np.float64(best_d[kk - 1]) <= reach * reach) or ring >= max_ring:
            for t in range(min(m, kk)):
                out_idx[i, t] = order[best_j[t]]
                out_d2[i, t] = best_d[t]
            return
        if m >= kk:
            bound = np.float64(best_d[kk - 1])
        ring += 1


@nb.njit(cache=True, error_model="numpy", parallel=True)
def knn_kernel(q, k, pts, order, cell_keys, cell_start, origin, cell, dims, out_idx, out_d2):
    """The ``k`` nearest points of each query (ties in grid order); ``out_idx`` holds original indices."""
    n = q.shape[0]
    kk = min(k, pts.shape[0])
    n_chunks = (n + 63) // 64
    for c in nb.prange(n_chunks):
        best_d = np.empty(kk, dtype=np.float32)
        best_j = np.empty(kk, dtype=np.int64)
        for i in range(c * 64, min(n, (c + 1) * 64)):
            _knn_one(i, q, kk, pts, order, cell_keys, cell_start, origin, cell, dims, best_d, best_j, out_idx, out_d2)


def knn(search: RadiusSearch, queries: np.ndarray, k: int):
    """(indices (n, k) int64, squared distances (n, k) float32) of the k nearest points,
    ascending (PCL ``nearestKSearch``); k is capped at the number of points."""
    q = np.ascontiguousarray(queries, dtype=np.float32).reshape(-1, 3)
    kk = min(int(k), search.n_points)
    idx = np.empty((len(q), kk), dtype=np.int64)
    d2 = np.empty((len(q), kk), dtype=np.float32)
    if len(q) and kk:
        knn_kernel(q, kk, *search.grid(), idx, d2)
    return idx, d2


@nb.njit(cache=True, error_model="numpy")
def find_root(parent, i):
    """Union-find root of ``i`` with path halving (the clustering kernels share it)."""
    while parent[i] != i:
        parent[i] = parent[parent[i]]
        i = parent[i]
    return i


@nb.njit(cache=True, error_model="numpy")
def components_kernel(r2, ring, pts, order, cell_keys, cell_start, origin, cell, dims, labels):
    """Connected components of the 'closer than the radius' graph (union-find over the grid).

    Walked cell by cell: each row of cells that can hold a neighbour is looked up once for all
    the points of a cell, and only the rows after the cell's own (higher z, or the same z and
    higher y) and the points after each point in cell order, so each pair is visited once. A
    point already joined to the query's component (its parent is the query's root) is passed
    without a distance test. A component's label is its first point in cell order, whatever the
    order of the unions."""
    n = pts.shape[0]
    parent = np.arange(n)
    for c in range(cell_keys.shape[0]):
        key = cell_keys[c]
        cx = key % dims[0]
        cy = (key // dims[0]) % dims[1]
        cz = key // (dims[0] * dims[1])
        s0, e0 = cell_start[c], cell_start[c + 1]
        for iz in range(cz, cz + ring + 1):
            for iy in range(cy if iz == cz else cy - ring, cy + ring + 1):
                s, e = _row_span(cell_keys, cell_start, dims, cx - ring, cx + ring, iy, iz)
                if e <= s0 + 1:
                    continue  # the row holds no point after this cell's
                for i in range(s0, e0):
                    qx, qy, qz = pts[i, 0], pts[i, 1], pts[i, 2]
                    a = find_root(parent, i)  # kept the root of i's component through the unions below
                    for j in range(max(s, i + 1), e):
                        if parent[j] == a:
                            continue
                        if sqdist(pts[j, 0], pts[j, 1], pts[j, 2], qx, qy, qz) < r2:
                            b = find_root(parent, j)
                            if a < b:
                                parent[b] = a
                            elif b < a:
                                parent[a] = b
                                a = b
    for i in range(n):
        labels[order[i]] = find_root(parent, i)
