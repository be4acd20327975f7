"""The synthetic Washington-style dataset: files the readers load unchanged, determinism,
resumption, styles, bad input, and realism measured against the real Washington views."""

import hashlib
import json
import sys

import numpy as np
import pytest

from conftest import WASHINGTON
from dbn3d.cli import main
from dbn3d.datasets.synthetic import CATEGORIES, GeneratorError, generate
from dbn3d.datasets.washington import load_view, scan
from dbn3d.normals import estimate_normals


def _digest(root, categories=None):
    """The SHA-256 of every generated file under ``root`` (or under its ``categories`` folders)."""
    h = hashlib.sha256()
    files = sorted(root.rglob("*")) if categories is None else sorted(p for c in categories for p in (root / c).rglob("*"))
    for p in files:
        if p.is_file() and p.name != "overview.png":
            h.update(p.relative_to(root).as_posix().encode())
            h.update(p.read_bytes())
    return h.hexdigest()


@pytest.fixture(scope="module")
def small(tmp_path_factory):
    root = tmp_path_factory.mktemp("syn") / "data"
    generate(root, instances=2, frames=3, seed=3, workers=2, progress=False)
    return root


def test_generated_views_load_through_the_washington_readers(small):
    views = scan(small, releases="all")
    assert len(views) == 10 * 2 * 3 * 3 * 2  # categories x instances x videos x frames x (crop, pcd)
    best = scan(small)  # each view once, its PCD: what a fit on scan's result must train on
    assert len(best) == 10 * 2 * 3 * 3 and {v.kind for v in best} == {"pcd"}
    assert [v.kind for v in scan(small, kinds=("crop", "pcd"))] == ["crop"] * len(best)
    assert {v.video for v in views} == {1, 2, 4}
    record = json.loads((small / "dataset.json").read_text())
    assert record["seed"] == 3 and record["categories"] == list(CATEGORIES)
    assert (small / "overview.png").stat().st_size > 1000
    for v in views[::17]:
        cloud = load_view(v)
        assert len(cloud) > 100 and cloud.has_color and cloud.pixels is not None


def test_crop_and_pcd_of_a_generated_view_agree(small):
    views = {v.kind: v for v in scan(small, releases="all") if v.name == "coffee_mug_1_2_2"}
    crop, pcd = load_view(views["crop"]), load_view(views["pcd"])
    np.testing.assert_array_equal(crop.pixels, pcd.pixels)
    np.testing.assert_allclose(crop.xyz, pcd.xyz, atol=1e-6)
    np.testing.assert_array_equal(crop.rgb, pcd.rgb)


def test_same_seed_gives_byte_identical_files_and_resumes_after_a_kill(small, tmp_path):
    again = tmp_path / "again"
    some = ["apple", "coffee_mug", "notebook"]  # a category's views are its own: the same bytes in any selection
    generate(again, categories=some, instances=2, frames=3, seed=3, workers=1, progress=False)
    assert _digest(again, some) == _digest(small, some)
    # a run killed half-way leaves complete views and maybe orphan image files; it resumes
    pcds = sorted(again.rglob("*.pcd"))
    for pcd in pcds[::3]:
        pcd.unlink()
    # the view being written when the run died: its images are there (one garbled), its PCD not
    pcds[0].with_name(pcds[0].name.replace(".pcd", "_crop.png")).write_bytes(b"partial")
    pcds[3].with_name(pcds[3].name.replace(".pcd", "_depthcrop.png")).unlink()
    generate(again, categories=some, instances=2, frames=3, seed=3, workers=2, progress=False)
    assert _digest(again, some) == _digest(small, some)


def test_other_seed_and_shifted_style_differ(small, tmp_path):
    shifted = tmp_path / "shifted"
    generate(shifted, categories=["apple"], instances=1, frames=1, seed=3, style="shifted", progress=False)
    a = load_view([v for v in scan(small, kinds=("pcd",)) if v.name == "apple_1_2_1"][0])
    b = load_view([v for v in scan(shifted, kinds=("pcd",)) if v.name == "apple_1_2_1"][0])
    assert np.abs(a.rgb.astype(int).mean(0) - b.rgb.astype(int).mean(0)).max() > 5  # re-drawn colours
    assert json.loads((shifted / "dataset.json").read_text())["sensor"]["noise_scale"] > 0.45


def test_randomized_style_draws_a_sensor_per_view_and_an_instance_per_seed(small, tmp_path):
    from dbn3d.datasets.synthetic.sensor import RANDOMIZATION, STYLES

    rnd = tmp_path / "randomized"
    generate(rnd, categories=["apple", "food_box"], instances=2, frames=2, seed=3, style="randomized",
             workers=1, progress=False)
    record = json.loads((rnd / "dataset.json").read_text())
    assert record["style"] == "randomized" and record["sensor"]["randomization"]["blur_px"] == list(RANDOMIZATION["blur_px"])
    # the washington record has none of the photographic parameters (old datasets still match)
    assert "blur_px" not in json.loads((small / "dataset.json").read_text())["sensor"]
    assert not STYLES["washington"].randomize and STYLES["randomized"].randomize
    again = tmp_path / "again"
    generate(again, categories=["apple", "food_box"], instances=2, frames=2, seed=3, style="randomized",
             workers=2, progress=False)
    assert _digest(again) == _digest(rnd)  # reproducible from the seed, whatever the workers
    views = {v.name: load_view(v) for v in scan(rnd, kinds=("pcd",))}
    plain = {v.name: load_view(v) for v in scan(small, kinds=("pcd",)) if v.category in ("apple", "food_box")}
    # the background is a bright turntable and wall, not a dark room; the crops are blurred
    from PIL import Image

    def top_row(root):
        return np.asarray(Image.open(next(root.rglob("apple_1_2_1_crop.png"))), float)[0].mean()

    assert top_row(rnd) > 100 and top_row(rnd) > top_row(small) + 30
    # sizes move by the instance scale: the two datasets' apples differ in extent
    ext = {k: np.ptp(c.xyz, axis=0).max() for k, c in views.items()}
    ext0 = {k: np.ptp(c.xyz, axis=0).max() for k, c in plain.items()}
    assert any(abs(ext[k] / ext0[k] - 1) > 0.05 for k in ext if k in ext0)
    # colours vary between the views of one instance (exposure, white balance)
    means = [views[f"apple_1_{v}_1"].rgb.mean() for v in (1, 2, 4)]
    assert np.ptp(means) > 3


@pytest.mark.parametrize("kwargs, message", [
    ({"categories": ["kiwi"]}, "unknown category kiwi"),
    ({"categories": ["bowl", "cap", "bowl"]}, "category bowl given more than once"),
    ({"instances": 0}, "--instances must be at least 1"),
    ({"frames": -2}, "--frames must be at least 1"),
    ({"style": "fancy"}, "--style must be one of"),
    ({"distance": (1.3, 0.9)}, "--distance must be LOW <= HIGH within 0.5-3 m"),
    ({"distance": (0.1, 0.2)}, "--distance must be LOW <= HIGH within 0.5-3 m"),
    ({"distance": "far"}, "--distance must be two numbers of metres"),
    ({"elevation": (40, 20)}, "--elevation must be LOW <= HIGH within 0-85 degrees"),
    ({"elevation": (10, 90)}, "--elevation must be LOW <= HIGH within 0-85 degrees"),
    ({"elevation": "low"}, "--elevation must be two numbers of degrees"),
])
def test_bad_arguments_raise_and_write_nothing(tmp_path, kwargs, message):
    with pytest.raises(GeneratorError, match=message):
        generate(tmp_path / "out", progress=False, **kwargs)
    assert not (tmp_path / "out").exists()


def test_folder_with_another_dataset_is_refused_unless_overwrite(small, tmp_path, capsys):
    assert main(["generate", str(small), "--instances", "1", "--frames", "1", "--quiet"]) == 2
    assert "holds another dataset" in capsys.readouterr().err
    other = tmp_path / "notes"
    other.mkdir()
    (other / "thesis.txt").write_text("precious")
    assert main(["generate", str(other), "--quiet"]) == 2
    assert (other / "thesis.txt").read_text() == "precious"
    replaced = tmp_path / "replaced"
    generate(replaced, categories=["marker"], instances=1, frames=1, progress=False)
    generate(replaced, categories=["bowl"], instances=1, frames=1, overwrite=True, progress=False)
    assert {v.category for v in scan(replaced)} == {"bowl"}


@pytest.mark.skipif(sys.platform != "linux", reason="file modes and capabilities")
def test_unwritable_folder_gives_one_line(tmp_path):
    from conftest import main_as_unprivileged_user

    locked = tmp_path / "locked"
    locked.mkdir()
    locked.chmod(0o500)
    try:
        code, output = main_as_unprivileged_user(["generate", str(locked / "data"), "--quiet"])
    finally:
        locked.chmod(0o700)
    assert code == 2 and output.strip() == f"dbn3d: error: {locked / 'data'}: cannot write there (Permission denied)", output


def _stats(cloud):
    y = cloud.xyz[:, 1]
    cloud = cloud.select(np.abs(y - np.median(y)) < 0.15)  # drop stray background pixels of real masks
    lo, hi = np.percentile(cloud.xyz, 2, axis=0), np.percentile(cloud.xyz, 98, axis=0)
    _, curvature = estimate_normals(cloud, 0.01)
    return len(cloud), hi - lo, np.percentile(cloud.xyz[:, 1], [2, 98]), np.nanpercentile(curvature, 25)


REAL_VIEWS = ["bowl_1_1_1:crop", "bowl_2_1_1:pcd", "calculator_1_4_214:pcd", "cell_phone_1_1_1:pcd",
              "food_bag_1_1_1:pcd", "food_box_1_1_1:crop", "notebook_1_1_1:pcd"]


@pytest.mark.parametrize("view_id", REAL_VIEWS)
def test_synthetic_views_resemble_the_real_ones(small, view_id):
    """Same category, same elevation (video), every synthetic instance and frame of that video:
    point count 0.5-2x, extents 0.6-1.6x (per axis, the extent along the view sorted), depth
    0.6-0.9 m, flat-part noise (25th percentile of the 1 cm surface variation) within 0.33-3x."""
    real = {v.view_id: v for v in scan(WASHINGTON)}[view_id]
    n_real, ext_real, _, noise_real = _stats(load_view(real))
    synthetic = [v for v in scan(small, kinds=("pcd",)) if v.category == real.category and v.video == real.video]
    stats = [_stats(load_view(v)) for v in synthetic]
    n_syn = np.median([s[0] for s in stats])
    ext_syn = np.median([np.sort(s[1]) for s in stats], axis=0)
    noise_syn = np.median([s[3] for s in stats])
    assert 0.5 <= n_syn / n_real <= 2.0
    ratio = ext_syn / np.sort(ext_real)
    assert (ratio >= 0.6).all() and (ratio <= 1.6).all(), ratio
    for s in stats:
        assert 0.6 <= s[2][0] and s[2][1] <= 0.9
    assert 1 / 3 <= noise_syn / noise_real <= 3


def test_a_distance_range_places_each_video_s_camera_within_it(tmp_path):
    """``distance=(low, high)``: each video of an instance is seen from its own distance in that
    range (the turntable's centre; the object's points a few cm nearer or farther), recorded in
    dataset.json; the default turntable distance (0.72-0.82 m) is another, nearer range."""
    near = generate(tmp_path / "near", categories=["bowl"], instances=1, frames=2, seed=0, progress=False)
    record = generate(tmp_path / "far", categories=["bowl"], instances=1, frames=2, seed=0, progress=False,
                      distance=(1.2, 1.3))
    assert near["camera"]["distance_m"] == [0.72, 0.82] and record["camera"]["distance_m"] == [1.2, 1.3]
    ranges = {}
    for name in ("near", "far"):
        for view in scan(tmp_path / name, kinds=("pcd",)):
            xyz = load_view(view).xyz
            ranges.setdefault(name, []).append(np.median(np.linalg.norm(xyz, axis=1)))
    assert max(ranges["near"]) < 0.9 and all(1.15 < d < 1.45 for d in ranges["far"])
    assert len({round(d, 2) for d in ranges["far"]}) > 1  # the videos' distances differ



def test_an_elevation_range_gives_each_video_its_third_of_it(tmp_path):
    """``elevation=(low, high)``: video 1 is seen from the lowest third of the range, 2 the middle,
    4 the highest, recorded in dataset.json. Measured on a notebook lying on the turntable: the
    angle between the camera's optical axis (the views' y axis) and the notebook's plane is the
    camera's elevation; the default videos are at 30, 45 and 60 degrees."""
    def elevations(root):
        out = {}
        for view in scan(root, kinds=("pcd",)):
            xyz = load_view(view).xyz
            normal = np.linalg.svd(xyz - xyz.mean(axis=0), full_matrices=False)[2][2]
            out.setdefault(view.video, []).append(np.degrees(np.arcsin(abs(normal[1]))))
        return {v: float(np.mean(e)) for v, e in out.items()}

    default = generate(tmp_path / "d", categories=["notebook"], instances=1, frames=2, seed=0, progress=False)
    record = generate(tmp_path / "low", categories=["notebook"], instances=1, frames=2, seed=0, progress=False,
                      elevation=(10, 19))
    assert default["camera"]["elevation_deg"] == {"1": 30, "2": 45, "4": 60}
    assert record["camera"]["elevation_deg"] == [10, 19]
    for video, deg in elevations(tmp_path / "d").items():
        assert abs(deg - {1: 30, 2: 45, 4: 60}[video]) < 4, (video, deg)
    low = elevations(tmp_path / "low")
    for video, (lo, hi) in {1: (10, 13), 2: (13, 16), 4: (16, 19)}.items():
        assert lo - 3 < low[video] < hi + 3, (video, low[video])
    assert low[1] < low[2] < low[4] < 25

# The published dimensions the RGB-D Scenes and household families are drawn from (shapes.py's docstring),
# as sorted extents (smallest first, metres): a cap's height, its width (brim or crown), its length
# crown and brim; a cereal carton's depth, width, height; a can's diameter (twice) and height; a
# flashlight's body or head diameter (twice) and length.
PUBLISHED_SIZES = {"cap": ((0.09, 0.15, 0.22), (0.125, 0.19, 0.27)),
                   "cereal_box": ((0.055, 0.17, 0.24), (0.085, 0.23, 0.32)),
                   "soda_can": ((0.058, 0.058, 0.115), (0.068, 0.068, 0.147)),
                   "flashlight": ((0.025, 0.025, 0.12), (0.072, 0.072, 0.24)),
                   # household.py's docstring: a can's diameter (with its seams) and height; a keyboard's
                   # height with its keys, depth, width; a binder's spine, width, length; a cell's diameter
                   # and length with its nub; a glue stick's cap and length; a bulb's globe and length; a
                   # banana's thickness, its width across the bend and its chord
                   "food_can": ((0.04, 0.068, 0.068), (0.106, 0.106, 0.12)),
                   "keyboard": ((0.02, 0.12, 0.29), (0.036, 0.16, 0.46)),
                   "binder": ((0.035, 0.255, 0.29), (0.08, 0.30, 0.305)),
                   "dry_battery": ((0.0142, 0.0142, 0.0495), (0.035, 0.035, 0.065)),
                   "glue_stick": ((0.017, 0.017, 0.08), (0.032, 0.032, 0.115)),
                   "lightbulb": ((0.047, 0.047, 0.087), (0.069, 0.069, 0.138)),
                   "banana": ((0.03, 0.03, 0.14), (0.045, 0.08, 0.22)),
                   # produce.py's docstring: the fruit's diameter (an orange's, an onion's height a little
                   # less), a lemon's or lime's length, a pear's height; a potato's thickness, its
                   # diameter across its length, its length; a pepper's height with its stem
                   "orange": ((0.054, 0.062, 0.062), (0.093, 0.095, 0.095)),
                   "lemon": ((0.05, 0.05, 0.0625), (0.065, 0.065, 0.094)),
                   "lime": ((0.048, 0.048, 0.049), (0.062, 0.062, 0.072)),
                   "peach": ((0.054, 0.054, 0.054), (0.08, 0.08, 0.08)),
                   "pear": ((0.06, 0.06, 0.078), (0.085, 0.085, 0.136)),
                   "onion": ((0.045, 0.051, 0.051), (0.095, 0.095, 0.095)),
                   "potato": ((0.035, 0.048, 0.07), (0.07, 0.08, 0.13)),
                   "bell_pepper": ((0.064, 0.064, 0.064), (0.089, 0.089, 0.102)),
                   "garlic": ((0.038, 0.038, 0.038), (0.064, 0.064, 0.064))}


def test_every_family_beyond_the_paper_s_10_has_its_published_sizes():
    from dbn3d.datasets.synthetic import GENERATED_CATEGORIES

    assert set(PUBLISHED_SIZES) == set(GENERATED_CATEGORIES) - set(CATEGORIES)
    assert len(GENERATED_CATEGORIES) == 30


@pytest.mark.parametrize("category", sorted(PUBLISHED_SIZES))
def test_the_generated_categories_have_their_products_sizes(category):
    from dbn3d.datasets.synthetic.generate import instance_shape

    lo, hi = (np.array(b) for b in PUBLISHED_SIZES[category])
    sizes = np.array([np.sort(instance_shape(0, category, i, "washington").mesh.extents) for i in range(1, 9)])
    assert (sizes >= lo - 1e-3).all() and (sizes <= hi + 1e-3).all(), sizes
    assert np.ptp(sizes, axis=0).max() > 0.005  # instances differ


def test_generate_refuses_bad_scene_limits_before_rendering_any_view(tmp_path, capsys):
    from dbn3d.cli import main

    assert main(["generate", str(tmp_path / "out"), "--scenes", "3", "--scene-frames", "5000"]) == 2
    assert "--scene-frames 5000: too many" in capsys.readouterr().err
    assert not (tmp_path / "out").exists()
