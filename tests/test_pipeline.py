"""The recognition pipeline: Recognizer, the feature store (resume after SIGKILL, locking, Dask),
and the train / predict commands, on a small generated dataset."""

import json
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from conftest import WASHINGTON
from dbn3d import DBNClassifier, PointCloud, read_cloud
from dbn3d.cli import main
from dbn3d.datasets.synthetic import generate
from dbn3d.datasets.washington import load_view, scan
from dbn3d.pipeline import UNKNOWN, PipelineFormatError, Recognizer
from dbn3d.store import FeatureStore, StoreLockedError, _Lock, extract

CATS = ["bowl", "calculator", "coffee_mug", "marker"]


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    root = tmp_path_factory.mktemp("pipe") / "data"
    generate(root, categories=CATS, instances=2, frames=4, seed=1, workers=2, progress=False)
    return root


@pytest.fixture(scope="module")
def store(dataset, tmp_path_factory):
    return extract(dataset, tmp_path_factory.mktemp("store") / "s", progress=False)


def _small_dbn():
    return DBNClassifier((64,), epochs=15, pretrain_epochs=3, random_state=0, verbose=0)


def test_store_indexes_every_view_with_its_counts(store, dataset):
    assert len(store) == len(CATS) * 2 * 3 * 4
    assert store.descriptors.dtype == np.float32 and store.descriptors.shape[1] == 1344
    first = store.views[0]
    assert (first.category, first.video, first.frame, first.kind) == ("bowl", 1, 1, "pcd")
    assert sum(v.count for v in store.views) == store.descriptors.shape[0]
    assert all(v.count == v.keypoints - v.nan_rows for v in store.views)
    assert store.meta["features"]["descriptor"] == "cshot" and store.meta["state"] == "complete"


def test_killed_extraction_resumes_to_an_identical_store(dataset, store, tmp_path):
    target = tmp_path / "killed"
    code = ("from dbn3d.store import extract; "
            f"extract({str(dataset)!r}, {str(target)!r}, progress=False)")
    proc = subprocess.Popen([sys.executable, "-c", code])
    parts = target / "parts"
    deadline = time.time() + 120
    while time.time() < deadline and (not parts.exists() or len(list(parts.glob("*.npz"))) < 10):
        time.sleep(0.05)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    done = len(list(parts.glob("*.npz")))
    assert 0 < done < len(store)
    with pytest.raises(PipelineFormatError, match="did not finish"):
        FeatureStore(target)
    resumed = extract(dataset, target, progress=False)  # the dead run's lock is stale: taken over
    assert resumed.n_extracted == len(store) - done
    for name in ("descriptors.npy", "views.csv"):
        assert (target / name).read_bytes() == (store.folder / name).read_bytes()


def test_a_second_run_on_a_locked_store_refuses(dataset, tmp_path):
    target = tmp_path / "locked"
    target.mkdir()
    with _Lock(target), pytest.raises(StoreLockedError, match="another extraction"):
        extract(dataset, target, progress=False)


def test_store_with_other_parameters_is_refused(dataset, store):
    with pytest.raises(PipelineFormatError, match="other parameters"):
        extract(dataset, store.folder, descriptor="shot", progress=False)


def test_dask_local_cluster_gives_the_same_store(dataset, store, tmp_path):
    parallel = extract(dataset, tmp_path / "dask", workers=2, progress=False)
    assert (parallel.folder / "descriptors.npy").read_bytes() == (store.folder / "descriptors.npy").read_bytes()


def test_unreadable_views_are_listed_and_do_not_stop_the_run(dataset, tmp_path, capsys):
    import shutil

    broken = tmp_path / "broken"
    shutil.copytree(dataset / "marker", broken / "marker")
    victim = sorted((broken / "marker").rglob("*.pcd"))[0]
    victim.write_text("VERSION 0.7\nFIELDS x y z\n")
    assert main(["extract", str(broken), "-o", str(tmp_path / "s"), "--quiet"]) == 0
    out = capsys.readouterr().out
    assert "1 unreadable view(s)" in out and victim.stem in out
    assert main(["extract", str(broken), "-o", str(tmp_path / "s2"), "--quiet", "--strict"]) == 2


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
                 "--hidden", "64", "--epochs", "15", "--pretrain-epochs", "3", "--quiet"]) == 0
    line = capsys.readouterr().out
    accuracy = float(line.split("test accuracy ")[1].split()[0])
    assert accuracy > 0.7
    rec = Recognizer.load(model)
    files = [str(p) for p in sorted(dataset.rglob("*_2_1.pcd"))]
    assert main(["predict", str(model), *files, "--json"]) == 0
    results = json.loads(capsys.readouterr().out)
    assert [r["label"] for r in results] == list(rec.predict([read_cloud(f) for f in files]))
    assert all(len(r["top3"]) == 3 and 0 <= r["confidence"] <= 1 for r in results)
    assert set(results[0]["seconds"]) >= {"read", "normals", "keypoints", "descriptors", "classifier"}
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


def test_store_refuses_another_dataset_and_redescribes_changed_views(tmp_path, capsys):
    """Issue 15 item 1: a store knows which files it describes."""
    a, b, s = tmp_path / "A", tmp_path / "B", tmp_path / "S"
    generate(a, categories=["bowl", "marker"], instances=1, frames=2, seed=0, workers=1, progress=False)
    generate(b, categories=["bowl", "marker"], instances=1, frames=2, seed=1, workers=1, progress=False)
    first = extract(a, s, progress=False)
    rows = first.descriptors.copy()
    with pytest.raises(PipelineFormatError, match="holds the features of"):
        extract(b, s, progress=False)
    assert np.array_equal(FeatureStore(s).descriptors, rows)  # untouched
    again = extract(a, s, progress=False)
    assert again.n_extracted == 0
    # replace one view's cloud by the other dataset's (new content, new mtime): only it is described again
    view = scan(a, kinds=("pcd",))[0]
    source = next(b.rglob(view.paths["pcd"].name))
    os.replace(source, view.paths["pcd"])
    changed = extract(a, s, progress=False)
    assert changed.n_extracted == 1
    i = [v.name for v in changed.views].index(view.name)
    fresh = extract(b, tmp_path / "S2", progress=False)
    j = [v.name for v in fresh.views].index(view.name)
    np.testing.assert_array_equal(changed.view_descriptors(i), fresh.view_descriptors(j))


def test_full_disk_during_extraction_is_one_line_no_sigbus_and_resumable(dataset, store, tmp_path):
    """Issue 15 item 2, on a real full filesystem: a tmpfs with room for the parts but not for
    descriptors.npy. Skipped where tmpfs cannot be mounted (not root)."""
    parts = sum(f.stat().st_size for f in (store.folder / "parts").iterdir())
    mnt = tmp_path / "small"
    mnt.mkdir()
    size_kb = int(parts * 1.35 / 1024) + 64
    if subprocess.run(["mount", "-t", "tmpfs", "-o", f"size={size_kb}k", "tmpfs", str(mnt)],
                      capture_output=True).returncode != 0:
        pytest.skip("cannot mount a tmpfs here")
    try:
        target = mnt / "s"
        code = f"import sys; from dbn3d.cli import main; sys.exit(main(['extract', {str(dataset)!r}, '-o', {str(target)!r}, '--quiet']))"
        run = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
        assert run.returncode == 2, (run.returncode, run.stderr[-2000:])  # not -7 (SIGBUS)
        err = run.stderr.strip().splitlines()
        assert len(err) == 1 and err[0].startswith("dbn3d: error: ") and "No space left" in err[0]
        assert str(target) in err[0]
        assert not [p.name for p in target.iterdir() if p.name.endswith(".tmp")]  # no temporary file left
        subprocess.run(["mount", "-o", f"remount,size={size_kb * 4}k", str(mnt)], check=True)
        resumed = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
        assert resumed.returncode == 0, resumed.stderr[-2000:]
        assert np.array_equal(FeatureStore(target).descriptors, store.descriptors)
    finally:
        subprocess.run(["umount", str(mnt)], capture_output=True)


def test_python_and_cli_stores_record_the_same_feature_params(dataset, store, tmp_path, capsys):
    """One owner (FeatureParams): a store made by extract() with the defaults and one made by
    ``dbn3d extract`` record the same settings, so either may resume the other."""
    from dbn3d.pipeline import FeatureParams

    assert main(["extract", str(dataset), "-o", str(tmp_path / "cli"), "--quiet"]) == 0
    cli = json.loads((tmp_path / "cli" / "meta.json").read_text())["features"]
    assert cli == store.meta["features"] == FeatureParams().as_dict()
    assert main(["extract", str(dataset), "-o", str(store.folder), "--quiet"]) == 0
    assert "nothing new" in capsys.readouterr().out
    rec = Recognizer.from_store(store)
    assert rec.feature_params() == FeatureParams.from_dict(store.features)
    with pytest.raises(ValueError, match="not sift parameters"):
        FeatureParams(keypoint_params={"leaf": 0.01, "radius": 2})
