"""The recognition pipeline: Recognizer and the train / predict / evaluate commands, on a small
generated dataset (the ``dataset`` and ``store`` fixtures of conftest.py; the store itself is
tested in test_store.py)."""

import json
import os
import subprocess
import sys

import numpy as np
import pytest

from conftest import WASHINGTON
from dbn3d import DBNClassifier, PointCloud, read_cloud
from dbn3d.cli import main
from dbn3d.datasets.washington import load_view, scan
from dbn3d.pipeline import UNKNOWN, PipelineFormatError, Recognizer
from dbn3d.store import FeatureStore


def _small_dbn():
    return DBNClassifier((64,), epochs=15, pretrain_epochs=3, random_state=0, verbose=0)


def test_recognizer_fits_predicts_and_reports_unknown_views(dataset, store):
    views = [v for v in scan(dataset, kinds=("pcd",))]
    clouds = [load_view(v) for v in views[::3]]
    labels = [v.category for v in views[::3]]
    rec = Recognizer(classifier=_small_dbn(), random_state=0).fit(clouds, labels)
    assert rec.score(clouds, labels) > 0.8
    tiny = PointCloud(np.zeros((5, 3)) + [0, 0.8, 0], rgb=np.zeros((5, 3), np.uint8))
    assert rec.predict([tiny])[0] == UNKNOWN
    assert np.isnan(rec.predict_proba([tiny])).all()


def test_mean_log_proba_divides_out_the_descriptor_prior():
    # class "few" gives 4 descriptors a view, class "many" 40: a calibrated classifier learns a
    # 1:10 descriptor prior, which must not decide the views (naive Bayes over the keypoints)
    from sklearn.linear_model import LogisticRegression

    rng = np.random.default_rng(0)

    def views(n, label):
        size, mean = (4, 1.0) if label == "few" else (40, 0.0)
        return [rng.normal(mean, 1.0, (size, 1)) for _ in range(n)], [label] * n
    (xa, ya), (xb, yb) = views(30, "few"), views(30, "many")
    (ta, la), (tb, lb) = views(200, "few"), views(200, "many")
    rec = Recognizer(classifier=LogisticRegression(), fusion="local").fit_descriptors(xa + xb, ya + yb)
    np.testing.assert_allclose(rec.descriptor_prior_[list(rec.classes_).index("few")], 120 / 1320)
    test, truth = ta + tb, np.array(la + lb)

    def balanced_accuracy(proba):
        pred = rec.classes_[proba.argmax(1)]
        return np.mean([np.mean(pred[truth == c] == c) for c in rec.classes_])
    corrected = rec.proba_from_descriptors(test)
    # the same posteriors by hand: softmax over classes of mean_i log p(c | x_i) - log prior(c)
    p = rec.classifier_.predict_proba(test[0])
    expected = np.exp(np.log(p).mean(0) - np.log(rec.descriptor_prior_))
    np.testing.assert_allclose(corrected[0], expected / expected.sum(), rtol=1e-6)  # float32 descriptors
    rec.descriptor_prior_ = None  # what the product of posteriors alone gives
    naive = rec.proba_from_descriptors(test)
    assert balanced_accuracy(corrected) > balanced_accuracy(naive) + 0.15
    assert balanced_accuracy(corrected) > 0.8


class _FixedProba:
    """A fitted stand-in classifier: descriptor value 0 -> (0.9, 0.1), value 1 -> (0, 1)."""

    classes_ = np.array(["a", "b"])

    def predict_proba(self, X):
        return np.where(np.asarray(X)[:, :1] > 0.5, [[0.0, 1.0]], [[0.9, 0.1]])


def test_one_keypoint_cannot_veto_a_class_the_others_agree_on():
    # nine keypoints say "a" at 0.9 and one gives "a" a posterior of 0: the product of the ten
    # posteriors is 0 for "a" without a floor; with the floor, the nine decide (Kittler et al. 1998)
    view = [np.array([[0.0]] * 9 + [[1.0]])]

    def proba(floor):
        rec = Recognizer(fusion="local", proba_floor=floor)
        rec.classifier_, rec.classes_, rec.descriptor_prior_ = _FixedProba(), _FixedProba.classes_, np.array([0.5, 0.5])
        return rec.proba_from_descriptors(view)[0]
    floored = proba(1e-4)
    expected = np.exp([np.mean(9 * [np.log(0.9)] + [np.log(1e-4)]), np.log(0.1) * 0.9])
    np.testing.assert_allclose(floored, expected / expected.sum(), rtol=1e-9)
    assert floored.argmax() == 0
    assert proba(Recognizer().proba_floor).argmax() == 1  # the default, plain product: one zero overrules nine
    for bad in (0, 1, -1e-3, "1e-4", True):
        with pytest.raises(ValueError, match="proba_floor"):
            Recognizer(proba_floor=bad).describe(PointCloud(np.zeros((40, 3))))


def test_training_budget_spreads_evenly_over_the_views():
    from sklearn.linear_model import LogisticRegression

    rng = np.random.default_rng(0)
    views = [rng.normal(i % 2, 1.0, (50 if i else 3, 4)) for i in range(10)]
    labels = ["a", "b"] * 5
    fit = Recognizer(classifier=LogisticRegression(), fusion="local", max_descriptors=100).fit_descriptors(views, labels)
    assert fit.n_descriptors_fit_ == 3 + 9 * 10  # 10 a view; the view with 3 gives its 3
    both = Recognizer(classifier=LogisticRegression(), fusion="local", max_descriptors=100, max_descriptors_per_view=4)
    assert both.fit_descriptors(views, labels).n_descriptors_fit_ == 3 + 9 * 4
    assert Recognizer(classifier=LogisticRegression(), fusion="local").fit_descriptors(views, labels).n_descriptors_fit_ == 453


def test_global_aggregate_describes_each_view_once(dataset):
    cloud = load_view(scan(dataset, kinds=("pcd",))[0])
    d = Recognizer(aggregate="global").describe(cloud)
    assert d.descriptors.shape == (1, 1344) and d.n_keypoints == 1


def test_train_save_load_predict_from_the_store(store, tmp_path, dataset, capsys):
    model = tmp_path / "model"
    assert main(["train", str(store.folder), "-o", str(model), "--task", "category", "--split", "lai-instance",
                 "--hidden", "64", "--epochs", "15", "--pretrain-epochs", "3", "--proba-floor", "0.001", "--global-smoothing", "0.2",
                 "--quiet"]) == 0
    line = capsys.readouterr().out
    accuracy = float(line.split("test accuracy ")[1].split()[0])
    assert accuracy > 0.7
    rec = Recognizer.load(model)
    assert rec.proba_floor == 0.001 and rec.global_smoothing == 0.2  # the command's settings are the saved model's
    chosen = line.splitlines()[1]  # what the fit chose, said
    assert "held-out training views (validation accuracy" in chosen
    assert f"keypoint weight {rec.fusion_weight_:g};" in chosen and "unknown" in chosen
    files = [str(p) for p in sorted(dataset.rglob("*_2_1.pcd"))]
    assert main(["predict", str(model), *files, "--json"]) == 0
    results = json.loads(capsys.readouterr().out)
    assert [r["label"] for r in results] == list(rec.predict([read_cloud(f) for f in files]))
    assert all(len(r["top3"]) == 3 and 0 <= r["confidence"] <= 1 for r in results)
    assert set(results[0]["seconds"]) >= {"read", "normals", "keypoints", "descriptors", "classifier", "total"}
    for r in results:  # the stages add up to the file's total (what is left is bookkeeping between them)
        stages = sum(v for k, v in r["seconds"].items() if k != "total")
        assert stages <= r["seconds"]["total"] <= stages * 1.05 + 0.01
    crop = WASHINGTON / "rgbd-dataset" / "bowl" / "bowl_1" / "bowl_1_1_1_crop.png"
    assert main(["predict", str(model), str(crop)]) == 0  # a real Washington crop set is accepted


def test_evaluate_command_writes_the_report_of_each_protocol_and_model(store, tmp_path, capsys):
    report = tmp_path / "report"
    assert main(["evaluate", str(store.folder), "--protocol", "paper-category", "lai-instance", "--models",
                 "linear-svm", "knn", "-o", str(report)]) == 0
    printed = capsys.readouterr().out
    metrics = json.loads((report / "metrics.json").read_text())
    runs = {(s["protocol"], s["model"]): s for s in metrics["summaries"]}
    assert set(runs) == {(p, m) for p in ("paper-category", "lai-instance") for m in ("linear-svm", "knn")}
    for s in runs.values():
        assert f"{100 * s['accuracy']:.1f}%" in printed and s["n_test_views"] > 0
    assert (report / "report.md").exists() and (report / "report.html").exists()
    assert main(["evaluate", str(store.folder), "--protocol", "cross-style", "-o", str(tmp_path / "r2")]) == 2
    assert "cross-style needs --test-store" in capsys.readouterr().err
    assert not (tmp_path / "r2").exists()


def test_evaluate_local_part_sets_the_columns_every_model_reads(store, tmp_path, monkeypatch):
    """``dbn3d evaluate --local-part shot``: every model reads CSHOT's first 352 values (32 volumes x
    11 cosine bins, SHOT's histogram); left out, the default model chooses and the others read all
    1,344 values."""
    import dbn3d.evaluate

    widths = {}

    class Recording(Recognizer):
        def fit_descriptors(self, *args, **kwargs):
            out = super().fit_descriptors(*args, **kwargs)
            widths.setdefault(type(self.classifier_).__name__, []).append(self.classifier_.n_features_in_)
            return out

    monkeypatch.setattr(dbn3d.evaluate, "Recognizer", Recording)
    args = ["evaluate", str(store.folder), "--protocol", "lai-instance", "--models", "knn", "random-forest", "--quiet"]
    assert main([*args, "-o", str(tmp_path / "a"), "--local-part", "shot"]) == 0
    assert widths == {"KNeighborsClassifier": [352], "RandomForestClassifier": [352]}
    assert '"local_part": "shot"' in (tmp_path / "a" / "report.md").read_text()
    widths.clear()
    assert main([*args, "-o", str(tmp_path / "b")]) == 0
    assert widths == {"KNeighborsClassifier": [1344], "RandomForestClassifier": [1344]}
    with pytest.raises(SystemExit) as stop:
        main([*args, "-o", str(tmp_path / "c"), "--local-part", "colour"])
    assert stop.value.code == 2 and not (tmp_path / "c").exists()


def test_a_part_the_store_s_descriptor_lacks_is_refused_as_the_flag_s_error(dataset, tmp_path, capsys):
    """--local-part shot on a SHOT store, --global-part colour on a store of the shape descriptor:
    exit 2, one line naming the store, the flag and the parts there are; nothing written."""
    small = tmp_path / "s"
    assert main(["extract", str(dataset), "-o", str(small), "--descriptor", "shot", "--global-descriptor", "shape",
                 "--limit", "8", "--quiet"]) == 0
    capsys.readouterr()
    cases = [(["train", str(small), "-o", str(tmp_path / "m"), "--local-part", "shot"], "--local-part shot",
              "descriptor is shot; it has no parts"),
             (["train", str(small), "-o", str(tmp_path / "m"), "--global-part", "colour"], "--global-part colour",
              "descriptor is shape; it has no parts"),
             (["evaluate", str(small), "--protocol", "lai-instance", "-o", str(tmp_path / "r"), "--local-part", "shot"],
              "--local-part shot", "descriptor is shot")]
    for argv, flag, why in cases:
        assert main([*argv, "--quiet"]) == 2
        err = capsys.readouterr().err
        assert str(small) in err and flag in err and why in err and "Traceback" not in err
    assert not (tmp_path / "m").exists() and not (tmp_path / "r").exists()


def test_evaluate_gives_every_model_the_probability_floor_asked_for(store, tmp_path, monkeypatch, capsys):
    """--proba-floor and --global-smoothing reach every model's Recognizer; without them, its defaults."""
    import dbn3d.evaluate

    floors = []

    class Recording(Recognizer):
        def fit_descriptors(self, *args, **kwargs):
            floors.append((self.proba_floor, self.global_smoothing))
            return super().fit_descriptors(*args, **kwargs)

    monkeypatch.setattr(dbn3d.evaluate, "Recognizer", Recording)
    args = ["evaluate", str(store.folder), "--protocol", "lai-instance", "--models", "knn", "linear-svm", "--quiet"]
    assert main([*args, "-o", str(tmp_path / "a"), "--proba-floor", "0.001", "--global-smoothing", "0"]) == 0
    assert floors == [(0.001, 0.0)] * 2
    assert main([*args, "-o", str(tmp_path / "b")]) == 0
    assert floors[2:] == [(Recognizer().proba_floor, Recognizer().global_smoothing)] * 2
    with pytest.raises(SystemExit) as stop:
        main([*args, "-o", str(tmp_path / "c"), "--proba-floor", "1"])
    assert stop.value.code == 2 and "proba-floor" in capsys.readouterr().err


def test_model_or_store_with_missing_parts_raise_clear_errors(store, tmp_path):
    with pytest.raises(PipelineFormatError, match="recognizer.json is missing"):
        Recognizer.load(tmp_path)
    with pytest.raises(PipelineFormatError, match="meta.json is missing"):
        FeatureStore(tmp_path)
    model = tmp_path / "m"
    picks = list(range(0, len(store), 6))
    Recognizer(classifier=_small_dbn(), fusion="local").fit_descriptors(store.per_view(picks), store.labels("category")[picks]).save(model)
    config = json.loads((model / "recognizer.json").read_text())
    config["version"] = 99
    (model / "recognizer.json").write_text(json.dumps(config))
    with pytest.raises(PipelineFormatError, match="version 99"):
        Recognizer.load(model)
    assert main(["predict", str(model), "x.pcd"]) == 2


def test_numba_kernels_are_cached_across_processes(tmp_path):
    """The numba kernels are cached on disk: a fresh process pays no compilation."""
    path = str(WASHINGTON / "rgbd-dataset_pcd_ascii" / "food_bag_1_1_1.pcd")
    code = (f"import time, numpy as np, dbn3d; c = dbn3d.read_cloud({path!r}); t = time.perf_counter(); "
            "from dbn3d.pipeline import describe; describe(c); print(time.perf_counter() - t)")
    subprocess.run([sys.executable, "-c", code], check=True, capture_output=True)  # fills the cache
    out = subprocess.run([sys.executable, "-c", code], check=True, capture_output=True, text=True,
                         env={**os.environ})
    assert float(out.stdout.strip()) < 10.0  # compiling normals + SIFT + CSHOT takes far longer


def test_progress_appears_when_asked_and_never_when_quiet(store, dataset, tmp_path, capsys):
    views = [v for v in scan(dataset, kinds=("pcd",))][::4]
    clouds, labels = [load_view(v) for v in views], [v.category for v in views]
    small = DBNClassifier.regularized(hidden_layer_sizes=(16,), pretrain_epochs=1, epochs=2, random_state=0)
    Recognizer(classifier=small, random_state=0).fit(clouds, labels, progress=False)
    out = capsys.readouterr()
    assert out.out == "" and out.err == ""
    Recognizer(classifier=small, random_state=0).fit(clouds, labels, groups=[v.instance for v in views],
                                                     progress=True)
    err = capsys.readouterr().err
    assert "describing" in err and "view/s" in err  # tqdm: rate (and ETA)
    assert "fine-tuning" in err and "pre-training" in err
    args = ["evaluate", str(store.folder), "--protocol", "lai-instance", "--models", "knn", "linear-svm"]
    assert main([*args, "-o", str(tmp_path / "r1"), "--quiet"]) == 0
    assert capsys.readouterr().err == ""
    assert main([*args, "-o", str(tmp_path / "r2")]) == 0
    err = capsys.readouterr().err
    assert "lai-instance knn 1/1" in err and "2/2" in err  # which protocol, model and trial, and the count


def test_predict_gives_each_file_its_result_or_its_named_error(store, tmp_path, dataset, capsys):
    model = tmp_path / "model"
    assert main(["train", str(store.folder), "-o", str(model), "--task", "category", "--hidden", "16",
                 "--epochs", "2", "--pretrain-epochs", "1", "--quiet"]) == 0
    good = str(sorted(dataset.rglob("*_1_1.pcd"))[0])
    colourless = tmp_path / "grey.pcd"
    cloud = read_cloud(good)
    from dbn3d import write_cloud

    write_cloud(colourless, PointCloud(cloud.xyz))
    empty = tmp_path / "empty.pcd"
    empty.write_text("")
    capsys.readouterr()
    assert main(["predict", str(model), good, str(colourless), str(empty), "--json"]) == 2
    captured = capsys.readouterr()
    results = json.loads(captured.out)
    assert [r["file"] for r in results] == [good, str(colourless), str(empty)]
    assert "label" in results[0] and "error" not in results[0]
    assert "colour" in results[1]["error"] and str(colourless) in results[1]["error"]
    assert str(empty) in results[2]["error"]
    err = captured.err.strip().splitlines()
    assert len(err) == 2 and all(line.startswith("dbn3d: error: ") for line in err)
    assert str(colourless) in err[0] and str(empty) in err[1]


def test_predict_with_a_feature_store_for_a_model_says_to_train_it(store, dataset, capsys):
    good = str(sorted(dataset.rglob("*_1_1.pcd"))[0])
    assert main(["predict", str(store.folder), good]) == 2
    err = capsys.readouterr().err
    assert f"{store.folder}: a feature store, not a model; train one from it first (dbn3d train {store.folder}" in err
    assert "Traceback" not in err


def test_the_default_recognizer_fits_on_one_view_a_class_with_a_warning_and_predicts(store):
    """Teaching a robot new objects from one scan each: nothing can be held out to choose the
    fusion weight or the parts, so the fit uses fixed settings and says so, never an exception."""
    import warnings

    from dbn3d.errors import Dbn3dWarning

    labels = store.labels("category")
    one = [int(np.flatnonzero(labels == c)[0]) for c in np.unique(labels)]
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        rec = Recognizer(random_state=0).fit_descriptors(store.per_view(one), labels[one],
                                                         global_descriptors=store.globals(one))
    said = [str(w.message) for w in caught if issubclass(w.category, Dbn3dWarning)]
    assert any("single training view" in m and "bowl" in m for m in said)
    assert any("fixed settings" in m and "keypoint weight 0.5" in m for m in said)
    assert rec.fusion_weight_ == 0.5 and rec.unknown_threshold_ is None
    rest = np.setdiff1d(np.arange(len(store)), one)
    pred = rec.labels_from_proba(rec.proba_from_descriptors(store.per_view(rest), store.globals(rest)))
    assert np.mean(pred == labels[rest]) > 0.5  # 4 categories: chance is 0.25


def test_evaluate_models_default_runs_the_recognizer_s_default_and_marks_its_row(store, tmp_path, monkeypatch):
    """``--models default`` names whatever classifier the Recognizer uses by default; the report's
    table marks that row, so a reader sees which of the models a plain ``Recognizer()`` is."""
    import dbn3d.evaluate
    from dbn3d.learn.models import DEFAULT_MODEL

    made = []

    def small(name, *, seed=0, quick=False):  # the run's name is what is tested, not the DBN's training
        made.append(name)
        return _small_dbn()

    monkeypatch.setattr(dbn3d.evaluate, "make_model", small)
    assert main(["evaluate", str(store.folder), "--protocol", "lai-instance", "--models", "default", "--quiet",
                 "--max-descriptors", "500", "-o", str(tmp_path / "r")]) == 0
    assert made == [DEFAULT_MODEL]
    metrics = json.loads((tmp_path / "r" / "metrics.json").read_text())
    assert [s["model"] for s in metrics["summaries"]] == [DEFAULT_MODEL]
    assert f"| {DEFAULT_MODEL} (default) |" in (tmp_path / "r" / "report.md").read_text()


def test_a_cloud_larger_than_a_view_is_voxel_filtered_with_a_warning():
    """A scan of millions of points took minutes (its cost grows with every point); past
    MAX_VIEW_POINTS the cloud is voxel-filtered from SIFT's smallest scale, and the warning says so."""
    import warnings

    from dbn3d.description import MAX_VIEW_POINTS, describe
    from dbn3d.errors import Dbn3dWarning

    rng = np.random.default_rng(0)
    d = rng.normal(size=(MAX_VIEW_POINTS + 50_000, 3))
    xyz = (d / np.linalg.norm(d, axis=1, keepdims=True) * 0.06 + [0, 0, 0.8]).astype(np.float32)
    cloud = PointCloud(xyz, rgb=rng.integers(0, 256, (len(xyz), 3), dtype=np.uint8))  # SIFT reads the luma
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        desc = describe(cloud)
    said = [str(w.message) for w in caught if issubclass(w.category, Dbn3dWarning)]
    assert said == [f"{len(xyz)} points, more than a view needs ({MAX_VIEW_POINTS}): voxel-filtered at a 3 mm leaf "
                    f"to {desc.n_points} points"]
    # a 6 cm sphere at 3 mm: about its area over a leaf's face, far below the cap
    assert 2_000 < desc.n_points < 10_000 and len(desc.descriptors) > 10


def test_normals_in_the_file_that_are_not_finite_are_estimated_again_with_a_warning():
    """NaN normals stored in the input gave 0 descriptors without a reason or a warning."""
    import warnings

    from dbn3d.errors import Dbn3dWarning
    from dbn3d.pipeline import describe

    cloud = read_cloud(WASHINGTON / "rgbd-dataset_pcd_ascii" / "bowl_2_1_1.pcd")
    plain = describe(cloud)
    normals = np.full((len(cloud), 3), np.nan, np.float32)
    with_nan = PointCloud(cloud.xyz, rgb=cloud.rgb, normals=normals)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        desc = describe(with_nan)
    assert any(issubclass(w.category, Dbn3dWarning) and "normals are not finite" in str(w.message) for w in caught)
    assert len(desc.descriptors) == len(plain.descriptors) > 0


def test_keypoint_settings_are_checked_by_the_detector_registry():
    """One table names the detectors and their parameters: FeatureParams fills in the defaults and
    refuses an unknown parameter or a value of the wrong kind, as a saved model's check does."""
    from dbn3d.description import KEYPOINT_DETECTORS, FeatureParams

    assert FeatureParams(keypoints="uniform").keypoint_params == {"leaf": KEYPOINT_DETECTORS["uniform"].defaults["leaf"]}
    assert FeatureParams(keypoint_params={"n_octaves": 2}).keypoint_params["min_scale"] == 0.003
    with pytest.raises(ValueError, match="keypoints must be 'sift', 'uniform', 'voxel', got 'harris'"):
        FeatureParams(keypoints="harris")
    with pytest.raises(ValueError, match="n_octaves must be a count >= 1, got 0"):
        FeatureParams(keypoint_params={"n_octaves": 0})
    with pytest.raises(ValueError, match=r"leaf must be a length in \[0.0001, 1\] m, got -0.01"):
        FeatureParams(keypoints="voxel", keypoint_params={"leaf": -0.01})
    with pytest.raises(ValueError, match=r"min_scale must be a length in \[0.0001, 1\] m, got 1e-09"):
        FeatureParams(keypoint_params={"min_scale": 1e-9})
    with pytest.raises(ValueError, match="min_contrast must be a number > 0"):
        FeatureParams(keypoint_params={"min_contrast": 0.0})
    with pytest.raises(ValueError, match="min_scale is not uniform parameters"):
        FeatureParams(keypoints="uniform", keypoint_params={"min_scale": 0.003})


def test_top_classes_is_the_record_predict_and_scene_print():
    from dbn3d.pipeline import Recognizer

    rec = Recognizer()
    rec.classes_ = np.array(["apple", "bowl", "cap", "mug"])
    assert rec.top_classes(np.array([0.1, 0.6, 0.05, 0.25])) == [("bowl", 0.6), ("mug", 0.25), ("apple", 0.1)]
    assert rec.top_classes(np.array([0.1, 0.6, 0.05, 0.25]), k=1) == [("bowl", 0.6)]
    assert rec.top_classes(np.full(4, np.nan)) == []
