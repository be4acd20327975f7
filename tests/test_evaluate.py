"""Metrics, the experiment runner and the report (the protocols: test_protocols.py)."""

import json

import numpy as np
import pytest

from conftest import classifier_file
from dbn3d.evaluate import PUBLISHED, Result, class_table, wilson_interval, write_report
from dbn3d.learn.proba import rbf_svc_decision_function


def test_wilson_interval_matches_textbook_values():
    # Wilson 95% intervals (Newcombe 1998, Table I): 81/263 -> 0.2553-0.3662; 15/148 -> 0.0624-0.1605
    np.testing.assert_allclose(wilson_interval(81, 263), (0.2553, 0.3662), atol=1e-4)
    np.testing.assert_allclose(wilson_interval(15, 148), (0.0624, 0.1605), atol=1e-4)


def test_class_table_counts_tp_fn_confusions_recall_precision():
    rows = {r["class"]: r for r in class_table(["a", "a", "a", "b", "b"], ["a", "a", "b", "b", "unknown"])}
    assert (rows["a"]["obj/c"], rows["a"]["TP"], rows["a"]["FN"], rows["a"]["wrong class"]) == (3, 2, 1, "b")
    assert rows["a"]["recall"] == pytest.approx(2 / 3) and rows["b"]["precision"] == pytest.approx(0.5)


@pytest.mark.parametrize("n_classes", [3, 10])
def test_fast_rbf_svm_decision_equals_scikit_learn(n_classes):
    from sklearn.datasets import load_digits
    from sklearn.svm import SVC

    X, y = load_digits(return_X_y=True)
    keep = y < n_classes
    X, y = X[keep] / 16, y[keep]
    svc = SVC(kernel="rbf", C=10.0, gamma="scale").fit(X[::2], y[::2])
    ours = rbf_svc_decision_function(svc, X[1::2], chunk=100)
    np.testing.assert_allclose(ours, svc.decision_function(X[1::2]), atol=1e-9)


def test_report_has_tables_figures_published_marks_and_metrics(tmp_path):
    rng = np.random.default_rng(0)
    truth = list(rng.choice(["apple", "bowl", "marker"], 60))
    results = []
    for model in ("dbn-paper", "linear-svm"):
        for protocol, task in (("paper-instance", "instance"), ("paper-category", "category")):
            pred = [t if rng.random() < 0.9 else "bowl" for t in truth]
            r = Result(protocol, "cshot", model, task)
            r.splits.append({"name": protocol, "y_true": truth, "y_pred": pred, "fit_s": 1.0, "predict_s": 0.1,
                             "history": [{"epoch": 1, "loss": 1.0, "train_error": 0.5}, {"epoch": 2, "loss": 0.5,
                                                                                         "train_error": 0.2}]})
            results.append(r)
    report = write_report(results, tmp_path / "rep", command="dbn3d evaluate ...", timings={"extract": 3.0})
    text = report.read_text()
    assert "Table 2" in text and "Table 3" in text and "wrong class" in text
    assert "published figures (other data, other features: not our measurements)" in text
    assert str(PUBLISHED["instance"]["the paper (SHOT / CSHOT)"][1]) in text
    assert "DBN at least as good" in text or "DBN worse by" in text
    html = (tmp_path / "rep" / "report.html").read_text()
    assert "data:image/png;base64," in html and "src=\"figures" not in html  # self-contained
    metrics = json.loads((tmp_path / "rep" / "metrics.json").read_text())
    assert len(metrics["summaries"]) == 4 and metrics["summaries"][0]["ci95"][0] <= metrics["summaries"][0]["accuracy"]
    assert (tmp_path / "rep" / "figures" / "accuracy_per_protocol.png").stat().st_size > 1000
    assert {p.name for p in (tmp_path / "rep" / "figures").glob("confusion_*")} == {
        "confusion_paper-instance_cshot_dbn-paper.png", "confusion_paper-category_cshot_dbn-paper.png"}
    # an evaluation of baselines only still gets its confusion matrices: the most accurate model's
    for r, acc in zip(results[2:], (0.5, 1.0), strict=True):
        r.splits[0]["y_pred"] = [t if i < acc * len(truth) else "x" for i, t in enumerate(truth)]
    write_report(results[2:] + [Result("paper-instance", "cshot", "knn", "instance", [dict(results[2].splits[0],
                                y_pred=truth)])], tmp_path / "base")
    assert {p.name for p in (tmp_path / "base" / "figures").glob("confusion_*")} == {
        "confusion_paper-instance_cshot_knn.png", "confusion_paper-category_cshot_linear-svm.png"}


@pytest.mark.slow
def test_quick_demo_runs_end_to_end_and_writes_the_report(tmp_path, capsys):
    from dbn3d.cli import main

    assert main(["demo", "--quick", "--out", str(tmp_path / "demo")]) == 0
    out = capsys.readouterr().out
    assert "paper-instance" in out and "cross-style" in out and "report:" in out
    metrics = json.loads((tmp_path / "demo" / "report" / "metrics.json").read_text())
    protocols = {s["protocol"] for s in metrics["summaries"]}
    assert protocols == {"paper-instance", "paper-category", "lai-instance", "lai-category", "cross-style"}
    best = max(s["accuracy"] for s in metrics["summaries"] if s["protocol"] == "paper-category")
    assert best > 0.8  # the pipeline learns something real even at smoke-test size
    # run again (as after a stop): the data, the stores and every evaluation run are reused
    assert main(["demo", "--quick", "--out", str(tmp_path / "demo")]) == 0
    again = json.loads((tmp_path / "demo" / "report" / "metrics.json").read_text())
    assert again["summaries"] == metrics["summaries"]
    assert all("runs reused" in k for k in again["timings"] if k.startswith(("train + test", "global + fused")))
    assert "scenes: category model reused + segment and label" in again["timings"]  # not trained again
    assert again["scenes"]["metrics"] == metrics["scenes"]["metrics"]  # the saved model finds what it found


def test_a_stopped_evaluation_resumes_and_gives_the_numbers_of_an_uninterrupted_one(store, tmp_path, monkeypatch,
                                                                                     capsys):
    """`dbn3d evaluate` on the real dataset runs for hours; stopped part-way it kept nothing and,
    started again, trained every model again. Every finished run is now kept in REPORT/runs: the
    same store, split, model and settings are not trained again, and the report is the one an
    uninterrupted evaluation writes. Runs of other settings are not taken, and kept for them."""
    import json

    from dbn3d import evaluate as ev
    from dbn3d.cli import main

    def accuracies(folder):
        return {(r["protocol"], r["model"]): r["accuracy"]
                for r in json.loads((folder / "metrics.json").read_text())["summaries"]}

    argv = ["evaluate", str(store.folder), "--protocol", "lai-instance", "lai-acf", "--n-trials", "2", "--models", "knn",
            "linear-svm", "--quiet", "--max-descriptors", "500"]  # 6 runs: 2 models x (1 + 2 splits)
    assert main([*argv, "-o", str(tmp_path / "whole")]) == 0
    whole = accuracies(tmp_path / "whole")

    fits = []
    run_split = ev._run_split

    def counted(*args, **kwargs):
        fits.append(args[5].model)  # the settings: its model
        if kill_at and len(fits) == kill_at:
            raise KeyboardInterrupt
        return run_split(*args, **kwargs)

    monkeypatch.setattr(ev, "_run_split", counted)
    out = tmp_path / "stopped"
    kill_at = 5  # lai-acf trial 1 of the linear SVM: 4 runs done
    assert main([*argv, "-o", str(out)]) == 130
    assert len(list((out / "runs").glob("*.json"))) == 4
    fits.clear()
    kill_at = None
    capsys.readouterr()
    assert main([*argv, "-o", str(out)]) == 0
    assert fits == ["linear-svm", "linear-svm"]
    said = capsys.readouterr()
    assert f"resuming: 4 of 6 runs are kept in {out / 'runs'}" in said.err  # at the start
    assert f"4 of 6 runs reused from {out / 'runs'}" in said.out
    assert accuracies(out) == whole
    # again, with the bar on: every run is kept, nothing is made, and no bar is drawn (it showed "0run")
    assert main([a for a in argv if a != "--quiet"] + ["-o", str(out)]) == 0
    said = capsys.readouterr()
    assert fits == ["linear-svm", "linear-svm"] and "resuming: 6 of 6 runs" in said.err
    assert "0run" not in said.err and "run/s" not in said.err and "s/run" not in said.err

    # another setting is another run: nothing reused, and the runs of the first settings are kept for them
    fits.clear()
    other = [*argv[:argv.index("linear-svm")], "--quiet", "--max-descriptors", "1000", "-o", str(out)]
    before = set((out / "runs").glob("*.json"))
    assert main(other) == 0
    theirs = set((out / "runs").glob("*.json")) - before
    assert fits == ["knn"] * 3 and len(theirs) == 3 and before <= set((out / "runs").glob("*.json"))
    # a run edited by hand (its labels changed, the file still valid JSON) is made again, with a warning
    victim = sorted(theirs)[0]
    victim.write_text(victim.read_text().replace('"y_pred": ["', '"y_pred": ["x'))
    fits.clear()
    capsys.readouterr()
    assert main(other) == 0
    assert fits == ["knn"] and capsys.readouterr().err.count(f"dbn3d: warning: {victim}: not a finished run") == 1
    fits.clear()
    assert main([*other, "--fresh"]) == 0  # every run made again, and kept
    assert fits == ["knn"] * 3 and len(list((out / "runs").glob("*.json"))) == 9
    # the first settings again: their 6 runs were kept, nothing is trained; a run of other dbn3d code or
    # other stores (its context not this evaluation's) can never be used again and is removed
    stale = sorted(theirs)[1]
    stale.write_text(stale.read_text().replace('"context": "', '"context": "0'))
    fits.clear()
    assert main([*argv, "-o", str(out)]) == 0
    assert fits == [] and not stale.exists() and len(list((out / "runs").glob("*.json"))) == 8


def test_cross_style_with_test_categories_the_training_store_lacks_is_refused():
    """Trained on one store and tested on another of other categories, every such view was a sure
    error reported as an accuracy."""
    from types import SimpleNamespace

    from dbn3d.evaluate import check_cross

    def fake(folder, categories):
        return SimpleNamespace(folder=folder, labels=lambda task: np.array(categories))

    check_cross(fake("A", ["bowl", "mug", "bowl"]), fake("B", ["mug"]))
    with pytest.raises(ValueError, match=r"^B \(the test store of cross-style\): 2 categories without any view "
                                         r"in A \(apple, tomato\)$"):
        check_cross(fake("A", ["bowl", "mug"]), fake("B", ["tomato", "bowl", "apple"]))


def test_runs_made_on_dask_workers_equal_the_serial_ones(store, tmp_path, capsys):
    """`dbn3d evaluate --workers 2`: the runs the cache lacks are made side by side on a local Dask
    cluster (one torch thread each), filed, and the report is the serial one's, prediction for
    prediction; a serial rerun finds them all."""
    import json

    from dbn3d.cli import main

    argv = ["evaluate", str(store.folder), "--protocol", "lai-instance", "--models", "knn", "dbn-nolearn", "--quiet",
            "--max-descriptors", "500"]
    assert main([*argv, "-o", str(tmp_path / "serial")]) == 0
    assert main([*argv, "-o", str(tmp_path / "par"), "--workers", "2"]) == 0

    def predictions(folder):
        return [[s["y_pred"] for s in r["splits"]] for r in json.loads((folder / "metrics.json").read_text())["results"]]

    assert predictions(tmp_path / "par") == predictions(tmp_path / "serial")
    assert len(list((tmp_path / "par" / "runs").glob("*.json"))) == 2
    capsys.readouterr()
    assert main([*argv, "-o", str(tmp_path / "par")]) == 0
    assert "2 of 2 runs reused" in capsys.readouterr().out


def test_planned_runs_made_in_this_process_leave_its_torch_threads_alone(store, tmp_path):
    import torch

    from dbn3d.evaluate import RunCache, evaluate_protocol, make_planned_runs

    cache = RunCache(tmp_path / "runs")
    cache.plan()
    evaluate_protocol(store, "lai-instance", "knn", cache=cache, max_descriptors=500)
    assert len(cache.planned) == 1 and not (tmp_path / "runs").exists()  # recorded, not made
    threads = torch.get_num_threads()
    assert make_planned_runs(cache) == 1 and torch.get_num_threads() == threads
    result = evaluate_protocol(store, "lai-instance", "knn", cache=cache, max_descriptors=500)
    assert cache.reused == 1 and len(result.splits[0]["y_pred"]) == len(result.splits[0]["y_true"])


def test_the_demo_s_scene_model_is_reused_only_for_the_same_store_settings_and_an_intact_file(store, tmp_path,
                                                                                             monkeypatch):
    """A demo run again (or resumed after a stop) loaded every evaluation run but trained its scene
    model again. It is now saved with the run cache's key and reused when the key and the files
    are the ones it was saved with; other settings, or a damaged file, train it again."""
    from dbn3d import evaluate
    from dbn3d.demo import _scene_model
    from dbn3d.evaluate import RunCache
    from dbn3d.learn import DBNClassifier

    # what is tested is the reuse, not the model: a small DBN of the registered kind trains in seconds
    monkeypatch.setattr(evaluate, "make_model", lambda name, *, seed=0, quick=False: DBNClassifier(
        (32,), epochs=5, pretrain_epochs=2, random_state=seed))

    cache = RunCache(tmp_path / "runs")
    folder = tmp_path / "models" / "scene"
    first, reused = _scene_model(store, folder, 0, True, cache)
    assert not reused and (folder / "KEY").is_file()
    idx = np.arange(len(store))
    expected = first.proba_from_descriptors(store.per_view(idx), store.globals(idx))
    again, reused = _scene_model(store, folder, 0, True, cache)
    assert reused
    np.testing.assert_allclose(again.proba_from_descriptors(store.per_view(idx), store.globals(idx)), expected,
                               atol=1e-6)
    assert not _scene_model(store, folder, 1, True, cache)[1]  # another seed: trained again (and saved)
    weights = classifier_file(folder)
    weights.write_bytes(weights.read_bytes()[:-8] + b"12345678")  # damaged: its checksum no longer matches
    assert not _scene_model(store, folder, 1, True, cache)[1]


def test_cross_style_between_stores_of_other_feature_settings_is_refused(dataset, store, tmp_path, capsys):
    """A test store of other normal radii was evaluated silently (and FPFH against CSHOT ended in
    scikit-learn's "X has 33 features"): the two stores' feature settings must agree."""
    from dbn3d.cli import main
    from dbn3d.store import extract

    other = extract(dataset, tmp_path / "other", normal_radius=0.015, limit=8, progress=False)
    assert main(["evaluate", str(store.folder), "--test-store", str(other.folder), "--protocol", "cross-style",
                 "--models", "knn", "-o", str(tmp_path / "report"), "--quiet"]) == 2
    err = capsys.readouterr().err
    assert f"{other.folder} (the test store of cross-style) was extracted with other feature settings than " \
           f"{store.folder}: normal_radius 0.01 / 0.015" in err and not (tmp_path / "report").exists()
