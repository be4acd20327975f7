"""Scenes: segmentation, recognition and location of every object in a frame, and its evaluation.

The reference for the real frames is the RGB-D Scenes dataset's own hand-drawn boxes
(tests/data/rgbd-scenes, scene table_1); for the generated scenes, the boxes the renderer
writes from the objects' visible pixels.
"""

from __future__ import annotations

import hashlib
import json

import numpy as np
import pytest
from PIL import Image

from conftest import SCENES, WASHINGTON
from dbn3d import DBNClassifier, PointCloud
from dbn3d.cli import main
from dbn3d.datasets.scenes import (
    SceneBox,
    SceneFormatError,
    read_scene_labels,
    scan_scenes,
    write_scene_labels,
)
from dbn3d.datasets.synthetic import generate
from dbn3d.datasets.synthetic.scenes import generate_scenes
from dbn3d.datasets.washington import load_view, scan
from dbn3d.detection import (
    average_precision,
    box_iou,
    detection_metrics,
    evaluate_scenes,
    match_detections,
)
from dbn3d.io.rgbd import read_image
from dbn3d.pipeline import Recognizer
from dbn3d.scene import (
    SceneError,
    SceneParams,
    annotate,
    frame_from_cloud,
    frame_from_rgbd,
    read_frame,
    recognize_scene,
    segment_scene,
)

TABLE = SCENES / "table"
FRAME_26 = TABLE / "table_1" / "table_1_26.png"


def _boxes(frame, objects):
    px = frame.cloud.pixels
    return [{"box": (int(px[g, 1].min()) + 1, int(px[g, 1].max()) + 1, int(px[g, 0].min()) + 1,
                     int(px[g, 0].max()) + 1), "label": "object", "confidence": 1.0, "n_points": len(g)}
            for g in objects]


# --------------------------------------------------------------------------- labels
def test_labels_read_as_the_dataset_documents_them():
    labels = read_scene_labels(TABLE / "table_1.mat")
    assert len(labels) == 125 and sum(len(b) for b in labels.values()) == 740
    assert labels[1] == ()
    frame26 = labels[26]
    assert sorted((b.category, b.instance) for b in frame26) == [
        ("bowl", 2), ("cap", 1), ("cap", 4), ("cereal_box", 4), ("coffee_mug", 4), ("soda_can", 4)]
    bowl = next(b for b in frame26 if b.category == "bowl")
    assert (bowl.top, bowl.bottom, bowl.left, bowl.right) == (303, 414, 45, 207)


def test_scan_finds_the_frames_that_have_images():
    records = scan_scenes(SCENES)
    assert [r.frame for r in records] == [1, 26, 51, 76, 101]
    assert all(r.scene == "table_1" and r.depth.exists() for r in records)


def test_labels_round_trip_through_the_writer(tmp_path):
    boxes = {1: [SceneBox("bowl", 2, 10, 40, 5, 60)], 2: [], 3: [SceneBox("apple", 1, 1, 2, 3, 4),
                                                                 SceneBox("marker", 3, 100, 120, 200, 260)]}
    write_scene_labels(tmp_path / "s.mat", boxes, 3)
    back = read_scene_labels(tmp_path / "s.mat")
    assert back == {k: tuple(v) for k, v in boxes.items()}


def test_mat_of_another_layout_is_one_clear_error(tmp_path):
    from scipy.io import savemat

    savemat(tmp_path / "other.mat", {"boxes": np.zeros((3, 4))})
    with pytest.raises(SceneFormatError, match="other.mat.*no 'bboxes'"):
        read_scene_labels(tmp_path / "other.mat")
    cells = np.empty((1, 1), dtype=object)
    cells[0, 0] = np.zeros((1, 2), dtype=[("category", object), ("top", object)])
    savemat(tmp_path / "fields.mat", {"bboxes": cells})
    with pytest.raises(SceneFormatError, match="fields.mat: frame 1: expected a struct with fields"):
        read_scene_labels(tmp_path / "fields.mat")
    (tmp_path / "text.mat").write_text("not matlab")
    with pytest.raises(SceneFormatError, match="text.mat"):
        read_scene_labels(tmp_path / "text.mat")


# -------------------------------------------------------------------------- metrics
def test_iou_and_average_precision_by_hand():
    # boxes of 10x10 and 10x20 pixels overlapping on 10x10: IoU = 100 / 200
    assert box_iou((1, 10, 1, 10), (1, 10, 1, 20)) == pytest.approx(0.5)
    assert box_iou((1, 10, 1, 10), (11, 20, 1, 10)) == 0.0
    # detections by score: TP, FP, TP out of 3 truths: precision envelope 1 up to recall 1/3,
    # then 2/3 up to recall 2/3, nothing beyond: AP = 1/3 + 1/3 * 2/3
    assert average_precision([0.9, 0.8, 0.7], [True, False, True], 3) == pytest.approx(1 / 3 + 2 / 9)
    # the higher score takes the box; the other is a false positive
    assert list(match_detections([(1, 10, 1, 10), (1, 10, 1, 11)], [0.2, 0.9], [(1, 10, 1, 10)])) == [-1, 0]


def test_metrics_count_unknown_categories_as_found_but_not_as_right():
    truths = [SceneBox("bowl", 1, 1, 10, 1, 10), SceneBox("cap", 1, 1, 10, 21, 30)]
    dets = [{"box": (1, 10, 1, 10), "label": "bowl", "confidence": 0.9, "n_points": 500},
            {"box": (1, 10, 21, 30), "label": "bowl", "confidence": 0.6, "n_points": 400},
            {"box": (50, 60, 50, 60), "label": "marker", "confidence": 0.7, "n_points": 300}]
    m = detection_metrics([(dets, truths)], known=["bowl", "marker"])
    a = m["class_agnostic"]
    assert (a["tp"], a["n_truth"], a["n_detections"]) == (2, 2, 3)
    assert a["recall"] == 1.0 and a["precision"] == pytest.approx(2 / 3)
    bowl = next(r for r in m["per_category"] if r["category"] == "bowl")
    assert (bowl["tp"], bowl["n_detections"], bowl["n_truth"]) == (1, 2, 1)
    assert m["label_accuracy"] == 1.0 and m["n_known_found"] == 1
    ow = m["open_world"]  # the cap (untaught) was called bowl; the stray marker is clutter, named
    assert [(r["category"], r["known"], r["found"], r["right"], r["unknown"], r["other"]) for r in ow["labels"]] == [
        ("bowl", True, 1, 1, 0, 0), ("cap", False, 1, 0, 0, 1)]
    assert ow["right_answers"] == {"fraction": 0.5, "n": 1, "of": 2}
    assert ow["untaught_rejected"]["n"] == 0 and ow["clutter_rejected"] == {"fraction": 0.0, "n": 0, "of": 1}
    dets[1]["label"] = dets[2]["label"] = "unknown"  # the answers a user can act on
    ow = detection_metrics([(dets, truths)], known=["bowl", "marker"])["open_world"]
    assert ow["right_answers"]["fraction"] == 1.0 and ow["clutter_rejected"]["fraction"] == 1.0


# ----------------------------------------------------------------------- real frames
def test_real_frames_objects_are_found_against_the_dataset_boxes():
    """Class-agnostic recall >= 0.8 at IoU >= 0.5 on the real table_1 frames."""
    frames = []
    for rec in scan_scenes(SCENES):
        frame = read_frame(rec.rgb)
        plane, objects = segment_scene(frame)
        assert plane[0] @ np.array([0.0, 0.0, 1.0]) > 0.5  # the table, seen from above
        frames.append((_boxes(frame, objects), rec.boxes))
    m = detection_metrics(frames)
    assert m["class_agnostic"]["n_truth"] == 27
    assert m["class_agnostic"]["recall"] >= 0.8
    assert m["class_agnostic"]["precision"] > 0.3


def test_a_frame_segmented_on_every_second_pixel_gives_the_objects_of_every_pixel():
    frame = read_frame(TABLE / "table_1" / "table_1_51.png")
    _, full = segment_scene(frame, SceneParams(stride=1))
    _, coarse = segment_scene(frame, SceneParams(stride=2))
    assert len(coarse) == len(full) == 10
    px = frame.cloud.pixels
    for g in full:  # each object of the full-resolution segmentation, with almost all its points
        h = max(coarse, key=lambda h: len(np.intersect1d(g, h)))
        assert len(np.intersect1d(g, h)) / len(np.union1d(g, h)) > 0.9
        assert (px[h] % 2 == 1).any(axis=1).mean() > 0.7  # the points between the grid's pixels too


def _dropped_by_a_rule(prefix, without_rule, check):
    """Over the real frames: how many clusters a not-object rule drops (their reason starts with
    ``prefix``), each passed to ``check(frame, plane, indices, reason)`` and matching no box of the
    dataset; and the class-agnostic metrics with the rule and without it (``without_rule``)."""
    n, found, found_without_rule = 0, [], []
    for rec in scan_scenes(SCENES):
        frame = read_frame(rec.rgb)
        rejected = []
        plane, objects = segment_scene(frame, not_objects=rejected)
        _, everything = segment_scene(frame, without_rule)
        found.append((_boxes(frame, objects), rec.boxes))
        found_without_rule.append((_boxes(frame, everything), rec.boxes))
        truth = [b.as_tuple() for b in rec.boxes]
        for g, reason in rejected:
            if not reason.startswith(prefix):
                continue
            n += 1
            check(frame, plane, g, reason)
            (box,) = _boxes(frame, [g])
            assert max((box_iou(box["box"], t) for t in truth), default=0.0) < 0.5  # none of the dataset's objects
    return n, detection_metrics(found)["class_agnostic"], detection_metrics(found_without_rule)["class_agnostic"]


def test_clusters_held_above_the_table_are_dropped_with_their_reason_and_no_labelled_object_is():
    """The robot arm and the window sill over the real table are clusters whose lowest points are
    far above it: dropped (and listed with the reason), while every box of the dataset found
    before is found still."""
    def base_above(frame, plane, g, reason):
        normal, d = plane
        assert np.quantile(frame.cloud.xyz[g] @ normal + d, 0.02) > 0.05  # its base, measured here

    held, with_rule, without = _dropped_by_a_rule("held above the table", SceneParams(max_base_height=0.5), base_above)
    assert held >= 3
    assert with_rule["recall"] == without["recall"] and with_rule["precision"] > without["precision"]


def test_clusters_beyond_the_tables_edge_are_dropped_with_their_reason_and_no_labelled_object_is():
    """The window sill behind the real table and the robot arm at its far edge are clusters that
    lie mostly beyond the table's visible outline: dropped (and listed with the share of them over
    the table), while every box of the dataset found before is found still."""
    def mostly_off_the_table(frame, plane, g, reason):
        share = int(reason.split(": ")[1].split("%")[0])
        assert share < 75 and "at least 75%" in reason

    beyond, with_rule, without = _dropped_by_a_rule("beyond the table's edge", SceneParams(min_on_table=0),
                                                    mostly_off_the_table)
    assert beyond >= 3
    assert with_rule["recall"] == without["recall"] and with_rule["precision"] > without["precision"]


def test_frame_26_bowl_is_one_object_with_its_box():
    frame = read_frame(FRAME_26)
    _, objects = segment_scene(frame)
    dets = _boxes(frame, objects)
    best = max(box_iou(d["box"], (303, 414, 45, 207)) for d in dets)
    assert best > 0.75


def test_a_bowl_seen_in_two_pieces_is_one_object():
    """In frames 51 and 76 missing depth inside the bowl leaves its inside a cluster of its own
    within the bowl's footprint on the table: joined, the bowl's box is the dataset's (IoU 0.71 and
    0.70 apart) and no other object lies inside it."""
    for name in ("table_1_51", "table_1_76"):
        rec = next(r for r in scan_scenes(SCENES) if r.name == name)
        frame = read_frame(rec.rgb)
        _, objects = segment_scene(frame)
        dets = [d["box"] for d in _boxes(frame, objects)]
        (truth,) = [b.as_tuple() for b in rec.boxes if b.category == "bowl"]
        bowl = max(dets, key=lambda b: box_iou(b, truth))
        assert box_iou(bowl, truth) > 0.75, name
        top, bottom, left, right = bowl
        inside = [b for b in dets if b != bowl and b[0] >= top and b[1] <= bottom and b[2] >= left and b[3] <= right]
        assert inside == [], name


def _frame_26_images():
    return read_image(FRAME_26.with_name("table_1_26_depth.png"), "depth"), read_image(FRAME_26, "rgb")


def test_a_camera_s_own_images_make_the_frame_read_frame_makes_of_their_files():
    """A robot's camera gives arrays, not files: ``frame_from_rgbd`` of the real frame's depth
    (uint16 mm, a ROS 16UC1 image) and colour is ``read_frame`` of its PNGs, point for point, and
    segments into the same objects; the same depth in float32 metres with NaN holes (32FC1,
    ``depth_scale=1``) gives the same points."""
    depth, rgb = _frame_26_images()
    ref = read_frame(FRAME_26)
    frame = frame_from_rgbd(depth, rgb, name="camera")
    np.testing.assert_array_equal(frame.cloud.xyz, ref.cloud.xyz)
    np.testing.assert_array_equal(frame.cloud.pixels, ref.cloud.pixels)
    np.testing.assert_array_equal(frame.image, ref.image)
    assert frame.size == ref.size == (640, 480) and frame.path == "camera"
    assert [len(g) for g in segment_scene(frame)[1]] == [len(g) for g in segment_scene(ref)[1]]
    metres = np.where(depth > 0, depth / 1000.0, np.nan).astype(np.float32)
    np.testing.assert_array_equal(frame_from_rgbd(metres, rgb, depth_scale=1.0).cloud.xyz, ref.cloud.xyz)


def test_another_camera_s_intrinsics_place_its_pixels_by_the_pinhole_model():
    """A camera of other intrinsics: the real frame with every other column dropped is a 320 x 480
    image with fx = 570.3 / 2 and cx = 160 but fy and cy unchanged (non-square pixels). With those
    intrinsics each of its pixels lands on the 3D point of the full frame's pixel it came from (the
    pinhole model, x = (u - cx) y / fx, z = (cy - v) y / fy); Kinect's defaults scaled to the width
    would stretch z by 2. Its objects are still the dataset's: the hand-drawn boxes of frame 26,
    their columns halved, are found."""
    depth, rgb = _frame_26_images()
    ref = read_frame(FRAME_26)
    full = {(int(u), int(v)): p for (u, v), p in zip(ref.cloud.pixels, ref.cloud.xyz, strict=True)}
    narrow = frame_from_rgbd(depth[:, ::2], rgb[:, ::2], intrinsics=(570.3 / 2, 570.3, 160.0, 240.0))
    assert narrow.size == (320, 480)
    want = np.array([full[(2 * int(u), int(v))] for u, v in narrow.cloud.pixels])
    np.testing.assert_allclose(narrow.cloud.xyz, want, rtol=0, atol=1e-6)
    stretched = frame_from_rgbd(depth[:, ::2], rgb[:, ::2])  # fy = fx = 570.3 / 2
    np.testing.assert_allclose(np.ptp(stretched.cloud.xyz[:, 2]), 2 * np.ptp(narrow.cloud.xyz[:, 2]), rtol=1e-5)
    truth = [(b.top, b.bottom, (b.left + 1) // 2, b.right // 2) for b in read_scene_labels(TABLE / "table_1.mat")[26]]
    _, objects = segment_scene(narrow)
    m = detection_metrics([(_boxes(narrow, objects), [SceneBox("object", 1, *t) for t in truth])])
    assert m["class_agnostic"]["recall"] >= 0.8


def test_camera_images_that_cannot_be_a_frame_are_one_clear_error():
    depth, rgb = _frame_26_images()
    with pytest.raises(SceneError, match="cam: the depth image's median depth is 1.+ m at depth_scale 1 "):
        frame_from_rgbd(depth, rgb, depth_scale=1.0, name="cam")  # millimetres read as metres
    with pytest.raises(SceneError, match="cam: colour image is 320x240 but the depth image is 640x480"):
        frame_from_rgbd(depth, rgb[::2, ::2], name="cam")
    with pytest.raises(SceneError, match="cam: the depth image must be a 2-D array"):
        frame_from_rgbd(np.dstack([depth, depth]), name="cam")
    with pytest.raises(SceneError, match="cam: the colour image must be"):
        frame_from_rgbd(depth, rgb.astype(np.float32), name="cam")
    with pytest.raises(SceneError, match="cam: the frame has no valid depth"):
        frame_from_rgbd(np.zeros_like(depth), name="cam")
    for bad in ((570.3, 570.3, 320.0), (0.0, 570.3, 320.0, 240.0), (570.3, np.nan, 320.0, 240.0), "fx"):
        with pytest.raises(ValueError, match="intrinsics must be"):
            frame_from_rgbd(depth, intrinsics=bad)
    with pytest.raises(ValueError, match="depth_scale"):
        frame_from_rgbd(depth, depth_scale=0.0)
    with pytest.raises(ValueError, match="intrinsics are for image pairs"):
        read_frame(WASHINGTON / "rgbd-dataset_pcd_ascii" / "bowl_2_1_1.pcd", intrinsics=(1, 1, 0, 0))


def test_cli_scene_reads_image_pairs_of_another_camera_with_its_intrinsics(tmp_path, capsys):
    """``dbn3d scene --intrinsics``: the half-width frame (as above) locates frame 26's bowl where
    the full frame does (its centroid within 1 cm) only with the camera's own intrinsics."""
    depth, rgb = _frame_26_images()
    narrow = _write_frame(tmp_path, depth[:, ::2], rgb[:, ::2], name="narrow")
    bowl = (303, 414, 45, 207)  # the dataset's box of the bowl, as in the test above

    def bowl_centroid(args, box):
        assert main(["scene", "pretrained", *args, "--json"]) == 0
        objects = json.loads(capsys.readouterr().out)[0]["objects"]
        best = max(objects, key=lambda o: box_iou(tuple(o["box_2d"].values()), box))
        assert box_iou(tuple(best["box_2d"].values()), box) > 0.7
        return np.array(best["centroid_m"])

    want = bowl_centroid([str(FRAME_26)], bowl)
    half = (bowl[0], bowl[1], (bowl[2] + 1) // 2, bowl[3] // 2)
    got = bowl_centroid([str(narrow), "--intrinsics", "285.15,570.3,160,240"], half)
    assert np.abs(got - want).max() < 0.01
    with pytest.raises(SystemExit) as stop:  # argparse's usage error
        main(["scene", "pretrained", str(narrow), "--intrinsics", "285.15,570.3", "--json"])
    assert stop.value.code == 2 and "expected intrinsics fx,fy,cx,cy" in capsys.readouterr().err
    with pytest.raises(SystemExit) as stop:
        main(["scene", "pretrained", str(narrow), "--up", "0,0,0"])
    assert stop.value.code == 2 and "expected a direction x,y,z" in capsys.readouterr().err


def test_pcl_cluttered_kinect_scene_in_its_own_axes(data_dir):
    frame = read_frame(data_dir / "pcl" / "milk_cartoon_all_small_clorox.pcd")
    # an organised Kinect cloud in the camera's optical axes (x right, y down, z forward): its rows show its up
    assert frame.size == (640, 480) and frame.up_from == "image"
    assert frame.up @ [0.0, -1.0, 0.0] > 1 - 1e-9
    rejected = []
    plane, objects = segment_scene(frame, not_objects=rejected)
    # milk carton, detergent and bleach bottles: three big objects stand on the floor, near the camera
    big = [g for g in objects if len(g) > 5000]
    assert len(big) >= 3
    near = [g for g in big if frame.cloud.xyz[g, 2].mean() < 1.0]
    assert len(near) >= 3
    # four of the pieces of chair legs and wall 1.7-2.3 m away are beyond the working range, and say so
    far = [(g, r) for g, r in rejected if "beyond the working range" in r]
    assert len(far) == 4 and len(objects) == 5
    for g, reason in far:
        distance = np.linalg.norm(frame.cloud.xyz[g].mean(axis=0))
        assert distance > 1.8 and reason.startswith(f"{distance:.2f} m from the camera")
    _, everything = segment_scene(frame, SceneParams(max_object_distance=3.0, min_on_table=0))
    assert len(everything) == len(objects) + len(far)


def test_cli_scene_says_which_clusters_are_beyond_its_working_range(data_dir, capsys):
    pcd = str(data_dir / "pcl" / "milk_cartoon_all_small_clorox.pcd")
    assert main(["scene", pcd, "--json"]) == 0
    (result,) = json.loads(capsys.readouterr().out)
    far = [o for o in result["not_objects"] if "beyond the working range of object views (1.8 m)" in o["reason"]]
    assert len(result["objects"]) == 5 and len(far) == 4
    assert all(np.linalg.norm(o["centroid_m"]) > 1.8 for o in far)
    assert main(["scene", pcd, "--json", "--max-distance", "3", "--min-on-table", "0"]) == 0
    (wide,) = json.loads(capsys.readouterr().out)
    assert len(wide["objects"]) == 9
    with pytest.raises(SystemExit) as stop:
        main(["scene", pcd, "--max-distance", "-1"])
    assert stop.value.code == 2 and "--max-distance: must be a finite number > 0, got -1" in capsys.readouterr().err


# ------------------------------------------------------------------------- bad input
def _write_frame(folder, depth, rgb=None, name="bad_1"):
    folder.mkdir(parents=True, exist_ok=True)
    Image.fromarray(depth.astype(np.uint16)).save(folder / f"{name}_depth.png")
    rgb = np.full(depth.shape + (3,), 128, np.uint8) if rgb is None else rgb
    Image.fromarray(rgb).save(folder / f"{name}.png")
    return folder / f"{name}.png"


def test_bad_frames_are_one_clear_error_naming_the_file(tmp_path):
    _bad_frames(tmp_path)


def _bad_frames(tmp_path):
    empty = _write_frame(tmp_path / "a", np.zeros((480, 640)))
    with pytest.raises(SceneError, match="bad_1.png: the frame has no valid depth"):
        read_frame(empty)
    # a wall facing the camera: a plane, but none seen from above
    wall = _write_frame(tmp_path / "b", np.full((480, 640), 1200))
    with pytest.raises(SceneError, match="bad_1.png: no support plane"):
        segment_scene(read_frame(wall))
    sizes = _write_frame(tmp_path / "c", np.full((480, 640), 900), rgb=np.zeros((240, 320, 3), np.uint8))
    with pytest.raises(SceneError, match="bad_1.png: colour image is 320x240 but depth image"):
        read_frame(sizes)
    (tmp_path / "d").mkdir()
    Image.fromarray(np.zeros((4, 4, 3), np.uint8)).save(tmp_path / "d" / "x.png")
    with pytest.raises(SceneError, match="x.png: the frame's depth image x_depth.png is missing"):
        read_frame(tmp_path / "d" / "x.png")
    return empty, wall, sizes


def test_a_scene_cloud_in_millimetres_or_beyond_the_working_depth_says_so(tmp_path, capsys):
    from dbn3d import write_cloud

    frame = read_frame(SCENES / "table" / "table_1" / "table_1_26.png")
    c = frame.cloud.select(np.arange(0, len(frame.cloud), 5))
    write_cloud(tmp_path / "mm.ply", PointCloud(c.xyz * 1000.0, rgb=c.rgb))
    assert main(["scene", str(tmp_path / "mm.ply")]) == 2
    err = capsys.readouterr().err
    assert "mm.ply: 0 of its points lie within 3 m of the camera" in err and "in millimetres?" in err
    assert "Traceback" not in err
    far = frame_from_cloud(PointCloud(c.xyz * 4.0, rgb=c.rgb), name="far.ply")  # a room seen from 3-6 m
    with pytest.raises(SceneError, match=r"far.ply: \d+ of its points lie within 3 m .* beyond 3 m \(SceneParams.max_depth\)"):
        segment_scene(far)


def test_all_nan_cloud_and_bad_labels_through_the_cli(tmp_path, capsys):
    from dbn3d import write_cloud

    nan = PointCloud(np.full((640 * 480, 3), np.nan, np.float32), dense=False, shape=(480, 640))
    write_cloud(tmp_path / "nan.pcd", nan)
    with pytest.raises(SceneError, match="nan.pcd: the frame has no valid depth"):
        read_frame(tmp_path / "nan.pcd")
    (tmp_path / "scenes" / "s").mkdir(parents=True)
    from scipy.io import savemat

    savemat(tmp_path / "scenes" / "s.mat", {"labels": np.zeros(3)})
    assert main(["evaluate-scenes", str(tmp_path / "no-model"), str(tmp_path / "scenes"), "-o",
                 str(tmp_path / "r")]) == 2
    err = capsys.readouterr().err
    assert "s.mat: no 'bboxes' variable" in err and "Traceback" not in err
    assert main(["evaluate-scenes", str(tmp_path / "no-model"), str(tmp_path / "nowhere"), "-o",
                 str(tmp_path / "r")]) == 2
    assert "nowhere: no such file or folder" in capsys.readouterr().err


def test_params_are_validated():
    for bad in ({"cluster_tolerance": 0}, {"max_tilt": 120}, {"min_height": 0.6}, {"edge_jump": -1},
                {"min_confidence": 2}, {"plane_threshold": float("nan")}, {"max_base_height": 0}, {"stride": 0},
                {"stride": 1.5}, {"stride": 9}, {"min_on_table": 1.5}, {"min_on_table": -0.1}):
        with pytest.raises(ValueError, match="SceneParams"):
            SceneParams(**bad)


# ------------------------------------------------------------------ generated scenes
@pytest.fixture(scope="module")
def generated(tmp_path_factory):
    root = tmp_path_factory.mktemp("scenes")
    cats = ["bowl", "coffee_mug", "food_box", "apple"]
    generate(root / "objects", categories=cats, instances=1, frames=3, seed=2, workers=1, progress=False)
    generate_scenes(root / "scenes", scenes=2, frames=2, instances=1, categories=cats, seed=2, progress=False)
    return root


def test_generated_scenes_are_in_the_dataset_layout_and_reproducible(generated, tmp_path):
    records = scan_scenes(generated / "scenes")
    assert [(r.scene, r.frame) for r in records] == [("table_1", 1), ("table_1", 2), ("table_2", 1), ("table_2", 2)]
    assert all(2 <= len(r.boxes) <= 6 for r in records)
    assert {b.category for r in records for b in r.boxes} <= {"bowl", "coffee_mug", "food_box", "apple"}
    cats = ["bowl", "coffee_mug", "food_box", "apple"]
    generate_scenes(tmp_path / "again", scenes=1, frames=2, instances=1, categories=cats, seed=2, progress=False)
    for name in ("table_1.mat", "table_1/table_1_2_depth.png", "table_1/table_1_2.png"):
        a = (generated / "scenes" / "table" / name).read_bytes()
        b = (tmp_path / "again" / "table" / name).read_bytes()
        assert hashlib.sha256(a).digest() == hashlib.sha256(b).digest(), name
    depth = np.asarray(Image.open(records[0].depth))
    assert depth.dtype == np.uint16 and depth.shape == (480, 640)
    near = depth[depth > 0]
    assert 600 < np.median(near) < 2500  # millimetres: the table at 0.8-1.5 m


def test_generated_scenes_objects_are_found(generated):
    frames = []
    for rec in scan_scenes(generated / "scenes"):
        frame = read_frame(rec.rgb)
        _, objects = segment_scene(frame)
        frames.append((_boxes(frame, objects), rec.boxes))
    m = detection_metrics(frames)
    assert m["class_agnostic"]["recall"] >= 0.8
    assert m["class_agnostic"]["precision"] >= 0.8


@pytest.fixture(scope="module")
def model(generated):
    views = [v for v in scan(generated / "objects") if v.kind == "pcd"]
    clouds = [load_view(v) for v in views]
    rec = Recognizer(classifier=DBNClassifier((64,), epochs=15, pretrain_epochs=3, random_state=0, verbose=0),
                     random_state=0)
    return rec.fit(clouds, [v.category for v in views], groups=[f"{v.category}_{v.instance}" for v in views])


def test_recognize_scene_labels_and_locates_each_object(generated, model):
    records = scan_scenes(generated / "scenes")
    ev = evaluate_scenes(records, model)
    assert ev.metrics["class_agnostic"]["recall"] >= 0.8
    assert ev.metrics["label_accuracy"] >= 0.75  # the very objects the model was trained on
    result = ev.results[0]
    frame = read_frame(records[0].rgb)
    for obj in result.objects:
        pts = frame.cloud.xyz[obj.indices]
        assert np.allclose(obj.centroid, pts.mean(axis=0), atol=1e-5)
        local = (pts - obj.box_centre) @ obj.box_axes.T  # every point inside its oriented box
        assert (np.abs(local) <= obj.box_size / 2 + 1e-5).all()
        assert np.allclose(obj.box_axes @ obj.box_axes.T, np.eye(3), atol=1e-6)
        assert obj.label in set(model.classes_) | {"unknown"}
        assert len(obj.top3) == 3 and obj.top3[0][1] >= obj.top3[1][1] >= obj.top3[2][1]
    picture = annotate(frame, result, truth=records[0].boxes)
    assert picture.shape == (480, 640, 3) and (picture != frame.image).any()


def test_cli_scene_writes_json_and_annotated_png(generated, model, tmp_path, capsys):
    model.save(tmp_path / "model")
    frame = scan_scenes(generated / "scenes")[0].rgb
    assert main(["scene", str(tmp_path / "model"), str(frame), "-o", str(tmp_path / "out"), "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert len(out) == 1 and out[0]["objects"]
    obj = out[0]["objects"][0]
    assert set(obj) >= {"label", "confidence", "top3", "n_points", "centroid_m", "box_3d", "box_2d", "keypoints"}
    written = json.loads((tmp_path / "out" / f"{frame.stem}.json").read_text())
    assert written["objects"] == out[0]["objects"]
    assert main(["scene", str(tmp_path / "model"), str(frame), "--json", "--cascade", "off"]) == 0
    assert all(o["keypoints"] for o in json.loads(capsys.readouterr().out)[0]["objects"])
    with pytest.raises(SystemExit) as exit_:
        main(["scene", str(tmp_path / "model"), str(frame), "--cascade", "2"])
    assert exit_.value.code == 2 and "--cascade: must be 'model', 'off' or a number in [0, 1]" in capsys.readouterr().err
    assert np.asarray(Image.open(tmp_path / "out" / f"{frame.stem}.png")).shape == (480, 640, 3)
    assert main(["evaluate-scenes", str(tmp_path / "model"), str(generated / "scenes"), "-o",
                 str(tmp_path / "report"), "--quiet"]) == 0
    assert "recall" in capsys.readouterr().out
    data = json.loads((tmp_path / "report" / "scenes.json").read_text())
    assert data["summary"]["frames"] == 4 and (tmp_path / "report" / "figures" / "scenes_worst.png").exists()
    detections = [o for f in data["frames"] for o in f["objects"]]
    consulted = sum(o["keypoints"] for o in detections)  # the report says how many the cascade described in full
    assert (f"Keypoints consulted for {consulted} of the {len(detections)} detections"
            in (tmp_path / "report" / "scenes.md").read_text())
    unknown = [o.get("reason", "") for o in detections if o["label"] == "unknown"]  # and why the unknowns are
    low = sum(r.startswith("its highest posterior") for r in unknown)
    small = sum(r.startswith("its silhouette") for r in unknown)
    odd = sum(r.startswith("its proportions") for r in unknown)
    assert (f"{len(unknown)} detections `unknown` by the open-set rule: {low} below the model's threshold, {small} "
            f"smaller than every training view of their class, {odd} of proportions none of them has, "
            f"{len(unknown) - low - small - odd} without evidence" in (tmp_path / "report" / "scenes.md").read_text())


def test_cli_bad_frames_each_get_their_error_and_exit_2(generated, model, tmp_path, capsys):
    model.save(tmp_path / "model")
    good = scan_scenes(generated / "scenes")[0].rgb
    bad = _bad_frames(tmp_path)
    assert main(["scene", str(tmp_path / "model"), *map(str, bad), str(good), "--json"]) == 2
    captured = capsys.readouterr()
    assert captured.err.count("dbn3d: error:") == 3 and "Traceback" not in captured.err
    out = json.loads(captured.out)
    assert [("error" in r) for r in out] == [True, True, True, False]
    assert all(str(b) in r["error"] for b, r in zip(bad, out, strict=False))


def test_unorganised_cloud_scene_has_no_image_box(generated, model):
    frame = read_frame(scan_scenes(generated / "scenes")[0].rgb)
    cloud = PointCloud(frame.cloud.xyz, rgb=frame.cloud.rgb)
    from dbn3d.scene import SceneFrame

    result = recognize_scene(SceneFrame(cloud, None, None, np.array([0.0, 0.0, 1.0]), "x.pcd"), model)
    assert result.objects and all(o.image_box is None for o in result.objects)
    assert "box_2d" not in result.to_json()["objects"][0]


def test_segment_pcd_of_the_washington_release_reads_as_a_frame_in_its_pixels():
    """A Washington segment PCD (``HEIGHT 1``, ``imX imY`` per point): its (1, N) shape is an
    unorganised cloud's; the frame's image spans the frame pixels its points index (was an IndexError)."""
    path = WASHINGTON / "rgbd-dataset_pcd_ascii" / "bowl_2_1_1.pcd"
    frame = read_frame(path)
    px = frame.cloud.pixels
    assert frame.size[0] > px[:, 0].max() and frame.size[1] > px[:, 1].max()
    assert frame.image.shape == (frame.size[1], frame.size[0], 3)
    assert (frame.image[px[:, 1], px[:, 0]] == frame.cloud.rgb).all()


def test_a_model_of_generated_views_knows_and_labels_the_real_table():
    """The shipped category model, trained on generated views only (14 categories: the paper's 10
    and the tables' caps, cereal boxes, soda cans and flashlights), knows every category labelled
    on the real table_1 frames and names most of the objects it finds (benchmarks/transfer.py,
    closed set: 19 of 25; bowls 4/4, mugs 5/5, cans 2/2, flashlights 2/2, caps 3/8, cereal boxes
    3/4), where the 10-category model could name only the 9 bowls and mugs among them."""
    from dbn3d.pretrained_model import pretrained

    model = pretrained()
    records = scan_scenes(SCENES)
    assert {b.category for r in records for b in r.boxes} <= {str(c) for c in model.classes_}
    ev = evaluate_scenes(records, model, params=SceneParams(min_confidence=0))
    assert ev.metrics["class_agnostic"]["recall"] >= 0.8
    known = {r["category"]: r for r in ev.metrics["per_category"]}
    assert known["bowl"]["n_truth"] == 4 and known["coffee_mug"]["n_truth"] == 6
    assert known["bowl"]["tp"] + known["coffee_mug"]["tp"] >= 8
    assert ev.metrics["n_known_found"] >= 22
    assert ev.metrics["label_accuracy"] >= 0.7


def test_cli_scene_gives_two_inputs_of_one_name_their_own_outputs(generated, model, tmp_path, capsys):
    """``scene a/x.png b/x.png -o OUT`` wrote both results to OUT/x.json, the second over the first."""
    import shutil

    model.save(tmp_path / "model")
    first = scan_scenes(generated / "scenes")[0]
    inputs = []
    for folder in ("a", "b"):
        (tmp_path / folder).mkdir()
        for f in (first.rgb, first.depth):
            shutil.copy(f, tmp_path / folder / f.name)
        inputs.append(str(tmp_path / folder / first.rgb.name))
    assert main(["scene", str(tmp_path / "model"), *inputs, "-o", str(tmp_path / "out"), "--json"]) == 0
    capsys.readouterr()
    stem = first.rgb.stem
    assert sorted(p.name for p in (tmp_path / "out").iterdir()) == sorted(
        [f"{stem}.json", f"{stem}.png", f"{stem}_2.json", f"{stem}_2.png"])
    assert [json.loads((tmp_path / "out" / f"{s}.json").read_text())["frame"] for s in (stem, f"{stem}_2")] == inputs


def test_scene_output_says_nothing_was_written_when_every_frame_failed(tmp_path, capsys):
    bad = tmp_path / "broken.pcd"
    bad.write_text("not a point cloud\n")
    assert main(["scene", str(bad), "-o", str(tmp_path / "out")]) == 2
    captured = capsys.readouterr()
    assert "written:" not in captured.out
    assert f"nothing written to {tmp_path / 'out'}: every frame failed" in captured.err
    assert not (tmp_path / "out").exists() or not any((tmp_path / "out").iterdir())


# --------------------------------------------------------------------------- tracking
def _noisy_frames_26(k, seed=0):
    """Frame 26 as a still Kinect sees it k times: its depth with the sensor's noise (sigma 1.2 mm
    + 1.9 mm (z - 0.4 m)^2, Nguyen et al. 2012) drawn anew each time."""
    depth, colour = _frame_26_images()
    rng = np.random.default_rng(seed)
    z = depth / 1000.0
    sigma_mm = 1000.0 * (0.0012 + 0.0019 * (z - 0.4) ** 2)
    for _ in range(k):
        noisy = np.where(depth > 0, np.rint(depth + sigma_mm * rng.standard_normal(depth.shape)), 0)
        yield noisy.clip(0, 65535).astype(np.uint16), colour


def test_a_still_camera_s_objects_keep_their_ids_and_labels_gather_every_frame():
    from dbn3d import pretrained
    from dbn3d.tracking import Tracker

    model = pretrained()
    tracker = Tracker()
    truth = [b.as_tuple() for b in read_scene_labels(TABLE / "table_1.mat")[26]]
    seen = {}  # track id -> (labelled box it lies on, its posteriors so far)
    for depth, colour in _noisy_frames_26(3):
        result = tracker.follow(recognize_scene(frame_from_rgbd(depth, colour), model), model)
        for o in result.objects:
            box = max(range(len(truth)), key=lambda j: box_iou(o.image_box, truth[j]))
            if box_iou(o.image_box, truth[box]) < 0.5:
                continue
            first_box, posteriors = seen.setdefault(o.track["id"], (box, []))
            assert first_box == box  # one id, one object
            posteriors.append(o.posterior)
            mean_log = np.log(np.clip(posteriors, 1e-12, 1)).mean(axis=0)
            assert o.track["frames"] == len(posteriors)
            assert o.track["label"] == str(model.labels_from_proba(np.exp(mean_log - mean_log.max())[None]
                                                                   / np.exp(mean_log - mean_log.max()).sum())[0])
    assert len(seen) >= 5 and all(len(p) == 3 for _, p in seen.values())  # every labelled object, every frame


def test_tracks_end_after_their_objects_are_gone_and_a_far_object_starts_its_own():
    from dbn3d.tracking import Tracker

    tracker = Tracker(gate=0.05, max_missed=1)
    p = np.array([[0.9, 0.1]])
    (a,) = tracker.update([[0.0, 0.0, 1.0]], p)
    (b,) = tracker.update([[0.02, 0.0, 1.0]], p)  # moved 2 cm: the same object
    (c,) = tracker.update([[0.30, 0.0, 1.0]], p)  # 30 cm away: another one
    assert a is b and c is not a and c.id == 2
    tracker.update(np.empty((0, 3)), np.empty((0, 2)))
    assert [t.id for t in tracker.tracks] == [2]  # the first unseen twice (max_missed=1), the second once
    tracker.update(np.empty((0, 3)), np.empty((0, 2)))
    assert tracker.tracks == []
    with pytest.raises(ValueError, match="gate"):
        Tracker(gate=0)


def test_a_tracked_object_reuses_its_keypoints_and_gets_the_answer_a_new_pass_would_give():
    """Frame 26 twice, as a still camera that saw no noise: on the second frame every object the
    whole view is unsure of is fused from the descriptors its track kept, and gets exactly the
    posterior a second keypoint pass gives; with keypoint_refresh=0 each frame describes anew."""
    from dbn3d import pretrained
    from dbn3d.fusion import CASCADE_CONFIDENCE
    from dbn3d.tracking import Tracker

    model = pretrained()
    frame = read_frame(FRAME_26)
    params = SceneParams(cascade=CASCADE_CONFIDENCE)  # its keypoints where its whole view is unsure
    fresh = recognize_scene(frame, model, params=params)
    unsure = [o.keypoints for o in fresh.objects]
    assert any(unsure) and not any(o.keypoints_reused for o in fresh.objects)
    for refresh, reused in ((10, unsure), (0, [False] * len(unsure))):
        tracker = Tracker(keypoint_refresh=refresh)
        first = recognize_scene(frame, model, tracker=tracker, params=params)
        second = recognize_scene(frame, model, tracker=tracker, params=params)
        assert not any(o.keypoints_reused for o in first.objects)
        assert [o.keypoints_reused for o in second.objects] == reused
        assert [o.to_json().get("keypoints_reused", False) for o in second.objects] == reused
        for a, b in zip(fresh.objects, second.objects, strict=True):
            np.testing.assert_allclose(b.posterior, a.posterior, rtol=1e-6)
            assert (b.label, b.track["frames"]) == (a.label, 2)


def test_a_kept_keypoint_pass_is_lent_only_to_the_same_object_soon_after():
    from dbn3d.description import Description
    from dbn3d.tracking import KEYPOINT_SIZE_RATIO, Tracker

    tracker = Tracker(gate=0.05, keypoint_refresh=2)
    (track,) = tracker.update([[0.0, 0.0, 1.0]], np.array([[0.9, 0.1]]))
    track.description, track.described_at, track.described_points = Description(np.zeros((3, 4))), 1, 1000
    here = [[0.01, 0.0, 1.0]]
    assert list(tracker.known_descriptions(here, [1000])) == [0]
    assert tracker.known_descriptions(here, [int(1000 * KEYPOINT_SIZE_RATIO) + 10]) == {}  # grown: changed
    assert tracker.known_descriptions(here, [int(1000 / KEYPOINT_SIZE_RATIO) - 10]) == {}  # shrunk: occluded
    assert tracker.known_descriptions([[0.2, 0.0, 1.0]], [1000]) == {}  # elsewhere: another object
    tracker.update(here, np.array([[0.9, 0.1]]))  # frame 2: the pass is 1 frame old, frame 3 would be 2
    assert list(tracker.known_descriptions(here, [1000])) == [0]
    tracker.update(here, np.array([[0.9, 0.1]]))  # frame 4 would be 3 frames after it
    assert tracker.known_descriptions(here, [1000]) == {}
    with pytest.raises(ValueError, match="keypoint_refresh"):
        Tracker(keypoint_refresh=-1)


def test_cli_scene_track_gives_each_object_of_a_still_sequence_one_id(tmp_path, capsys):
    for k, (depth, colour) in enumerate(_noisy_frames_26(2, seed=1)):
        Image.fromarray(colour).save(tmp_path / f"t_{k}.png")
        Image.fromarray(depth).save(tmp_path / f"t_{k}_depth.png")
    assert main(["scene", str(tmp_path / "t_0.png"), str(tmp_path / "t_1.png"), "--track", "--json"]) == 0
    first, second = json.loads(capsys.readouterr().out)
    ids = [{o["track"]["id"] for o in r["objects"]} for r in (first, second)]
    assert len(ids[0]) == len(first["objects"]) and len(ids[0] & ids[1]) >= 8  # most objects found again
    assert all(o["track"]["frames"] == 2 for o in second["objects"] if o["track"]["id"] in ids[0])


def test_the_cascade_answers_sure_objects_by_their_whole_view_and_fuses_the_rest():
    """The shipped model on real frame 26: an object whose whole-view posterior reaches the cascade's
    confidence gets exactly the answer the model gives a view without keypoints (none detected);
    every other object exactly its full fused posterior; with the cascade off, every object is
    described in full. The most probable class of every object is the same either way; an object
    answered by its whole view may be named where its keypoints would have lowered its confidence
    below the open-set threshold."""
    from dbn3d import pretrained
    from dbn3d.fusion import CASCADE_CONFIDENCE, cascade_proba

    model = pretrained()
    frame = read_frame(FRAME_26)
    _, groups = segment_scene(frame)
    clouds = [frame.cloud.select(g) for g in groups]
    full = [model.describe(c) for c in clouds]
    fused = model.proba_from_descriptors([d.descriptors for d in full], np.stack([d.global_descriptor for d in full]))
    no_keypoints = [np.empty((0, d.descriptors.shape[1]), np.float32) for d in full]
    whole = model.proba_from_descriptors(no_keypoints, np.stack([d.global_descriptor for d in full]))
    proba, descs, keypoints = cascade_proba(model, clouds, CASCADE_CONFIDENCE)
    assert keypoints.any() and not keypoints.all()  # frame 26 holds both kinds
    assert (whole[~keypoints].max(axis=1) >= CASCADE_CONFIDENCE).all()
    assert (whole[keypoints].max(axis=1) < CASCADE_CONFIDENCE).all()
    np.testing.assert_allclose(proba[~keypoints], whole[~keypoints], rtol=1e-6)
    np.testing.assert_allclose(proba[keypoints], fused[keypoints], rtol=1e-6)
    assert all((d.n_keypoints == 0) != k for d, k in zip(descs, keypoints, strict=True))
    every, _, all_keypoints = cascade_proba(model, clouds, None)
    np.testing.assert_allclose(every, fused, rtol=1e-6)
    assert all_keypoints.all()
    assert (proba.argmax(axis=1) == fused.argmax(axis=1)).all()
    result = recognize_scene(frame, model, params=SceneParams(cascade=CASCADE_CONFIDENCE))
    assert [o.keypoints for o in result.objects] == list(keypoints)
    assert [o.to_json()["keypoints"] for o in result.objects] == list(keypoints)
    off = recognize_scene(frame, model, params=SceneParams(cascade=None)).objects
    for o, o_off in zip(result.objects, off, strict=True):  # only the open set of a whole-view answer may differ:
        assert o.label == o_off.label or (not o.keypoints and o_off.label == "unknown"), (o.label, o_off.label)
    with pytest.raises(ValueError, match="cascade"):
        SceneParams(cascade=1.5)


def test_a_model_carries_its_own_cascade_into_the_scene_step(model, tmp_path):
    """``SceneParams.cascade`` defaults to the model's own: the shipped model's is 0 (every object of
    frame 26 answered by its whole view, exactly as a view without keypoints), a new Recognizer's
    0.95, and a saved model keeps what it was made with."""
    from dbn3d import Recognizer, pretrained
    from dbn3d.fusion import CASCADE_CONFIDENCE, cascade_proba

    shipped = pretrained()
    assert shipped.cascade == 0.0 and Recognizer().cascade == CASCADE_CONFIDENCE
    frame = read_frame(FRAME_26)
    result = recognize_scene(frame, shipped)
    assert result.objects and not any(o.keypoints for o in result.objects)
    proba, _, keypoints = cascade_proba(shipped, [frame.cloud.select(o.indices) for o in result.objects], 0.0)
    assert not keypoints.any()
    np.testing.assert_allclose(np.stack([o.posterior for o in result.objects]), proba, rtol=1e-6)
    assert [o.label for o in recognize_scene(frame, shipped, params=SceneParams(cascade=0)).objects] == \
        [o.label for o in result.objects]
    model.set_params(cascade=0.5).save(tmp_path / "m")
    loaded = Recognizer.load(tmp_path / "m")
    assert loaded.cascade == 0.5 and SceneParams().cascade_of(loaded) == 0.5
    assert SceneParams(cascade=None).cascade_of(loaded) is None and SceneParams(cascade=0.9).cascade_of(loaded) == 0.9
    model.set_params(cascade=CASCADE_CONFIDENCE)
    with pytest.raises(ValueError, match="cascade"):
        SceneParams(cascade="auto")


def test_predict_scene_and_the_api_give_one_view_the_same_answer(tmp_path, capsys):
    """One record makes every answer: the real objects of frame 26 as ``dbn3d scene`` labels them
    (the cascade off), as ``Recognizer.predict`` does, and, written to a file, as ``dbn3d predict``
    prints it; an object below the shipped model's threshold is unknown with its reason."""
    from dbn3d import pretrained, write_cloud
    from dbn3d.prediction import predictions

    model = pretrained()
    frame = read_frame(FRAME_26)
    result = recognize_scene(frame, model, params=SceneParams(cascade=None))
    clouds = [frame.cloud.select(o.indices) for o in result.objects]
    said = predictions(model, model.predict_proba(clouds))
    assert [o.label for o in result.objects] == [p.label for p in said] == [str(v) for v in model.predict(clouds)]
    assert [o.top3 for o in result.objects] == [p.top3 for p in said]
    unknown = [p for p in said if p.label == "unknown"]
    assert unknown and all(p.confidence < model.unknown_threshold_ and "below the model's open-set threshold"
                           in p.reason for p in unknown)
    assert all(o.to_json().get("reason") == p.reason for o, p in zip(result.objects, said, strict=True))
    paths = []
    for i, cloud in enumerate(clouds[:4]):
        paths.append(tmp_path / f"object_{i}.pcd")
        write_cloud(paths[-1], cloud)
    assert main(["predict", *map(str, paths), "--json"]) == 0
    printed = json.loads(capsys.readouterr().out)
    from dbn3d import read_cloud

    again = predictions(model, model.predict_proba([read_cloud(p) for p in paths]))
    for entry, p in zip(printed, again, strict=True):
        assert {k: entry.get(k) for k in ("label", "confidence", "top3", "reason")} == \
            {"reason": None, **p.to_json()}


@pytest.mark.parametrize("shape", ["disc", "square", "sliver"])
def test_the_table_outline_is_the_convex_hull_of_all_its_points(shape):
    """The table's outline is found from the points the eight-direction prefilter keeps: the same
    hull vertices as scipy's hull of every point, also for a square (four corners and points on its
    edges) and a thin sliver."""
    from scipy.spatial import ConvexHull

    from dbn3d.scene.segment import _not_deep_inside

    rng = np.random.default_rng(4)
    if shape == "disc":
        r, a = np.sqrt(rng.random(20000)), rng.uniform(0, 2 * np.pi, 20000)
        uv = np.c_[r * np.cos(a), r * np.sin(a)]
    elif shape == "square":
        uv = np.round(rng.uniform(-0.6, 0.6, size=(20000, 2)), 2)  # on a 1 cm grid: collinear rows
    else:
        uv = np.c_[rng.uniform(0, 1.5, 5000), rng.uniform(0, 0.002, 5000)]
    keep = _not_deep_inside(uv)
    assert keep.mean() < 0.5
    everything = {tuple(p) for p in uv[ConvexHull(uv).vertices]}
    kept = uv[keep]
    assert {tuple(p) for p in kept[ConvexHull(kept).vertices]} == everything
