"""Washington RGB-D readers, checked against the dataset's own PCD release."""

import numpy as np
import pytest

from conftest import WASHINGTON
from dbn3d import CloudFormatError, read_cloud
from dbn3d.datasets.washington import load_view, parse_view_name, read_trials, scan

CROP = WASHINGTON / "rgbd-dataset"


def _by_pixel(cloud):
    return cloud.pixels[:, 1].astype(np.int64) * 640 + cloud.pixels[:, 0]


def test_crop_and_pcd_of_cell_phone_1_1_1_agree():
    views = {v.kind: v for v in scan(WASHINGTON, releases="all") if v.name == "cell_phone_1_1_1"}
    crop, pcd = load_view(views["crop"]), load_view(views["pcd"])
    common, ic, ip = np.intersect1d(_by_pixel(crop), _by_pixel(pcd), return_indices=True)
    assert len(common) > 0.85 * min(len(crop), len(pcd))  # the two segmentations differ slightly
    assert np.abs(crop.xyz[ic] - pcd.xyz[ip]).max() < 1e-5
    np.testing.assert_array_equal(crop.rgb[ic], pcd.rgb[ip])


def test_crop_and_full_frame_of_bowl_give_the_same_cloud():
    views = {v.kind: v for v in scan(WASHINGTON, releases="all") if v.name == "bowl_1_1_1"}
    crop, full = load_view(views["crop"]), load_view(views["full"])
    order_c, order_f = np.argsort(_by_pixel(crop)), np.argsort(_by_pixel(full))
    np.testing.assert_array_equal(crop.pixels[order_c], full.pixels[order_f])
    np.testing.assert_array_equal(crop.xyz[order_c], full.xyz[order_f])
    np.testing.assert_array_equal(crop.rgb[order_c], full.rgb[order_f])


def test_crop_cloud_uses_the_release_axes_and_drops_zero_depth():
    from dbn3d.io.rgbd import read_image, read_loc

    stem = CROP / "cell_phone" / "cell_phone_1" / "cell_phone_1_1_1"
    depth = read_image(f"{stem}_depthcrop.png", "depth")
    mask = read_image(f"{stem}_maskcrop.png", "mask")
    col, row = read_loc(f"{stem}_loc.txt")
    cloud = read_cloud(f"{stem}_crop.png")
    assert len(cloud) == int(((depth > 0) & mask).sum())
    u, v = cloud.pixels[0]
    d = depth[v - (row - 1), u - (col - 1)] / 1000.0
    np.testing.assert_allclose(cloud.xyz[0], [(u - 320) * d / 570.3, d, (240 - v) * d / 570.3], atol=1e-6)


def test_a_depth_image_of_either_byte_order_or_in_metres_gives_the_same_points():
    from dbn3d.io.rgbd import depth_to_cloud, read_image

    depth = read_image(CROP / "cell_phone" / "cell_phone_1" / "cell_phone_1_1_1_depthcrop.png", "depth")
    native = depth_to_cloud(depth, offset=(300, 200))
    swapped = depth_to_cloud(depth.astype(">u2"), offset=(300, 200))
    np.testing.assert_array_equal(swapped.xyz, native.xyz)
    np.testing.assert_array_equal(swapped.pixels, native.pixels)
    metres = depth.astype(np.float32) / 1000
    metres[depth == 0] = np.nan
    np.testing.assert_allclose(depth_to_cloud(metres, offset=(300, 200), depth_scale=1.0).xyz, native.xyz, atol=1e-6)


def test_scan_finds_every_release_and_subsamples_frames():
    views = scan(WASHINGTON, releases="all")
    kinds = {(v.name, v.kind) for v in views}
    assert ("bowl_1_1_2", "crop") in kinds and ("bowl_1_1_2", "full") in kinds
    assert ("notebook_1_1_1", "pcd") in kinds and ("calculator_1_4_214", "pcd") in kinds
    crop = [v for v in views if v.kind == "crop"]
    assert all("loc" in v.paths for v in crop)
    assert len(crop) == 7  # bowl_1 x3, cell_phone_1 x3, food_box_1 x1
    every5 = scan(WASHINGTON, every=5)
    assert {v.frame for v in every5} == {1}  # frames 1, 6, 11 ...; 214 is 1 + 5*42.6 -> dropped
    calc = [v for v in views if v.instance == "calculator_1"][0]
    assert (calc.category, calc.video, calc.frame) == ("calculator", 4, 214)


def test_parse_view_name_handles_underscored_categories():
    assert parse_view_name("cell_phone_1_2_33") == ("cell_phone", "cell_phone_1", 2, 33)
    assert parse_view_name("food_box_12_4_1") == ("food_box", "food_box_12", 4, 1)
    with pytest.raises(ValueError):
        parse_view_name("cell_phone_1")


def test_read_trials_gives_one_held_out_instance_per_category():
    trials = read_trials(WASHINGTON / "trials")
    assert len(trials) == 10
    first = (WASHINGTON / "trials" / "trial_1.txt").read_text().split()
    assert list(trials[0].values()) == first
    assert trials[0]["cell_phone"] == "cell_phone_2"
    assert all(len(t) == 51 for t in trials)


def test_read_trials_reads_the_datasets_own_testinstance_ids_file(tmp_path):
    """The dataset ships its ten trials as one ``testinstance_ids.txt``, each under a title line of
    asterisks; it reads as the folder of ``trial_N.txt`` with the same instances does."""
    folder = read_trials(WASHINGTON / "trials")
    text = "".join(f"***************Trial {i}****************\n" + "\n".join(t.values()) + "\n\n"
                   for i, t in enumerate(folder, 1))
    (tmp_path / "testinstance_ids.txt").write_text(text)
    assert read_trials(tmp_path / "testinstance_ids.txt") == folder
    (tmp_path / "bad.txt").write_text("apple_1\n******Trial 1******\napple_2\n")
    with pytest.raises(CloudFormatError, match="bad.txt: line 1: expected a trial title"):
        read_trials(tmp_path / "bad.txt")
    (tmp_path / "none.txt").write_text("******Trial 1******\n\n******Trial 2******\napple_2\n")
    with pytest.raises(CloudFormatError, match="none.txt: trial 'Trial 1' names no instance"):
        read_trials(tmp_path / "none.txt")
    with pytest.raises(CloudFormatError, match="no such file or folder"):
        read_trials(tmp_path / "missing")


def _crop_set(root, depth: np.ndarray):
    """One Washington crop set ``apple_1_1_1`` under ``root``: a black 12 x 10 crop, ``depth`` as
    its depth crop; returns its view."""
    from PIL import Image

    folder = root / "apple" / "apple_1"
    folder.mkdir(parents=True)
    Image.fromarray(np.zeros((10, 12, 3), np.uint8)).save(folder / "apple_1_1_1_crop.png")
    Image.fromarray(depth).save(folder / "apple_1_1_1_depthcrop.png")
    (folder / "apple_1_1_1_loc.txt").write_text("100,100")
    (view,) = scan(root)
    return view


def test_image_pair_of_different_sizes_raises(tmp_path):
    view = _crop_set(tmp_path, np.full((11, 12), 800, np.uint16))
    with pytest.raises(CloudFormatError, match="apple_1_1_1_crop.png: image is 12x10 but depth image"):
        load_view(view)


def test_an_8_bit_depth_image_is_refused_not_read_as_millimetres(tmp_path):
    """A depth PNG saved as 8-bit greyscale (a picture of the depth, scaled for the eye) would read
    as objects at most 25.5 cm away; it is refused, naming the file."""
    view = _crop_set(tmp_path, np.full((10, 12), 200, np.uint8))
    with pytest.raises(CloudFormatError, match="apple_1_1_1_depthcrop.png: depth image is 8-bit greyscale; "
                                               "depth must be 16-bit greyscale in millimetres"):
        load_view(view)


def test_corrupt_image_raises_cloud_format_error(tmp_path):
    folder = tmp_path / "apple" / "apple_1"
    folder.mkdir(parents=True)
    (folder / "apple_1_1_1_depthcrop.png").write_bytes(b"\x89PNG not really")
    (view,) = scan(tmp_path)
    with pytest.raises(CloudFormatError, match="not a readable image"):
        load_view(view)
