"""Protocols as pure functions of the view table, and as scikit-learn splitters."""

from dataclasses import dataclass

import numpy as np
import pytest

from conftest import WASHINGTON
from dbn3d.datasets.washington import read_trials
from dbn3d.protocols import LeaveInstanceOut, LeaveSequenceOut, ProtocolSplit, make_splits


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


def test_splitters_give_the_protocols_splits_to_scikit_learn():
    from sklearn.model_selection import check_cv

    views = _views()
    (lso,) = make_splits("lai-instance", views)
    (train, test), = LeaveSequenceOut(views).split(np.zeros(len(views)))
    np.testing.assert_array_equal(train, lso.train)
    np.testing.assert_array_equal(test, lso.test)
    cv = check_cv(LeaveInstanceOut(views, n_trials=4, seed=2))
    assert cv.get_n_splits() == 4
    for (tr, te), split in zip(cv.split(views), make_splits("lai-category", views, n_trials=4, seed=2), strict=True):
        np.testing.assert_array_equal(te, split.test)
        assert not {views[i].instance for i in tr} & {views[i].instance for i in te}
    assert ProtocolSplit("lai-acf", views, n_trials=3).get_n_splits() == 3
    with pytest.raises(ValueError, match="made for"):
        next(LeaveSequenceOut(views).split(np.zeros(5)))
    with pytest.raises(ValueError, match="unknown protocol"):
        ProtocolSplit("k-fold", views)


def test_grid_search_and_cross_val_score_over_a_recognizer_are_honest(tmp_path):
    """GridSearchCV over a feature parameter of a whole-view Recognizer, scored leave-sequence-out
    on generated views: every test fold is a video the fit never saw, and the search refits the
    best setting."""
    import tempfile
    from pathlib import Path

    from sklearn.model_selection import GridSearchCV, cross_val_score

    from dbn3d.datasets.synthetic import generate
    from dbn3d.datasets.washington import load_view, scan
    from dbn3d.pipeline import Recognizer

    with tempfile.TemporaryDirectory() as tmp:
        generate(Path(tmp) / "d", categories=["bowl", "marker", "notebook"], instances=2, frames=3, seed=4,
                 workers=1, progress=False)
        views = [v for v in scan(Path(tmp) / "d") if v.kind == "pcd"]
        clouds = [load_view(v) for v in views]
    labels = np.array([v.instance for v in views])
    rec = Recognizer(fusion="global", global_descriptor="shape", random_state=0)
    scores = cross_val_score(rec, clouds, labels, cv=LeaveSequenceOut(views))
    assert scores.shape == (1,) and 0.0 <= scores[0] <= 1.0
    search = GridSearchCV(rec, {"global_descriptor": ["shape", "colour-shape"]}, cv=LeaveSequenceOut(views))
    search.fit(clouds, labels)
    assert search.best_params_["global_descriptor"] in ("shape", "colour-shape")
    assert search.best_estimator_.global_descriptor == search.best_params_["global_descriptor"]
    assert search.best_score_ == max(search.cv_results_["mean_test_score"])
    assert search.best_score_ > 1 / len(set(labels))  # better than chance on a held-out video


def test_a_validation_split_of_too_few_samples_says_how_many_it_needs():
    """Two classes of two views each, no groups: 20 % of a class rounds to none; the error gives the
    count it has and the count it needs (it was 'needs at least two samples', which it had)."""
    from dbn3d.learn import holdout_split

    with pytest.raises(ValueError, match="the largest of the 2 classes has 2, and holding out 0.2 of a class "
                                         "needs at least 3"):
        holdout_split(np.array(["a", "a", "b", "b"]))
    train, held = holdout_split(np.array(["a", "a", "a", "b", "b"]))  # three views: one held out
    assert len(held) == 1 and len(train) == 4


def test_a_split_the_views_cannot_hold_is_refused_before_training_and_says_why():
    """Was: `dbn3d evaluate --protocol lai-instance` on views of video 1 only trained every model and
    reported nan %; lai-category on one instance a category said "0 training views of 0 categories"."""
    from dbn3d.protocols import check_split

    for split in make_splits("lai-acf", _views(), seed=1) + make_splits("lai-category", _views(), seed=1):
        check_split(split, _views(), where="S")  # the usual layout passes
    only_video_1 = [v for v in _views() if v.video == 1]
    (split,) = make_splits("lai-instance", only_video_1)
    with pytest.raises(ValueError, match=r"^S \(lai-instance\): no test views: lai-instance tests on video 2 .* "
                                         r"the views are of video 1$"):
        check_split(split, only_video_1, where="S")
    # bowl_2 was recorded at 45 degrees only: no training view of it
    views = [v for v in _views() if v.instance != "bowl_2" or v.video == 2]
    (split,) = make_splits("lai-instance", views)
    with pytest.raises(ValueError, match=r"1 test instance without any training view \(bowl_2\): .* video 2 only"):
        check_split(split, views, where="S")
    one_each = [v for v in _views() if v.instance.endswith("_1")]
    with pytest.raises(ValueError, match=r"\(lai-category trial 1\): 3 test categories without any training view "
                                         r"\(apple, bowl, cell_phone\): each held-out instance is the only one"):
        check_split(make_splits("lai-category", one_each)[0], one_each, where="S")
    # two frames of a video are two chunks, both held out
    short = [v for v in _views() if v.instance != "apple_3" or (v.video == 1 and v.frame <= 2)]
    bad = make_splits("lai-acf", short, seed=0, n_trials=3)
    with pytest.raises(ValueError, match=r"\(apple_3\): lai-acf holds out two of each object's frame chunks"):
        for s in bad:
            check_split(s, short, where="S")
    one_instance = _views(categories=("apple",), instances=1)
    with pytest.raises(ValueError, match=r"training views of 1 instance \(apple_1\); a model needs views of two"):
        check_split(make_splits("lai-instance", one_instance)[0], one_instance)
