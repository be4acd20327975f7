"""The shipped category model: marked as built by its command, loads like any model, and runs
``dbn3d predict FILE`` / ``dbn3d scene FRAME`` on a fresh install without training."""

from __future__ import annotations

import json
import warnings
from pathlib import Path

import pytest

from conftest import SCENES, WASHINGTON
from dbn3d.cli import main
from dbn3d.datasets import CATEGORIES, SCENE_CATEGORIES
from dbn3d.learn.persist import file_sha256
from dbn3d.pretrained_model import BUILD_PARAMS, pretrained, pretrained_path

BOWL = WASHINGTON / "rgbd-dataset_pcd_ascii" / "bowl_2_1_1.pcd"


def test_the_shipped_files_are_the_ones_its_build_recorded():
    folder = pretrained_path()
    build = json.loads((folder / "BUILD.json").read_text())
    assert build["command"] == "python -m dbn3d.pretrained_model --build"
    assert build["params"] == BUILD_PARAMS and build["params"]["seed"] == 0
    weights = json.loads((folder / "recognizer.json").read_text()).get("classifier_file") or "classifier.safetensors"
    assert set(build["sha256"]) == {"recognizer.json", weights}
    for name, digest in build["sha256"].items():
        assert file_sha256(folder / name) == digest, name
    assert (folder / weights).stat().st_size < 8_000_000


def test_pretrained_knows_the_paper_s_10_and_every_category_of_the_rgbd_scenes_tables():
    model = pretrained()
    assert sorted(str(c) for c in model.classes_) == sorted(CATEGORIES + SCENE_CATEGORIES)
    assert model.fusion_weight_ == 0.1  # pinned by the build (docs/shipped-model.md)
    assert model.fusion == "fused" and model.descriptor == "cshot"
    assert not model.classifier_.signed_sqrt  # built before the default's signed_sqrt; the build pins it
    assert model.local_part_ is None and model.global_part_ is None  # all of CSHOT and of its shape descriptor
    assert model.local_part is None and model.global_part is None  # a refit of the loaded model chooses none either


def test_predict_without_a_model_uses_the_shipped_one(capsys):
    assert main(["predict", str(BOWL), "--json"]) == 0
    (result,) = json.loads(capsys.readouterr().out)
    assert result["label"] in CATEGORIES + SCENE_CATEGORIES + ("unknown",) and len(result["top3"]) == 3
    assert main(["predict", "pretrained", str(BOWL)]) == 0


def test_a_cloud_without_colour_is_named_with_what_reads_it(tmp_path, capsys):
    """The shipped model reads CSHOT: a depth-only cloud is that file's error, exit 2, and the hint
    is one a command-line user can follow (it was only ``use descriptor='shot'``, an API argument)."""
    from dbn3d import PointCloud, read_cloud, write_cloud

    grey = tmp_path / "grey.pcd"
    write_cloud(grey, PointCloud(read_cloud(BOWL).xyz))
    assert main(["predict", str(grey), "--json"]) == 2
    (result,) = json.loads(capsys.readouterr().out)
    assert result["error"].startswith(f"{grey}: descriptor 'cshot' needs colour; this cloud has none")
    assert "dbn3d extract --descriptor shot" in result["error"]


def test_a_cloud_with_nothing_to_describe_is_unknown_and_says_why(tmp_path, capsys):
    """A file that reads but holds no object (no points, three points, every point on one spot) is
    answered ``unknown`` with the reason in the table and the JSON -- not a bare ``unknown``, and not
    "needs colour" for an empty file without a colour field."""
    import numpy as np

    from dbn3d import PointCloud, write_cloud

    red = lambda n: np.tile(np.array([[200, 30, 20]], np.uint8), (n, 1))  # noqa: E731
    files = {"empty.pcd": PointCloud(np.zeros((0, 3), np.float32)),
             "three.pcd": PointCloud(np.array([[0, 0, 1], [0.01, 0, 1], [0, 0.01, 1]], np.float32), rgb=red(3)),
             "spot.pcd": PointCloud(np.full((500, 3), [0.1, 0.2, 0.8], np.float32), rgb=red(500))}
    for name, cloud in files.items():
        write_cloud(tmp_path / name, cloud)
    paths = [str(tmp_path / name) for name in files]
    assert main(["predict", *paths, "--json"]) == 0
    results = json.loads(capsys.readouterr().out)
    assert [r["label"] for r in results] == ["unknown"] * 3
    assert [r["reason"] for r in results] == [
        "0 valid points, fewer than the 30 a view needs", "3 valid points, fewer than the 30 a view needs",
        "its 500 points lie within 2 mm of each other: no shape to describe"]
    assert main(["predict", paths[1]]) == 0
    assert "unknown" in (out := capsys.readouterr().out) and "(3 valid points, fewer than the 30" in out


def test_scene_without_a_model(tmp_path, capsys):
    frame = SCENES / "table" / "table_1" / "table_1_26.png"
    assert main(["scene", str(frame), "-o", str(tmp_path), "--json"]) == 0
    (result,) = json.loads(capsys.readouterr().out)
    labels = [o["label"] for o in result["objects"]]
    assert "bowl" in labels and "coffee_mug" in labels  # the real bowl and mugs of frame 26


@pytest.mark.parametrize("argv", [["predict", "some-folder"], ["scene", "some-folder"]])
def test_a_model_without_inputs_is_one_clear_error(argv, capsys):
    assert main(argv) == 2
    assert "give the" in capsys.readouterr().err


@pytest.mark.filterwarnings("ignore:.*stray points")  # a real crop keeps a few far background pixels
def test_the_shipped_model_names_more_than_half_of_the_real_sample_views():
    """Trained on generated views only, it must still name most real Washington views of the
    sample (benchmarks/transfer.py measures 10 of 11, README)."""
    from dbn3d.datasets.washington import load_view, scan

    views = scan(WASHINGTON)  # one per view name, as dbn3d extract takes them
    assert len(views) == 11
    predicted = pretrained().predict([load_view(v) for v in views])
    right = sum(p == v.category for p, v in zip(predicted, views, strict=True))
    assert right / len(views) >= 0.8, list(zip([v.name for v in views], predicted, strict=True))


def test_a_cloud_in_a_camera_s_optical_frame_is_named_as_in_the_washington_axes_with_its_up(tmp_path, capsys):
    """The shipped whole view reads how a view stands to the camera's up (+z in the Washington
    axes); a ROS / PCL cloud in the optical frame (x right, y down, z forward) gives --up 0,-1,0, or
    its points' pixels or their place (ahead along +z) show it."""
    import numpy as np

    from dbn3d import PointCloud, read_cloud, write_cloud

    cloud = read_cloud(BOWL)
    x, y, z = cloud.xyz.T
    write_cloud(tmp_path / "optical.pcd", PointCloud(np.c_[x, -z, y], rgb=cloud.rgb))
    assert main(["predict", str(BOWL), "--json"]) == 0
    (washington,) = json.loads(capsys.readouterr().out)
    assert main(["predict", str(tmp_path / "optical.pcd"), "--up", "0,-1,0", "--json"]) == 0
    (optical,) = json.loads(capsys.readouterr().out)
    assert optical["label"] == washington["label"] == "bowl"
    assert optical["confidence"] == pytest.approx(washington["confidence"], abs=1e-4)
    assert main(["predict", str(tmp_path / "optical.pcd"), "--json"]) == 0  # its points lie ahead along +z
    (ahead,) = json.loads(capsys.readouterr().out)
    assert ahead["label"] == "bowl" and ahead["confidence"] == pytest.approx(optical["confidence"], abs=1e-6)
    # with its points' pixels (imX, imY, as the Washington PCDs carry them) its rows show its up
    write_cloud(tmp_path / "optical_pixels.pcd", PointCloud(np.c_[x, -z, y], rgb=cloud.rgb, pixels=cloud.pixels))
    assert main(["predict", str(tmp_path / "optical_pixels.pcd"), "--json"]) == 0
    (read_up,) = json.loads(capsys.readouterr().out)
    assert read_up["label"] == "bowl" and read_up["confidence"] == pytest.approx(washington["confidence"], abs=1e-3)
    assert main(["predict", str(tmp_path / "optical_pixels.pcd"), "--up", "0,0,1", "--json"]) == 0  # not turned
    (unturned,) = json.loads(capsys.readouterr().out)
    assert unturned["label"] != "bowl" or unturned["confidence"] < washington["confidence"] - 0.01
    # the Python API describes what it is given, and says when the view's place shows other axes
    from dbn3d import pretrained
    from dbn3d.errors import Dbn3dWarning
    from dbn3d.orientation import turn_up

    optical_cloud = read_cloud(tmp_path / "optical.pcd")
    with pytest.warns(Dbn3dWarning, match=r"ahead along its \+z axis, a camera's optical axes .*turn_up\(cloud, \(0, -1, 0\)\)"):
        pretrained().predict([optical_cloud])
    with warnings.catch_warnings():
        warnings.simplefilter("error", Dbn3dWarning)
        assert pretrained().predict([turn_up(optical_cloud, (0, -1, 0))])[0] == "bowl"
    with pytest.raises(SystemExit) as stop:  # argparse's usage error
        main(["predict", str(BOWL), "--up", "0,0,0"])
    assert stop.value.code == 2 and "expected a direction x,y,z" in capsys.readouterr().err


@pytest.mark.filterwarnings("ignore:.*stray points")
def test_predict_and_scene_read_a_folder_of_inputs(tmp_path, capsys):
    """`dbn3d predict FOLDER` took the folder for a model ("give the files after the model") and
    `dbn3d predict pretrained FOLDER` said "unknown extension"; a folder is now its clouds: one file
    per Washington view (a view in several releases once, as extract takes it) and any other
    PCD / PLY; for `scene`, every X.png beside an X_depth.png."""
    from dbn3d.datasets.washington import scan

    assert main(["predict", str(WASHINGTON), "--json"]) == 0
    rows = json.loads(capsys.readouterr().out)
    names = sorted(Path(r["file"]).name.split(".")[0].removesuffix("_depthcrop").removesuffix("_depth")
                   for r in rows)
    assert names == sorted(v.name for v in scan(WASHINGTON))  # the 11 views, each once
    one = next(r for r in rows if r["file"].endswith("bowl_2_1_1.pcd"))
    assert main(["predict", "pretrained", str(BOWL), "--json"]) == 0
    assert json.loads(capsys.readouterr().out)[0]["top3"] == one["top3"]

    frames = tmp_path / "frames"
    frames.mkdir()
    for f in ("table_1_26.png", "table_1_26_depth.png", "table_1_1.png", "table_1_1_depth.png"):
        (frames / f).write_bytes((SCENES / "table" / "table_1" / f).read_bytes())
    (frames / "notes.png").write_bytes((SCENES / "table" / "table_1" / "table_1_1.png").read_bytes())  # no depth
    assert main(["scene", str(frames), "--json"]) == 0
    assert [Path(r["frame"]).name for r in json.loads(capsys.readouterr().out)] == ["table_1_1.png",
                                                                                     "table_1_26.png"]
    empty = tmp_path / "empty"
    empty.mkdir()
    assert main(["predict", "pretrained", str(empty)]) == 2
    assert f"{empty}: a folder without PCD, PLY or Washington views" in capsys.readouterr().err
    assert main(["predict", str(empty)]) == 2
    assert f"{empty}: neither a model folder (no recognizer.json) nor a folder of clouds" in capsys.readouterr().err


def test_predict_and_scene_name_a_file_of_an_unread_kind(tmp_path, capsys):
    """`dbn3d predict bun0.pcd.gz` took the one file for a model and asked for "the files after
    the model"; a file is never a model (a model is a folder): the reader's error names it."""
    packed = tmp_path / "bun0.pcd.gz"
    packed.write_bytes(b"\x1f\x8b not a cloud")
    for command in ("predict", "scene"):
        assert main([command, str(packed)]) == 2
        captured = capsys.readouterr()
        assert f"{packed}: unknown extension '.gz'" in captured.err + captured.out
        assert "after the model" not in captured.err
        assert (".png beside its _depth.png" in captured.err) == (command == "scene")


def test_info_pretrained_describes_the_shipped_model(capsys, tmp_path, monkeypatch):
    """``predict pretrained`` and ``scene pretrained`` name the shipped model by that word; ``info``
    does too (it said "no such file or folder"), unless a file of that name is in the folder."""
    from dbn3d.cli import main

    monkeypatch.chdir(tmp_path)
    assert main(["info", "pretrained"]) == 0
    out = capsys.readouterr().out
    assert "dbn3d model, 14 classes: apple, bowl, calculator, cap" in out and str(pretrained_path()) in out
    model = pretrained()  # what it answers with: its threshold, temperature and scene cascade, as loaded
    assert (f"unknown below {model.unknown_threshold_:.3f} or {model.size_margin_:.2f}x smaller than every training "
            f"view of its class or {model.aspect_margin_:.2f}x longer or rounder (posteriors at temperature "
            f"{model.temperature_:.2f}); "
            "in scenes every object by its whole view (cascade 0)") in out


def test_predict_scene_and_the_api_share_one_open_set_rule(tmp_path, capsys):
    """A view below the model's threshold is ``unknown`` in ``Recognizer.predict``, ``dbn3d predict``
    and ``dbn3d scene`` alike (and one whose silhouette no training view of its class has): the
    shipped model applies its calibrated threshold by default, and ``--min-confidence`` /
    ``min_confidence`` moves it in all three the same way."""
    from dbn3d import read_cloud
    from dbn3d.scene import SceneParams, read_frame, recognize_scene

    model = pretrained()
    threshold = model.rejection_threshold()
    assert threshold == model.calibrated_threshold_ and 0.3 < threshold < 0.9  # applied without asking
    frame = read_frame(SCENES / "table" / "table_1" / "table_1_26.png")
    objects = recognize_scene(frame, model).objects
    assert len(objects) >= 6
    by_shape = [(o.reason or "").startswith(("its silhouette", "its proportions")) for o in objects]
    assert [o.label == "unknown" for o in objects] == [o.confidence < threshold or s for o, s in zip(objects, by_shape, strict=True)]
    # the fragment at the image's corner (no labelled object) it names a tomato is 2.3 times as long as wide
    (odd,) = [o for o, s in zip(objects, by_shape, strict=True) if s]
    assert odd.top3[0][0] == "tomato" and odd.confidence > threshold and odd.image_box[2] == 1
    assert "unknown" not in {o.label for o in recognize_scene(frame, model, params=SceneParams(min_confidence=0)).objects}
    assert main(["scene", str(frame.path), "--json", "--min-confidence", "0.999"]) == 0
    (scene,) = json.loads(capsys.readouterr().out)
    assert [o["label"] == "unknown" for o in scene["objects"]] == [o["confidence"] < 0.999 for o in scene["objects"]]
    assert sum(o["label"] == "unknown" for o in scene["objects"]) > sum(o.label == "unknown" for o in objects)
    bowl = read_cloud(BOWL)
    conf = float(model.predict_proba([bowl]).max())
    for t in (None, 0.0, 0.999, "auto"):
        api = str(model.predict([bowl], min_confidence=t)[0])
        assert main(["predict", str(BOWL), "--json"] + ([] if t is None else ["--min-confidence", str(t)])) == 0
        (cli,) = json.loads(capsys.readouterr().out)
        limit = model.rejection_threshold(t)
        assert api == cli["label"] and (api == "unknown") == (limit is not None and conf < limit), t
    with pytest.raises(ValueError, match="min_confidence must be None, 'auto' or a number in"):
        model.predict([bowl], min_confidence=1.5)


OTHER = Path(__file__).parent / "data" / "washington-other-categories"


@pytest.mark.parametrize("name", ["dry_battery_1_1_1", "glue_stick_1_1_1", "comb_1_4_195", "mushroom_1_4_285"])
def test_real_objects_of_categories_it_was_not_taught_are_unknown(name, capsys):
    """Real Washington views of a battery, a glue stick, a comb and a mushroom: smaller than any
    marker, flashlight or tomato the shipped model was taught (its size test), they are
    ``unknown`` in ``Recognizer.predict`` and ``dbn3d predict`` alike; the closed set names them."""
    from dbn3d import read_cloud

    model = pretrained()
    cloud = read_cloud(OTHER / f"{name}.pcd")
    assert model.predict([cloud])[0] == "unknown"
    assert model.predict([cloud], min_confidence=0)[0] in model.classes_
    assert main(["predict", str(OTHER / f"{name}.pcd"), "--json"]) == 0
    (said,) = json.loads(capsys.readouterr().out)
    assert said["label"] == "unknown" and ("silhouette" in said["reason"] or "threshold" in said["reason"])
    assert main(["predict", str(OTHER / f"{name}.pcd")]) == 0  # the table says why, under the view's line
    assert f"({said['reason']})" in capsys.readouterr().out
