"""Filters: the voxel grid against PCL 1.13 (pclref fixtures), object segmentation on PCL's real
scene, outlier removal and cropping."""

import numpy as np
import pytest
from scipy.spatial import cKDTree

from conftest import PCL, PCLREF
from dbn3d import PointCloud, read_cloud
from dbn3d.filters import voxel_grid


@pytest.mark.parametrize("leaf", ["0.005", "0.01"])
def test_voxel_grid_matches_pcl(leaf):
    ref = np.load(PCLREF / f"milk_color_voxel{leaf}.npz")["points"]  # x, y, z, r, g, b in PCL's order
    ours = voxel_grid(read_cloud(PCL / "milk_color.pcd"), float(leaf))
    assert len(ours) == len(ref)
    np.testing.assert_allclose(ours.xyz, ref[:, :3], atol=1e-6)  # same order, not only same set
    np.testing.assert_array_equal(ours.rgb, ref[:, 3:].astype(np.uint8))


def test_segment_object_finds_the_milk_carton_in_the_real_scene():
    """PCL's recognition test scene; milk.pcd is the carton model cut from it."""
    from dbn3d.filters import segment_object

    scene = read_cloud(PCL / "milk_cartoon_all_small_clorox.pcd")
    milk = read_cloud(PCL / "milk.pcd")
    carton = segment_object(scene, seed=0)
    near_model, _ = cKDTree(carton.xyz).query(milk.xyz)
    near_segment, _ = cKDTree(milk.xyz).query(carton.xyz)
    assert (near_model < 0.005).mean() > 0.95  # the carton is found ...
    assert (near_segment < 0.005).mean() > 0.95  # ... and nothing else: no table, no bottle


def test_outlier_filters_remove_isolated_points():
    from dbn3d.filters import crop_box, radius_outlier_removal, statistical_outlier_removal

    cloud = read_cloud(PCL / "milk.pcd")
    far = PointCloud(np.vstack([cloud.xyz, [[1.0, 1.0, 1.0], [-1.0, 2.0, 0.5]]]))
    assert len(radius_outlier_removal(far, 0.01, 3)) == len(cloud)
    sor = statistical_outlier_removal(far, 20, 2.0)
    assert len(sor) <= len(cloud) and not (sor.xyz == np.float32(1.0)).all(axis=1).any()
    lo, hi = cloud.bounds()
    assert len(crop_box(far, lo, hi)) == len(cloud)
    assert len(crop_box(far, lo, hi, negative=True)) == 2


def test_column_extremes_and_unique_inverse_are_numpy_s():
    """The fast column minimum / maximum and the counting unique give numpy's own answers, for keys
    dense enough to count and keys so sparse that they are sorted."""
    from dbn3d._arrays import column_max, column_min, unique_inverse

    rng = np.random.default_rng(3)
    a = rng.normal(size=(5000, 3)).astype(np.float32)
    assert (column_min(a) == a.min(axis=0)).all() and (column_max(a) == a.max(axis=0)).all()
    assert column_min(a).dtype == np.float32
    for high in (50, 10**12):
        keys = rng.integers(0, high, size=3000)
        _, inverse, counts = np.unique(keys, return_inverse=True, return_counts=True)
        got_inverse, got_counts = unique_inverse(keys)
        assert (got_inverse == inverse).all() and (got_counts == counts).all()
    assert [len(x) for x in unique_inverse(np.empty(0, np.int64))] == [0, 0]


def test_plane_ransac_finds_the_larger_plane_or_the_one_the_axis_allows():
    """Two planes of known equation: a floor z = -0.5 (3,000 points) and a wall x = 1 (5,000):
    the larger wins; with the up axis z and 30 degrees of tilt, only the floor is admissible.
    The normal comes back oriented to the origin's side (d > 0)."""
    from dbn3d.filters import best_plane_hypothesis, fit_plane_ransac

    rng = np.random.default_rng(0)
    floor = np.c_[rng.uniform(-1, 1, (3000, 2)), np.full(3000, -0.5)]
    wall = np.c_[np.ones(5000), rng.uniform(-1, 1, (5000, 2))]
    pts = np.vstack([floor, wall]) + rng.normal(0, 0.002, (8000, 3))
    normal, d, inliers = fit_plane_ransac(pts, 0.01, seed=0)
    np.testing.assert_allclose(normal, [-1, 0, 0], atol=1e-2)  # the wall x = 1, normal towards the origin
    assert d == pytest.approx(1.0, abs=2e-3) and inliers[3000:].mean() > 0.99 and inliers[:3000].mean() < 0.01  # the floor meets the wall at x = 1
    triples = rng.integers(0, len(pts), (400, 3))
    normal, d, count = best_plane_hypothesis(pts, triples, pts, 0.01, iterations=100, axis=[0, 0, 1], max_tilt=30,
                                             adaptive=True)
    np.testing.assert_allclose(normal, [0, 0, 1], atol=2e-2)
    assert d == pytest.approx(0.5, abs=1e-2) and 2900 < count < 3100  # with the wall's band at z = -0.5
    flat = rng.integers(0, 3000, (400, 3))  # triples of the floor alone: no plane within 45 degrees of x
    assert best_plane_hypothesis(pts, flat, pts, 0.01, axis=[1, 0, 0], max_tilt=45)[0] is None


@pytest.mark.parametrize("tolerance", [0.02, 0.1])
def test_euclidean_clusters_are_the_connected_components_of_the_radius_graph(tolerance):
    """PCL's Euclidean clusters are the connected components of the graph that links points
    closer than the tolerance: checked against scipy's components of that graph (pairs from a
    k-d tree, kept when their float32 squared distance is below float32(tolerance²), PCL's test),
    on clumps, strands and stray points; labels by size (0 the largest), -1 below ``min_size``."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    from dbn3d.filters import euclidean_clusters

    rng = np.random.default_rng(7)
    clumps = [rng.normal(c, 0.01 + 0.02 * rng.random(), size=(int(rng.integers(20, 600)), 3))
              for c in rng.uniform(-0.5, 0.5, size=(40, 3))]
    strand = np.c_[np.linspace(-0.6, 0.6, 300), np.zeros(300), np.zeros(300)] * tolerance * 2
    xyz = np.vstack([*clumps, strand, rng.uniform(-1, 1, size=(200, 3))]).astype(np.float32)
    xyz = xyz[rng.permutation(len(xyz))]
    pairs = cKDTree(xyz.astype(np.float64)).query_pairs(tolerance * 1.001, output_type="ndarray")
    d = xyz[pairs[:, 0]] - xyz[pairs[:, 1]]
    close = ((d[:, 0] * d[:, 0] + d[:, 1] * d[:, 1]) + d[:, 2] * d[:, 2]) < np.float32(tolerance * tolerance)
    pairs = pairs[close]
    graph = coo_matrix((np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])), shape=(len(xyz), len(xyz)))
    _, truth = connected_components(graph, directed=False)
    sizes = np.bincount(truth)
    assert 5 < (sizes >= 10).sum() < len(sizes)  # several clusters, and crumbs below min_size
    labels = euclidean_clusters(xyz, tolerance, min_size=10)
    kept = sizes[truth] >= 10
    assert ((labels == -1) == ~kept).all()
    # the same partition of the kept points, the labels ranked by size
    pair_of = {(int(a), int(b)) for a, b in zip(truth[kept], labels[kept], strict=True)}
    assert len(pair_of) == len({a for a, _ in pair_of}) == len({b for _, b in pair_of})
    ours = np.bincount(labels[kept])
    assert (np.diff(ours) <= 0).all() and sorted(ours) == sorted(sizes[sizes >= 10])


# ------------------------------------------------------------------ shadow points
def _plane_seen_at(angles_deg, distance=1.0):
    """Points of the plane z = distance seen from the origin at the given incidence angles, with
    the plane's normal (towards the sensor): the angle between normal and ray is the angle."""
    t = np.radians(np.asarray(angles_deg, float))
    xyz = np.c_[distance * np.tan(t), np.zeros(len(t)), np.full(len(t), distance)].astype(np.float32)
    return PointCloud(xyz), np.tile(np.float32([0, 0, -1]), (len(t), 1))


def test_shadow_points_are_those_seen_beyond_the_angle_at_any_range_and_from_the_viewpoint():
    from dbn3d.filters import remove_shadow_points

    angles = np.array([0.0, 30.0, 60.0, 69.0, 71.0, 80.0, 85.0])
    for distance in (0.5, 1.0, 3.0):
        cloud, normals = _plane_seen_at(angles, distance)
        kept = remove_shadow_points(cloud, normals, max_angle=70.0)
        np.testing.assert_allclose(np.degrees(np.arctan2(kept.xyz[:, 0], kept.xyz[:, 2])), angles[angles <= 70], atol=1e-4)
        shadows = remove_shadow_points(cloud, normals, max_angle=70.0, negative=True)
        assert len(shadows) == int((angles > 70).sum())
    # PCL's test, |n . p| >= threshold, is the same for points 1 m from the sensor
    cloud, normals = _plane_seen_at(angles)
    unit = cloud.xyz / np.linalg.norm(cloud.xyz, axis=1, keepdims=True)
    pcl_kept = np.abs((normals * unit).sum(axis=1)) >= np.cos(np.radians(80.0))
    assert len(remove_shadow_points(PointCloud(unit), normals, max_angle=80.0)) == int(pcl_kept.sum())
    # the sensor at the cloud's viewpoint: the same scene moved with its sensor, the same points
    moved = PointCloud(cloud.xyz + np.float32([0.3, -0.2, 0.5]), viewpoint=[0.3, -0.2, 0.5, 1, 0, 0, 0])
    assert len(remove_shadow_points(moved, normals)) == len(remove_shadow_points(cloud, normals))


def test_shadow_points_keep_unjudged_points_and_refuse_bad_arguments():
    from dbn3d.filters import remove_shadow_points

    cloud, normals = _plane_seen_at([10.0, 85.0, 20.0])
    normals[1] = np.nan  # a normal not estimated: kept
    xyz = np.vstack([cloud.xyz, [[np.nan, 0, 1]]]).astype(np.float32)
    kept = remove_shadow_points(PointCloud(xyz, dense=False), np.vstack([normals, [[0, 0, -1]]]))
    assert len(kept) == 3 and np.isfinite(kept.xyz).all()
    for bad in (0, 91, -5, True, "70"):
        with pytest.raises(ValueError, match="max_angle must be degrees"):
            remove_shadow_points(cloud, normals, max_angle=bad)
    with pytest.raises(ValueError, match="has no normals"):
        remove_shadow_points(cloud)
    with pytest.raises(ValueError, match=r"normals must be \(3, 3\)"):
        remove_shadow_points(cloud, normals[:2])


def test_the_veil_of_a_real_apple_crop_is_removed_and_the_apple_kept():
    """A real Washington crop whose mask keeps the mixed pixels trailing behind the apple's rim:
    read as it is, its longest 2-98 % extent is over twice the apple's (about 7 cm: the published
    sizes of apples are 6-9 cm across); without its shadow points, the apple's."""
    from conftest import DATA
    from dbn3d.datasets.washington import load_view, scan
    from dbn3d.features.whole import SHAPE_EXTENTS, shape_statistics
    from dbn3d.filters import remove_shadow_points
    from dbn3d.normals import estimate_normals

    (view,) = scan(DATA / "washington-apples", kinds=("crop",))
    cloud = load_view(view)
    cloud = cloud.select(cloud.finite_mask())
    before = shape_statistics(cloud)[SHAPE_EXTENTS:SHAPE_EXTENTS + 3]
    kept = remove_shadow_points(cloud, estimate_normals(cloud, 0.01)[0])
    after = shape_statistics(kept)[SHAPE_EXTENTS:SHAPE_EXTENTS + 3]
    assert before.max() > 0.14 and 0.06 < after.max() < 0.08, (before, after)
    assert len(kept) > 0.95 * len(cloud)
