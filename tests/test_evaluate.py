"""Protocols as pure functions of the view table, metrics, and the report."""

import json
from dataclasses import dataclass

import numpy as np
import pytest

from conftest import WASHINGTON
from dbn3d.datasets.washington import read_trials
from dbn3d.evaluate import PUBLISHED, Result, class_table, wilson_interval, write_report
from dbn3d.learn.proba import rbf_svc_decision_function
from dbn3d.protocols import make_splits


@dataclass
class V:
    category: str
    instance: str
    video: int
    frame: int


def _views(categories=("apple", "bowl", "cell_phone"), instances=3, frames=12):
    return [V(c, f"{c}_{i}", v, f) for c in categories for i in range(1, instances + 1) for v in (1, 2, 4)
            for f in range(1, frames + 1)]


@pytest.mark.parametrize("protocol", ["paper-instance", "paper-category", "lai-instance", "lai-acf", "lai-category"])
def test_no_view_is_in_both_sets(protocol):
    views = _views()
    for split in make_splits(protocol, views, seed=1):
        assert len(np.intersect1d(split.train, split.test)) == 0
        assert len(split.train) and len(split.test)


def test_paper_instance_uses_one_instance_per_category_split_at_random():
    views = _views()
    (split,) = make_splits("paper-instance", views, seed=0)
    used = {views[i].instance for i in np.r_[split.train, split.test]}
    assert used == {"apple_1", "bowl_1", "cell_phone_1"}
    assert abs(len(split.test) - len(split.train)) <= 3


def test_category_protocols_never_train_on_a_test_instance():
    views = _views()
    for split in make_splits("lai-category", views, seed=2, n_trials=5):
        assert not {views[i].instance for i in split.test} & {views[i].instance for i in split.train}
        assert len({views[i].category for i in split.test}) == 3  # one held-out instance per category


def test_official_trials_hold_out_their_instances():
    trials = read_trials(WASHINGTON / "trials")
    views = _views(categories=("apple", "bowl", "cell_phone"), instances=6)
    splits = make_splits("lai-category", views, trials=trials)
    assert len(splits) == 10
    held = {views[i].instance for i in splits[0].test}
    assert held == {trials[0]["apple"], trials[0]["bowl"], trials[0]["cell_phone"]}


def test_leave_sequence_out_splits_by_video():
    views = _views()
    (split,) = make_splits("lai-instance", views)
    assert {views[i].video for i in split.train} == {1, 4} and {views[i].video for i in split.test} == {2}


def test_alternating_contiguous_frames_hold_out_two_of_nine_chunks():
    views = _views(frames=12)
    for split in make_splits("lai-acf", views, seed=0, n_trials=3):
        for instance in {v.instance for v in views}:
            test_frames = [(views[i].video, views[i].frame) for i in split.test if views[i].instance == instance]
            chunks = {(v, (f - 1) // 4) for v, f in test_frames}  # 12 frames: chunks 1-4, 5-8, 9-12
            assert len(chunks) == 2 and len(test_frames) == 2 * 4  # two whole chunks of the 9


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


@pytest.mark.parametrize("protocol", ["paper-instance", "paper-category", "lai-instance", "lai-acf", "lai-category"])
def test_validation_split_never_holds_a_test_view(protocol):
    """Early stopping's validation rows come from training views only, whole groups by the
    protocol's rule (a video per instance, an instance per category)."""
    from dbn3d.learn import DBNClassifier
    from dbn3d.pipeline import Recognizer
    from dbn3d.protocols import validation_groups

    views = _views()
    rng = np.random.default_rng(0)
    for split in make_splits(protocol, views, seed=1):
        task = split.task
        labels = np.array([getattr(views[i], task) for i in split.train])
        groups = validation_groups(protocol, views, split.train)
        # each training view: 2 descriptors whose first value is the view's index
        per_view = [np.c_[np.full((2, 1), i, np.float32), rng.random((2, 3), dtype=np.float32)] for i in split.train]
        clf = DBNClassifier((4,), epochs=2, pretrain_epochs=0, early_stopping=True, n_iter_no_change=1,
                            standardize=False, random_state=0)
        rec = Recognizer(classifier=clf, fusion="local", random_state=0).fit_descriptors(per_view, labels,
                                                                                    groups=groups)
        X = np.concatenate(per_view)
        held_views = np.unique(X[rec.classifier_.validation_rows_, 0].astype(int))
        assert len(held_views) and np.isin(held_views, split.train).all()
        assert not np.isin(held_views, split.test).any()
        if groups is not None:
            key = "video" if protocol in ("lai-instance", "lai-acf") else "instance"
            for i in held_views:  # the whole group of that class is held out
                same = [j for j in split.train if getattr(views[j], key) == getattr(views[i], key)
                        and getattr(views[j], task) == getattr(views[i], task)]
                assert np.isin(same, held_views).all()
