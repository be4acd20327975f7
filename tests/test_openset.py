"""The open-set rule (dbn3d.openset): the posterior's threshold and the size test, one function
for predict, scene, the tracker and evaluate."""

import json
import shutil

import numpy as np
import pytest

from dbn3d.features import GLOBAL_DESCRIPTORS, SHAPE_STATISTICS_LENGTH
from dbn3d.model_file import _config_checksum
from dbn3d.openset import (
    MIN_SIZE_MARGIN,
    UNKNOWN,
    class_smallest,
    decide,
    fit_size_margin,
    silhouettes,
)
from dbn3d.pipeline import PipelineFormatError, Recognizer
from dbn3d.prediction import predictions


def _views(rng, n, d2_level, extents):
    """``n`` shape descriptors: D2 bins at ``d2_level`` (what tells the classes apart) and the
    2-98 % extents ``extents`` (metres, in the principal axes' order) with 5 % jitter."""
    G = np.zeros((n, SHAPE_STATISTICS_LENGTH), np.float32)
    G[:, :3] = np.asarray(extents) / 4
    G[:, 3:6] = np.asarray(extents) * rng.uniform(0.95, 1.05, (n, 3))
    G[:, 6:] = d2_level + rng.normal(0, 0.02, (n, SHAPE_STATISTICS_LENGTH - 6))
    return G


@pytest.fixture(scope="module")
def model():
    """A whole-view model of two classes of equal size told apart by their D2 shape, its
    threshold and size margin fitted on a held-out group of each class."""
    rng = np.random.default_rng(0)
    G = np.concatenate([_views(rng, 40, 0.2, (0.12, 0.10, 0.03)), _views(rng, 40, 0.6, (0.12, 0.10, 0.03))])
    labels = np.repeat(["a", "b"], 40)
    groups = np.tile(np.repeat(["g1", "g2"], 20), 2)
    rec = Recognizer(fusion="global", global_descriptor="shape", unknown_threshold="auto", random_state=0)
    return rec.fit_descriptors([np.empty((0, 1344), np.float32)] * len(G), labels, groups=groups,
                               global_descriptors=G), rng


def test_silhouettes_are_the_two_largest_extents_whatever_the_axes_order():
    G = np.zeros((2, GLOBAL_DESCRIPTORS["colour-shape"].length), np.float32)
    start = GLOBAL_DESCRIPTORS["colour-shape"].extents
    G[0, start:start + 3] = (0.02, 0.3, 0.1)  # a veiled view: its longest axis is not its widest
    G[1, start:start + 3] = (0.2, 0.1, 0.01)
    assert np.allclose(GLOBAL_DESCRIPTORS["colour-shape"].silhouette(G), [[0.3, 0.1], [0.2, 0.1]])
    assert GLOBAL_DESCRIPTORS["colour"].silhouette(G[:, :150]) is None  # no extents in a colour histogram


def test_the_margin_keeps_all_but_the_quantile_of_held_out_views():
    smallest = np.array([[0.10, 0.05]])
    sizes = np.array([[0.2, 0.1]] * 18 + [[0.05, 0.05], [0.1, 0.025]])  # 2 of 20 views 2x smaller
    assert fit_size_margin(smallest, sizes, np.zeros(20, int), 0.05) == pytest.approx(2.0)
    # held-out views never short of the training ones: still 1.25 (new views fall a little short of them)
    assert fit_size_margin(smallest, sizes[:18], np.zeros(18, int), 0.05) == MIN_SIZE_MARGIN == 1.25
    assert fit_size_margin(smallest, None, np.zeros(0, int), 0.05) is None
    assert np.allclose(class_smallest(sizes, np.repeat(["x", "y"], 10), ["x", "y", "z"])[:2],
                       [[0.2, 0.1], [0.05, 0.025]]) and np.isnan(class_smallest(sizes, ["x"] * 20, ["x", "y"])[1]).all()


def test_a_view_smaller_than_every_training_view_of_its_class_is_unknown(model):
    rec, rng = model
    assert np.allclose(rec.smallest_view_, [[0.114, 0.095]], atol=0.003) and rec.size_margin_ == MIN_SIZE_MARGIN
    G = np.concatenate([_views(rng, 1, 0.2, (0.12, 0.10, 0.03)),  # an a of its size
                        _views(rng, 1, 0.2, (0.04, 0.03, 0.01)),  # a third of it: a fragment
                        _views(rng, 1, 0.2, (0.4, 0.3, 0.1)),  # larger: not tested (real crops' rims)
                        _views(rng, 1, 0.2, (0.1, 0.083, 0.03))])  # 12 % short of the smallest: within the margin
    proba = rec.proba_from_descriptors([np.empty((0, 1344))] * 4, G)
    assert proba.argmax(axis=1).tolist() == [0, 0, 0, 0] and (proba.max(axis=1) > 0.9).all()
    assert rec.labels_from_proba(proba, 0.5, G).tolist() == ["a", UNKNOWN, "a", "a"]
    said = predictions(rec, proba, min_confidence=0.5, global_descriptors=G)
    assert said[1].label == UNKNOWN and "its silhouette, 3." in said[1].reason
    assert "smaller than the smallest a the model was taught, 11.4 x 9.5 cm" in said[1].reason
    assert said[0].reason is None and said[1].confidence == pytest.approx(proba[1].max())
    # the closed set names it; without its whole view only the posterior is tested
    assert rec.labels_from_proba(proba, 0.0, G).tolist() == ["a"] * 4
    assert rec.labels_from_proba(proba, 0.5).tolist() == ["a"] * 4
    labels, why = decide(rec, proba, 0.99, G)  # the fragment is below the threshold too: that is said first
    assert labels[1] == UNKNOWN and "below the model's open-set threshold, 0.990" in why[1]
    assert silhouettes(Recognizer(fusion="local"), G) is None


def test_the_size_test_is_saved_with_the_model_and_checked_on_load(model, tmp_path):
    rec, rng = model
    rec.save(tmp_path / "m")
    back = Recognizer.load(tmp_path / "m")
    assert np.allclose(back.smallest_view_, rec.smallest_view_) and back.size_margin_ == rec.size_margin_
    G = _views(rng, 1, 0.6, (0.03, 0.02, 0.01))
    assert back.labels_from_proba(back.proba_from_descriptors([np.empty((0, 1344))], G), None, G).tolist() == [UNKNOWN]
    _edits_are_refused(tmp_path / "m", [("size_margin", 0.5, "size_margin"), ("smallest_view", [[0.1, 0.1]], "2 classes"),
                                        ("smallest_view", [[0.1, "a"], [0.1, 0.1]], "smallest_view"),
                                        ("smallest_view", None, "size_margin without smallest_view")])


def _edits_are_refused(model_folder, edits):
    """Each (key, value, message) edit of a copy of the model's recognizer.json, its checksum made
    anew (an edit the checksum cannot catch), is refused on load with the message."""
    for key, value, says in edits:
        folder = model_folder.parent / f"{key}{value}"
        shutil.copytree(model_folder, folder)
        config = json.loads((folder / "recognizer.json").read_text())
        config[key] = value
        config["sha256"] = _config_checksum(config)
        (folder / "recognizer.json").write_text(json.dumps(config))
        with pytest.raises(PipelineFormatError, match=says):
            Recognizer.load(folder)


def test_a_view_whose_proportions_no_training_view_of_its_class_has_is_unknown(model, tmp_path):
    """The training views of both classes are 1.2:1 (5 % jitter); where the view's silhouette
    without shadow points is given, one 3:1 (a cable, an arm's piece) is unknown, one 1.25:1 kept.
    Saved with the model; without the silhouettes (a store's views) the test does not apply."""
    rec, rng = model
    assert np.allclose(rec.aspect_range_, [[1.1, 1.32]], atol=0.05) and rec.aspect_margin_ == MIN_SIZE_MARGIN
    G = _views(rng, 3, 0.2, (0.12, 0.10, 0.03))
    proba = rec.proba_from_descriptors([np.empty((0, 1344))] * 3, G)
    S = np.array([[0.12, 0.10], [0.30, 0.10], [0.125, 0.10]])
    assert rec.labels_from_proba(proba, 0.5, G, S).tolist() == ["a", UNKNOWN, "a"]
    labels, why = decide(rec, proba, 0.5, G, S)
    assert why[1].startswith("its proportions, 30.0 x 10.0 cm (3.00:1), are outside those of the a the model was taught")
    assert rec.labels_from_proba(proba, 0.5, G).tolist() == ["a"] * 3  # no silhouettes: not tested
    assert rec.labels_from_proba(proba, 0.0, G, S).tolist() == ["a"] * 3  # the closed set
    rec.save(tmp_path / "m")
    back = Recognizer.load(tmp_path / "m")
    assert np.allclose(back.aspect_range_, rec.aspect_range_) and back.aspect_margin_ == rec.aspect_margin_
    assert back.labels_from_proba(proba, 0.5, G, S).tolist() == ["a", UNKNOWN, "a"]
    _edits_are_refused(tmp_path / "m", [("aspect_margin", 0.9, "aspect_margin"), ("aspect_range", [[1.0, 1.2]], "2 classes"),
                                        ("aspect_range", [[1.0, "wide"], [1.0, 1.2]], "aspect_range"),
                                        ("aspect_range", None, "aspect_margin without aspect_range")])


def test_the_silhouette_without_shadow_points_of_a_real_veiled_apple_is_the_apple_s():
    """The real Washington crop of tests/data/washington-apples: 16.5 cm long as read (the veil
    behind its rim), about 7 x 6 cm without its shadow points (apples are 6-9 cm across)."""
    from conftest import DATA
    from dbn3d.datasets.washington import load_view, scan
    from dbn3d.features.whole import veil_free_silhouette

    (view,) = scan(DATA / "washington-apples", kinds=("crop",))
    a, b = veil_free_silhouette(load_view(view))
    assert 0.055 < b <= a < 0.08 and a / b < 1.3, (a, b)
    assert np.isnan(veil_free_silhouette(load_view(view).select([0, 1]))).all()
