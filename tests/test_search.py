"""The shared neighbour search: exact against brute force, and bounded work far from every point."""

from __future__ import annotations

import faulthandler
from pathlib import Path

import numpy as np
import pytest

from conftest import WASHINGTON
from dbn3d import PointCloud, RadiusSearch, read_cloud
from dbn3d.errors import Dbn3dWarning
from dbn3d.filters import voxel_grid
from dbn3d.search import knn


@pytest.fixture
def no_hang():
    """Turn a hang into a failure: after 300 s the process prints its tracebacks and exits
    (a guard, not a timing: the work takes seconds; a signal handler could not interrupt a
    numba kernel, faulthandler's watchdog thread can)."""
    faulthandler.dump_traceback_later(300, exit=True)
    yield
    faulthandler.cancel_dump_traceback_later()


def _brute_knn(points, queries, k):
    d2 = ((queries[:, None, :].astype(np.float64) - points[None, :, :]) ** 2).sum(-1)
    order = np.argsort(d2, axis=1, kind="stable")[:, :k]
    return np.take_along_axis(d2, order, axis=1)


@pytest.mark.parametrize("far", [0.0, 10.0, 1000.0, 1e6])
def test_knn_is_exact_with_a_point_far_from_the_rest(far, no_hang):
    rng = np.random.default_rng(0)
    pts = rng.uniform(0, 0.2, (3000, 3)).astype(np.float32)
    if far:
        pts = np.vstack([pts, [[far, 0.1, 0.1]]]).astype(np.float32)
    search = RadiusSearch(pts, 0.009)
    idx, d2 = knn(search, pts, 25)
    expect = _brute_knn(pts, pts, 25)
    np.testing.assert_allclose(d2, expect, rtol=1e-5, atol=1e-9)
    if far:  # the stray point's neighbours are the nearest of the rest, found by the full scan
        assert idx[-1, 0] == len(pts) - 1 and d2[-1, 1] > (far - 0.3) ** 2


@pytest.mark.parametrize("cell", [0.002, 0.006, 0.02])
def test_knn_is_exact_where_the_cube_of_cells_must_grow(cell, no_hang):
    # a thin shell with a bald patch, queried from on, inside and outside it: many queries need a
    # second or third ring of cells, where the search skips the cells the first ring rules out
    rng = np.random.default_rng(1)
    v = rng.normal(size=(4000, 3))
    v /= np.linalg.norm(v, axis=1, keepdims=True)
    v = v[v[:, 2] < 0.8]
    pts = (0.05 * v * rng.uniform(0.98, 1.02, (len(v), 1))).astype(np.float32)
    queries = np.vstack([pts[::7], 0.5 * pts[::13], 1.6 * pts[::13], [[0, 0, 0.06]]]).astype(np.float32)
    idx, d2 = knn(RadiusSearch(pts, cell), queries, 25)
    brute = ((queries[:, None, :].astype(np.float64) - pts[None, :, :]) ** 2).sum(-1)
    np.testing.assert_array_equal(idx, np.argsort(brute, axis=1, kind="stable")[:, :25])
    np.testing.assert_allclose(d2, np.sort(brute, axis=1)[:, :25], rtol=1e-5, atol=1e-12)


def test_predict_with_a_stray_point_a_kilometre_away(no_hang):
    from dbn3d.pipeline import describe

    cloud = read_cloud(WASHINGTON / "rgbd-dataset_pcd_ascii" / "bowl_2_1_1.pcd")
    stray = PointCloud(np.vstack([cloud.xyz, cloud.xyz[:1] + np.float32([1000.0, 0, 0])]),
                       rgb=np.vstack([cloud.rgb, cloud.rgb[:1]]))
    clean = describe(cloud, global_descriptor="colour-shape")
    with pytest.warns(Dbn3dWarning, match="1 stray point far from the object ignored"):
        far = describe(stray, global_descriptor="colour-shape")
    np.testing.assert_array_equal(far.descriptors, clean.descriptors)
    np.testing.assert_array_equal(far.global_descriptor, clean.global_descriptor)


def test_predict_names_the_file_a_warning_is_about(no_hang, tmp_path, capsys):
    """``dbn3d predict A B``: the stray-point warning says which file, as a ``dbn3d: warning:`` line
    (not Python's module:line and source line) and in that file's JSON entry; the clean file has none."""
    import json

    from dbn3d import write_cloud
    from dbn3d.cli import main

    cloud = read_cloud(WASHINGTON / "rgbd-dataset_pcd_ascii" / "bowl_2_1_1.pcd")
    stray = PointCloud(np.vstack([cloud.xyz, cloud.xyz[:1] + np.float32([1000.0, 0, 0])]),
                       rgb=np.vstack([cloud.rgb, cloud.rgb[:1]]))
    clean_file, stray_file = tmp_path / "clean.pcd", tmp_path / "stray.pcd"
    write_cloud(clean_file, cloud)
    write_cloud(stray_file, stray)
    assert main(["predict", str(clean_file), str(stray_file), "--json"]) == 0
    out = capsys.readouterr()
    entries = {Path(e["file"]).name: e for e in json.loads(out.out)}
    expected = f"{stray_file}: 1 stray point far from the object ignored"
    assert f"dbn3d: warning: {expected}" in out.err and "Dbn3dWarning" not in out.err
    assert entries["stray.pcd"]["warnings"][0].startswith(expected) and "warnings" not in entries["clean.pcd"]
    assert entries["stray.pcd"]["label"] == entries["clean.pcd"]["label"]


@pytest.mark.parametrize("workers", [1, 2])
def test_extract_names_the_view_a_warning_is_about(no_hang, tmp_path, capsys, workers):
    """``dbn3d extract``: a view's warning names that view's file, as one ``dbn3d: warning:`` line,
    also when a Dask worker process described the view (its warnings were printed there, or lost,
    and named no file: "store.py:124: Dbn3dWarning: 33 stray points ..."); the store is complete."""
    from dbn3d import write_cloud
    from dbn3d.cli import main

    cloud = read_cloud(WASHINGTON / "rgbd-dataset_pcd_ascii" / "bowl_2_1_1.pcd")
    stray = PointCloud(np.vstack([cloud.xyz, cloud.xyz[:1] + np.float32([1000.0, 0, 0])]),
                       rgb=np.vstack([cloud.rgb, cloud.rgb[:1]]))
    data = tmp_path / "d"
    data.mkdir()
    write_cloud(data / "bowl_2_1_1.pcd", cloud)
    write_cloud(data / "bowl_2_1_2.pcd", stray)
    assert main(["extract", str(data), "-o", str(tmp_path / "s"), "--quiet", "--workers", str(workers)]) == 0
    err = capsys.readouterr().err.strip().splitlines()
    lines = [e for e in err if "stray" in e]
    assert lines == [f"dbn3d: warning: {data / 'bowl_2_1_2.pcd'}: 1 stray point far from the object ignored "
                     "(over 1 m and 10x the object's size from its median point)"], err
    assert not any("Dbn3dWarning" in e or "store.py" in e or "Traceback" in e for e in err), err  # nor Dask's log
    from dbn3d.store import FeatureStore

    assert len(FeatureStore(tmp_path / "s")) == 2


def test_extract_names_three_views_of_a_warning_and_sums_up_the_rest(no_hang, tmp_path, capsys):
    """A real dataset warns of a few stray background pixels in hundreds of views: the first three
    views are named one a line, the rest in one line with their count and the worst of them."""
    from dbn3d import write_cloud
    from dbn3d.cli import main

    cloud = read_cloud(WASHINGTON / "rgbd-dataset_pcd_ascii" / "bowl_2_1_1.pcd")
    data = tmp_path / "d"
    data.mkdir()
    for frame, strays in enumerate([2, 3, 4, 9, 5, 6], start=1):
        far = cloud.xyz[:1] + np.float32([1000.0, 0, 0]) + np.float32([0, 1, 0]) * np.arange(strays, dtype="f4")[:, None]
        write_cloud(data / f"bowl_2_1_{frame}.pcd", PointCloud(np.vstack([cloud.xyz, far]),
                                                             rgb=np.vstack([cloud.rgb, cloud.rgb[:strays]])))
    store = tmp_path / "s"
    assert main(["extract", str(data), "-o", str(store), "--quiet", "--workers", "1"]) == 0
    lines = [e for e in capsys.readouterr().err.strip().splitlines() if "stray" in e]
    assert lines[:3] == [f"dbn3d: warning: {data / f'bowl_2_1_{i}.pcd'}: {n} stray points far from the object ignored "
                         "(over 1 m and 10x the object's size from its median point)" for i, n in ((1, 2), (2, 3), (3, 4))]
    assert len(lines) == 4 and lines[3].startswith(f"dbn3d: warning: {store}: 3 more views: stray points far from the object ignored (over 1 m")
    assert lines[3].endswith("; the most: bowl_2_1_4 (9), bowl_2_1_6 (6), bowl_2_1_5 (5)"), lines[3]


def test_cloud_in_millimetres_and_absurd_radii_are_named_unit_mistakes(no_hang):
    from dbn3d.pipeline import describe

    cloud = read_cloud(WASHINGTON / "rgbd-dataset_pcd_ascii" / "bowl_2_1_1.pcd")
    mm = PointCloud(cloud.xyz * 1000, rgb=cloud.rgb)
    with pytest.raises(ValueError, match="is the cloud in millimetres"):
        describe(mm)
    for kwargs in ({"normal_radius": 1000.0}, {"support_radius": 1e9}, {"normal_radius": float("inf")},
                   {"normal_radius": 3.9e-123}, {"support_radius": 5e-5}):
        with pytest.raises(ValueError, match="radii are metres, between 0.0001 and 1"):
            describe(cloud, **kwargs)
    # the smallest radius allowed, under the default support: described (no normals within 0.1 mm, so no
    # descriptor), in the time a view takes, not with a grid of 0.1 mm cells walked 500 cells wide
    d = describe(cloud, normal_radius=1e-4)
    assert len(d.descriptors) == 0 and d.reason


def test_a_search_too_fine_for_its_cloud_or_its_query_is_a_clear_error(no_hang):
    cloud = read_cloud(WASHINGTON / "rgbd-dataset_pcd_ascii" / "bowl_2_1_1.pcd")
    with pytest.raises(ValueError, match="RadiusSearch: radius 1e-123 m too small for the extent of the cloud"):
        RadiusSearch(cloud.xyz, 1e-123)
    search = RadiusSearch(cloud.xyz, 1e-4)
    with pytest.raises(ValueError, match="radius 0.05 m is .* cells of a grid of 0.0001 m cells"):
        search.query(cloud.xyz[:3], 0.05)
    for leaf in (1e-123, 1e-40):  # below float32's range, and its inverse beyond it: PCL's overflow warning
        with pytest.warns(Dbn3dWarning, match=f"leaf {leaf} is too small for this cloud"):
            assert len(voxel_grid(cloud, leaf)) == len(cloud)


def test_absurd_dataset_sizes_are_refused_before_any_work(tmp_path):
    from dbn3d.cli import main

    assert main(["generate", str(tmp_path / "g"), "--instances", "1000000", "--quiet"]) == 2
    assert not (tmp_path / "g").exists()
