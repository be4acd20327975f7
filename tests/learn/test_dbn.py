"""The DBN classifier: its estimator contract, fine-tuning, save / load and the checks of its file,
and accuracy on real data (scikit-learn's handwritten digits) beside the usual baselines."""

import json

import numpy as np
import pytest
from sklearn.base import clone
from sklearn.datasets import load_digits
from sklearn.model_selection import GridSearchCV, train_test_split
from sklearn.pipeline import Pipeline
from sklearn.preprocessing import FunctionTransformer

from conftest import classifier_file
from dbn3d import RBM, DBNClassifier, ModelFormatError


def test_up_down_fine_tuning_learns_a_toy_problem():
    rng = np.random.default_rng(0)
    prototypes = (rng.random((3, 20)) > 0.5).astype(np.float32)
    y = rng.integers(0, 3, 600)
    X = np.abs(prototypes[y] - (rng.random((600, 20)) < 0.1))  # 10% of the bits flipped
    clf = DBNClassifier((32, 32), visible="bernoulli", fine_tune="up-down", epochs=30, pretrain_epochs=20,
                        batch_size=32, random_state=0).fit(X[:400], y[:400])
    assert clf.score(X[400:], y[400:]) >= 0.9
    assert clf.history_[-1]["train_error"] <= clf.history_[0]["train_error"]


@pytest.fixture(scope="module")
def digits():
    X, y = load_digits(return_X_y=True)
    # scaled to [0, 1], as nolearn's users scaled their inputs (SHOT values already are)
    return train_test_split(X / 16.0, y, test_size=0.25, stratify=y, random_state=0)


@pytest.mark.slow
def test_paper_and_nolearn_presets_reach_97_percent_on_digits_beside_baselines(digits, record_property):
    from sklearn.linear_model import LogisticRegression
    from sklearn.neural_network import BernoulliRBM, MLPClassifier

    Xtr, Xte, ytr, yte = digits
    scores = {
        "DBNClassifier.paper()": DBNClassifier.paper(verbose=0, random_state=0).fit(Xtr, ytr).score(Xte, yte),
        "DBNClassifier.nolearn()": DBNClassifier.nolearn(verbose=0, random_state=0).fit(Xtr, ytr).score(Xte, yte),
        "MLPClassifier((600, 600))": MLPClassifier((600, 600), random_state=0, max_iter=300, tol=1e-3, n_iter_no_change=5).fit(Xtr, ytr).score(Xte, yte),
        "BernoulliRBM + LogisticRegression": Pipeline([
            ("rbm", BernoulliRBM(n_components=256, learning_rate=0.05, n_iter=30, random_state=0)),
            ("lr", LogisticRegression(max_iter=2000))]).fit(Xtr, ytr).score(Xte, yte),
    }
    print("\ndigits test accuracy: " + json.dumps(scores))
    record_property("digits_accuracy", json.dumps(scores))
    assert scores["DBNClassifier.paper()"] >= 0.97
    assert scores["DBNClassifier.nolearn()"] >= 0.97
    assert min(scores.values()) > 0.9  # the baselines were trained properly too


def test_save_load_round_trip_is_bit_exact(tmp_path, digits):
    Xtr, Xte, ytr, _ = digits
    labels = np.array(["zero", "one", "two", "three", "four", "five", "six", "seven", "eight", "nine"])
    clf = DBNClassifier((32,), epochs=3, pretrain_epochs=2, random_state=0).fit(Xtr, labels[ytr])
    path = tmp_path / "model.safetensors"
    clf.save(path)
    back = DBNClassifier.load(path)
    np.testing.assert_array_equal(back.predict_proba(Xte), clf.predict_proba(Xte))
    np.testing.assert_array_equal(back.classes_, clf.classes_)
    assert back.get_params() == clf.get_params()
    ud = DBNClassifier((16, 16), visible="bernoulli", fine_tune="up-down", epochs=2, pretrain_epochs=2,
                       random_state=0).fit(Xtr, ytr)
    ud.save(tmp_path / "ud.safetensors")
    np.testing.assert_array_equal(DBNClassifier.load(tmp_path / "ud.safetensors").predict_proba(Xte),
                                  ud.predict_proba(Xte))


def test_tampered_truncated_or_foreign_model_files_raise(tmp_path, digits):
    Xtr, _, ytr, _ = digits
    path = tmp_path / "m.safetensors"
    DBNClassifier((8,), epochs=1, pretrain_epochs=0, random_state=0).fit(Xtr, ytr).save(path)
    raw = bytearray(path.read_bytes())
    tampered = tmp_path / "tampered.safetensors"
    raw[-5] ^= 0xFF
    tampered.write_bytes(bytes(raw))
    with pytest.raises(ModelFormatError, match="checksum"):
        DBNClassifier.load(tampered)
    truncated = tmp_path / "truncated.safetensors"
    truncated.write_bytes(path.read_bytes()[:100])
    with pytest.raises(ModelFormatError, match="not a readable model"):
        DBNClassifier.load(truncated)
    with pytest.raises(ModelFormatError, match="no such model"):
        DBNClassifier.load(tmp_path / "absent.safetensors")
    pickle_like = tmp_path / "evil.safetensors"
    pickle_like.write_bytes(b"\x80\x04\x95" + b"\x00" * 64)
    with pytest.raises(ModelFormatError):
        DBNClassifier.load(pickle_like)


def test_fit_streams_from_a_memmap_with_the_same_result(tmp_path, digits):
    Xtr, Xte, ytr, _ = digits
    mm = np.lib.format.open_memmap(tmp_path / "X.npy", mode="w+", dtype=np.float32, shape=Xtr.shape)
    mm[:] = Xtr
    mm.flush()
    mm = np.load(tmp_path / "X.npy", mmap_mode="r")
    params = dict(hidden_layer_sizes=(32,), epochs=3, pretrain_epochs=2, random_state=0)
    from_array = DBNClassifier(**params).fit(Xtr.astype(np.float32), ytr)
    from_memmap = DBNClassifier(**params).fit(mm, ytr)
    np.testing.assert_allclose(from_memmap.predict_proba(Xte), from_array.predict_proba(Xte), atol=1e-6)


def test_partial_fit_learns_incrementally_and_rejects_unseen_labels(digits):
    Xtr, Xte, ytr, yte = digits
    clf = DBNClassifier((64,), learning_rate=0.3, learning_rate_decay=1.0, random_state=0)
    for start in range(0, len(Xtr), 300):
        clf.partial_fit(Xtr[start:start + 300], ytr[start:start + 300], classes=np.arange(10))
    first = clf.score(Xte, yte)
    for _ in range(5):
        clf.partial_fit(Xtr, ytr)
    assert clf.score(Xte, yte) >= first and clf.score(Xte, yte) > 0.85
    with pytest.raises(ValueError, match="labels not in classes_"):
        clf.partial_fit(Xtr[:5], np.full(5, 42))
    with pytest.raises(ValueError, match="classes must be passed"):
        DBNClassifier((4,)).partial_fit(Xtr[:5], ytr[:5])


def test_a_loaded_model_predicts_without_an_optimizer_and_still_trains_on(digits, tmp_path):
    """Loading and predicting build no SGD (torch's optimizer imports torch._dynamo: seconds in
    every process that only predicts); partial_fit after a load still trains."""
    from dbn3d.learn.persist import load_classifier, save_classifier

    Xtr, Xte, ytr, yte = digits
    fitted = DBNClassifier((32,), epochs=3, pretrain_epochs=1, random_state=0).fit(Xtr, ytr)
    info = save_classifier(fitted, tmp_path)
    loaded = load_classifier(tmp_path, info["format"], info.get("file"))
    np.testing.assert_allclose(loaded.predict_proba(Xte), fitted.predict_proba(Xte), atol=1e-6)
    assert loaded._optimizer is None
    before = loaded.coefs_[0].copy()
    loaded.partial_fit(Xtr, ytr)
    assert loaded._optimizer is not None and not np.allclose(loaded.coefs_[0], before)


@pytest.mark.parametrize("X, y, message", [
    (np.full((10, 3), np.nan), np.arange(10) % 2, "NaN"),
    (np.full((10, 3), np.inf), np.arange(10) % 2, "infinity"),
    (np.zeros((10, 3)), np.zeros(10), "at least 2 classes"),
    (np.zeros((10,)), np.arange(10) % 2, "2D array"),
    (np.zeros((0, 3)), np.zeros(0), "0 sample"),
    (np.zeros((10, 3)), np.arange(9) % 2, "inconsistent numbers of samples"),
])
def test_bad_input_raises_value_error(X, y, message):
    with pytest.raises(ValueError, match=message):
        DBNClassifier((4,), epochs=1, pretrain_epochs=0).fit(X, y)


def test_wrong_feature_count_at_predict_raises(digits):
    Xtr, _, ytr, _ = digits
    clf = DBNClassifier((4,), epochs=1, pretrain_epochs=0).fit(Xtr, ytr)
    with pytest.raises(ValueError, match="features"):
        clf.predict(Xtr[:, :10])


def test_verbose_prints_one_line_per_epoch_and_silent_prints_nothing(digits, capsys):
    Xtr, _, ytr, _ = digits
    DBNClassifier((8,), epochs=3, pretrain_epochs=0, verbose=1, random_state=0).fit(Xtr, ytr)
    lines = [ln for ln in capsys.readouterr().out.splitlines() if ln.startswith("Epoch ")]  # stdout, as nolearn
    assert len(lines) == 3 and "loss" in lines[0] and "err" in lines[0] and "lr" in lines[0]
    DBNClassifier((8,), epochs=3, pretrain_epochs=1, verbose=0, random_state=0).fit(Xtr, ytr)
    captured = capsys.readouterr()
    assert captured.out == "" and captured.err == ""


def test_seeded_fits_are_reproducible_on_cpu(digits):
    Xtr, Xte, ytr, _ = digits
    a = DBNClassifier((16,), epochs=2, pretrain_epochs=2, random_state=7, device="cpu").fit(Xtr, ytr)
    b = DBNClassifier((16,), epochs=2, pretrain_epochs=2, random_state=7, device="cpu").fit(Xtr, ytr)
    np.testing.assert_array_equal(a.predict_proba(Xte), b.predict_proba(Xte))



@pytest.mark.parametrize("columns, same_as", [(1344, 0.2), (352, 0.0)])
def test_auto_input_dropout_drops_a_fifth_of_cshot_sized_inputs_only(columns, same_as):
    """The default's input dropout: 0.2 on CSHOT's 1,344 columns, none on SHOT's 352."""
    rng = np.random.default_rng(0)
    X = rng.normal(size=(60, columns)).astype(np.float32)
    y = np.repeat([0, 1, 2], 20)
    X[:, :8] += y[:, None]

    def fit(input_dropout):
        return DBNClassifier.regularized(hidden_layer_sizes=(8,), epochs=3, pretrain_epochs=1, random_state=3,
                                         device="cpu", input_dropout=input_dropout).fit(X, y).predict_proba(X)

    auto = fit("auto")
    np.testing.assert_array_equal(auto, fit(same_as))
    assert not np.array_equal(auto, fit(0.2 - same_as))  # the other rate gives another network
    assert DBNClassifier.regularized().input_dropout == "auto"
    with pytest.raises(ValueError, match="input_dropout must be"):
        DBNClassifier(input_dropout="always").fit(X, y)

def test_works_in_pipeline_grid_search_and_clone(digits):
    Xtr, Xte, ytr, yte = digits
    pipe = Pipeline([("scale", FunctionTransformer()), ("dbn", DBNClassifier((32,), epochs=15, pretrain_epochs=1,
                                                                           random_state=0))])
    search = GridSearchCV(pipe, {"dbn__learning_rate": [0.1, 0.3]}, cv=2).fit(Xtr[:400], ytr[:400])
    assert search.best_estimator_.score(Xte, yte) > 0.5
    cloned = clone(DBNClassifier.paper())
    assert cloned.get_params() == DBNClassifier.paper().get_params() and not hasattr(cloned, "classes_")


# checks that do not apply, with the reason
EXPECTED_FAILED_CHECKS = {
    "check_sample_weight_equivalence_on_dense_data": "no sample_weight support",
}


def _check_estimator_failures(model, *, once=()) -> list:
    """The failed checks of scikit-learn's ``check_estimator`` suite (its own generator of them, the
    expected failures skipped). A check named in ``once`` runs its first variant only (the input
    variants of ``check_classifiers_train``, read-only memory maps and float32, go through the same
    input validation for every preset)."""
    from sklearn.utils._testing import SkipTest
    from sklearn.utils.estimator_checks import estimator_checks_generator

    failed, seen = [], set()
    for estimator, check in estimator_checks_generator(model, expected_failed_checks=EXPECTED_FAILED_CHECKS,
                                                       mark="skip"):
        name = getattr(check, "func", check).__name__
        if name in once and name in seen:
            continue
        seen.add(name)
        try:
            check(estimator)
        except SkipTest:
            continue
        except Exception as exc:  # noqa: BLE001 - every failure is reported with its check's name
            failed.append((name, str(exc)[:200]))
    return failed


@pytest.mark.slow
@pytest.mark.parametrize("preset", ["DBNClassifier()", "nolearn()", "paper()"])
def test_passes_scikit_learn_check_estimator(preset):
    """scikit-learn's own estimator checks at full size (two layers of 600) on the estimator's
    defaults (the Recognizer's default, ``regularized()``), ``nolearn()`` and ``paper()``, among
    them check_classifiers_train: 3 overlapping Gaussian blobs in 2 dimensions (300 points), which
    a pre-trained stack whose RBMs start from 0.01-scale weights could not fit (the hidden units
    near 0.5 for every input), nor the paper's schedule (its rate decays by 0.9 an epoch) with 64
    points a minibatch: 5 updates an epoch. Its input variants (read-only memory maps, float32) go
    through the same input validation for every preset: the default's checks run them all."""
    make = {"DBNClassifier()": DBNClassifier, "nolearn()": DBNClassifier.nolearn, "paper()": DBNClassifier.paper}
    model = make[preset](random_state=0, device="cpu", verbose=0)
    assert _check_estimator_failures(model, once={"check_classifiers_train"} if preset != "DBNClassifier()" else ()) == []


# ------------------------------------------------------------------ regularised preset
def _grouped(digits):
    """Digits with a group per row: four 'videos' of each class, as a protocol's groups."""
    Xtr, Xte, ytr, yte = digits
    groups = np.array([f"v{i % 4}" for i in range(len(ytr))])
    return Xtr, Xte, ytr, yte, groups


def test_early_stopping_holds_out_one_whole_group_of_each_class(digits):
    Xtr, _, ytr, _, groups = _grouped(digits)
    clf = DBNClassifier.regularized(hidden_layer_sizes=(32,), pretrain_epochs=1, epochs=4, early_stopping=True,
                                    n_iter_no_change=2, random_state=0).fit(Xtr, ytr, groups=groups)
    held = np.zeros(len(ytr), bool)
    held[clf.validation_rows_] = True
    for c in np.unique(ytr):
        rows = ytr == c
        names = np.unique(groups[rows & held])
        assert len(names) == 1  # one group of each class...
        assert held[rows & (groups == names[0])].all()  # ...held out whole
        assert not held[rows & (groups != names[0])].any()
    assert 1 <= clf.best_epoch_ <= 4
    assert all("validation_error" in r for r in clf.history_[:clf.best_epoch_])
    # refit: the kept epochs are run again on all rows
    assert len(clf.history_) >= clf.best_epoch_ * 2 - 1


def test_regularized_fit_is_deterministic_for_a_seed(digits):
    Xtr, Xte, ytr, _, groups = _grouped(digits)
    kw = dict(hidden_layer_sizes=(32,), pretrain_epochs=2, epochs=5, early_stopping=True, n_iter_no_change=2,
              random_state=3, device="cpu")
    a = DBNClassifier.regularized(dropout=0.3, input_dropout=0.1, **kw).fit(Xtr, ytr, groups=groups)
    b = DBNClassifier.regularized(dropout=0.3, input_dropout=0.1, **kw).fit(Xtr, ytr, groups=groups)
    np.testing.assert_array_equal(a.predict_proba(Xte), b.predict_proba(Xte))
    assert a.best_epoch_ == b.best_epoch_
    c = DBNClassifier.regularized(dropout=0.3, input_dropout=0.1, **{**kw, "random_state": 4}).fit(Xtr, ytr,
                                                                                                     groups=groups)
    assert not np.array_equal(a.predict_proba(Xte), c.predict_proba(Xte))


def test_label_smoothing_trains_the_wrong_classes_toward_eps_over_k(digits):
    """``dbn-smoothed`` (the registry's regularized() with label smoothing 0.05): cross-entropy against
    targets of 1 - eps + eps/K and eps/K (Szegedy et al. 2016) keeps every wrong class near
    eps/K = 0.005, so no keypoint's posterior sits at 1e-5 or below, the veto of the product rule;
    the plain fit pushes them there. Both stay accurate."""
    from dbn3d.learn.models import make_model

    Xtr, Xte, ytr, yte = digits
    kw = dict(hidden_layer_sizes=(64,), pretrain_epochs=2, epochs=20, device="cpu")
    plain = DBNClassifier.regularized(random_state=0, **kw).fit(Xtr, ytr)
    smooth = make_model("dbn-smoothed", seed=0).set_params(**kw).fit(Xtr, ytr)
    assert smooth.label_smoothing == 0.05 and plain.label_smoothing == 0.0
    wrong = ~np.eye(10, dtype=bool)[ytr]
    assert 0.001 < np.median(smooth.predict_proba(Xtr)[wrong]) < 0.01
    assert np.median(plain.predict_proba(Xtr)[wrong]) < 0.0005
    assert smooth.predict_proba(Xte).min() > 100 * plain.predict_proba(Xte).min()
    assert smooth.score(Xte, yte) > 0.95 and plain.score(Xte, yte) > 0.95


def test_a_sparsity_target_holds_the_hidden_units_mean_activation_near_it(digits):
    """Lee et al. 2008 / Hinton 2010 (section 11): with a target p, every hidden unit's mean
    activation over the data ends near p (the digits' free units sit near 0.5), and the DBN
    passes the target to each RBM it pre-trains; 0 is no penalty (the same fit as before)."""
    Xtr, _, ytr, _ = digits
    X01 = (Xtr - Xtr.min(0)) / np.maximum(np.ptp(Xtr, axis=0), 1e-8)
    free = RBM(32, epochs=10, learning_rate=0.05, random_state=0).fit(X01)
    sparse = RBM(32, epochs=10, learning_rate=0.05, sparsity_target=0.05, sparsity_cost=1.0, random_state=0).fit(X01)
    assert free.transform(X01).mean() > 0.3
    per_unit = sparse.transform(X01).mean(axis=0)
    assert abs(per_unit.mean() - 0.05) < 0.02 and per_unit.max() < 0.25
    off = RBM(32, epochs=2, random_state=0, sparsity_target=0.0).fit(X01)
    np.testing.assert_array_equal(off.components_, RBM(32, epochs=2, random_state=0).fit(X01).components_)
    kw = dict(hidden_layer_sizes=(32,), pretrain_epochs=3, epochs=1, device="cpu", random_state=0)
    a = DBNClassifier.regularized(**kw).fit(Xtr, ytr)
    b = DBNClassifier.regularized(sparsity_target=0.05, sparsity_cost=1.0, **kw).fit(Xtr, ytr)
    assert not np.array_equal(a.predict_proba(Xtr), b.predict_proba(Xtr))
    for bad in (dict(sparsity_target=1.0), dict(sparsity_target=-0.1), dict(sparsity_cost=-1.0)):
        with pytest.raises(ValueError, match="sparsity"):
            RBM(4, **bad).fit(X01[:10])
        with pytest.raises(ValueError, match="sparsity"):
            DBNClassifier(**bad).fit(Xtr[:20], ytr[:20])


def test_dropout_is_off_at_prediction_and_rejects_bad_rates(digits):
    Xtr, Xte, ytr, _ = digits
    clf = DBNClassifier((16,), epochs=2, pretrain_epochs=0, dropout=0.5, input_dropout=0.5, random_state=0).fit(Xtr, ytr)
    np.testing.assert_array_equal(clf.predict_proba(Xte), clf.predict_proba(Xte))
    with pytest.raises(ValueError, match="dropout"):
        DBNClassifier(dropout=1.0).fit(Xtr, ytr)
    with pytest.raises(ValueError, match="n_iter_no_change"):
        DBNClassifier(early_stopping=True, n_iter_no_change=0).fit(Xtr, ytr)


def test_early_stopping_without_groups_holds_out_a_stratified_fraction(digits):
    Xtr, _, ytr, _ = digits
    clf = DBNClassifier((16,), epochs=3, pretrain_epochs=0, early_stopping=True, validation_fraction=0.25,
                        refit=False, random_state=0).fit(Xtr, ytr)
    held = ytr[clf.validation_rows_]
    for c in np.unique(ytr):
        assert abs(np.sum(held == c) - 0.25 * np.sum(ytr == c)) <= 1
    assert len(clf.history_) <= 3


def test_regularized_preset_saves_and_loads(tmp_path, digits):
    Xtr, Xte, ytr, _, groups = _grouped(digits)
    clf = DBNClassifier.regularized(hidden_layer_sizes=(16,), pretrain_epochs=1, epochs=2, random_state=0)
    clf.fit(Xtr, ytr, groups=groups)
    clf.save(tmp_path / "m.safetensors")
    back = DBNClassifier.load(tmp_path / "m.safetensors")
    assert back.get_params() == clf.get_params()
    np.testing.assert_array_equal(back.predict_proba(Xte), clf.predict_proba(Xte))



def test_signed_sqrt_is_the_same_fit_on_rooted_inputs(digits):
    """``signed_sqrt=True`` is exactly a DBN fitted on sign(x) sqrt(|x|), computed here by numpy:
    the scaling, pre-training, fine-tuning and prediction all see the rooted values (negative
    inputs keep their sign)."""
    Xtr, Xte, ytr, _ = digits
    Xtr, Xte = Xtr - 4.0, Xte - 4.0  # digits are 0..16: some inputs negative
    root = lambda a: np.sign(a) * np.sqrt(np.abs(a))  # noqa: E731
    kw = dict(hidden_layer_sizes=(24,), pretrain_epochs=1, epochs=3, random_state=0, device="cpu")
    a = DBNClassifier.regularized(signed_sqrt=True, **kw).fit(Xtr, ytr)
    b = DBNClassifier.regularized(signed_sqrt=False, **kw).fit(root(Xtr), ytr)
    np.testing.assert_allclose(a.input_offset_, b.input_offset_, rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(a.predict_proba(Xte), b.predict_proba(root(Xte)), rtol=1e-4, atol=1e-5)
    assert not DBNClassifier.regularized().signed_sqrt and not DBNClassifier.paper().signed_sqrt
    assert not DBNClassifier.nolearn().signed_sqrt


def test_metadata_edits_are_caught_by_the_checksum(tmp_path, digits):
    """Class names and parameters live in the safetensors metadata: editing them is refused
    (format 2), as editing recognizer.json or swapping the weights file of a Recognizer is."""
    from safetensors import safe_open
    from safetensors.numpy import save_file

    Xtr, _, ytr, _ = digits
    labels = np.array([f"c{i}" for i in range(10)])
    clf = DBNClassifier((8,), epochs=1, pretrain_epochs=0, random_state=0).fit(Xtr, labels[ytr])
    path = tmp_path / "m.safetensors"
    clf.save(path)
    with safe_open(str(path), framework="numpy") as fh:
        meta, tensors = dict(fh.metadata()), {k: fh.get_tensor(k) for k in fh.keys()}
    assert meta["format_version"] == "2"
    for key, value in [("classes", json.dumps(["HACKED"] + [f"c{i}" for i in range(1, 10)])),
                       ("params", meta["params"].replace('"epochs": 1', '"epochs": 7')),
                       ("n_layers", "1")]:
        save_file(tensors, str(tmp_path / "t.safetensors"), metadata={**meta, key: value})
        with pytest.raises(ModelFormatError, match="checksum"):
            DBNClassifier.load(tmp_path / "t.safetensors")
    from dbn3d.pipeline import PipelineFormatError, Recognizer

    rec = Recognizer(classifier=clf, fusion="local").fit_descriptors([Xtr[i:i + 3] for i in range(0, 60, 3)],
                                                                      labels[ytr[0:60:3]])
    rec.save(tmp_path / "r")
    cfg = json.loads((tmp_path / "r" / "recognizer.json").read_text())
    cfg["params"]["support_radius"] = 0.5
    (tmp_path / "r" / "recognizer.json").write_text(json.dumps(cfg))
    with pytest.raises(PipelineFormatError, match="checksum"):
        Recognizer.load(tmp_path / "r")
    rec.save(tmp_path / "r")
    other = tmp_path / "o"
    Recognizer(classifier=clf, fusion="local", random_state=1).fit_descriptors(
        [Xtr[i:i + 3] for i in range(60, 120, 3)], labels[ytr[60:120:3]]).save(other)
    classifier_file(tmp_path / "r").write_bytes(classifier_file(other).read_bytes())
    with pytest.raises(PipelineFormatError, match="not the file this model was saved with"):
        Recognizer.load(tmp_path / "r")
    (tmp_path / "r" / "recognizer.json").write_text("[1, 2]")
    with pytest.raises(PipelineFormatError, match="not a dbn3d recognizer"):
        Recognizer.load(tmp_path / "r")


@pytest.mark.parametrize("stage, params, message", [
    ("pre-training", {"pretrain_epochs": 2, "pretrain_learning_rate": 50.0, "epochs": 1}, "pre-training layer 1/1"),
    ("fine-tuning", {"pretrain_epochs": 0, "learning_rate": 1e30, "momentum": 0.0, "epochs": 3}, "fine-tuning"),
])
def test_a_diverging_fit_raises_instead_of_returning_a_nan_model(digits, stage, params, message):
    # a learning rate far too high makes the weights overflow to inf / NaN; the fit must say so (the stage, the
    # rate, what to lower) rather than return a model whose every probability is NaN (every view "unknown")
    from dbn3d.errors import Dbn3dError
    from dbn3d.learn import TrainingDivergedError

    Xtr, _, ytr, _ = digits
    X = Xtr * 1e3  # large inputs make a Gaussian RBM's step overflow at once
    with pytest.raises(TrainingDivergedError, match=f"diverged in {message}.*use a lower") as err:
        DBNClassifier((16,), visible="gaussian", standardize=False, random_state=0, device="cpu", **params).fit(X, ytr)
    assert isinstance(err.value, Dbn3dError) and isinstance(err.value, ValueError)


def test_auto_pretraining_rate_keeps_a_wide_gaussian_layer_finite():
    # heavy-tailed histogram-like inputs (as SHOT bins are): a first layer of 1200 Gaussian-visible units
    # overflows at the 600-unit rate 0.01; "auto" (the regularized() preset's) scales it by 600 / 1200
    from dbn3d.learn import TrainingDivergedError

    rng = np.random.default_rng(0)
    X = np.abs(rng.standard_t(2, (2000, 352))).astype(np.float32)
    y = np.arange(len(X)) % 3
    kw = dict(hidden_layer_sizes=(1200,), epochs=1, pretrain_epochs=2, random_state=0, device="cpu")
    with pytest.raises(TrainingDivergedError):
        DBNClassifier.regularized(pretrain_learning_rate=0.01, **kw).fit(X, y)
    clf = DBNClassifier.regularized(**kw).fit(X, y)
    assert clf._pretrain_lr() == pytest.approx(0.005)
    assert DBNClassifier.regularized()._pretrain_lr() == 0.01  # the preset's 600 units: the rate it was measured at
    assert np.isfinite([h["reconstruction_error"] for h in clf.pretrain_history_]).all()
    assert np.isfinite(clf.predict_proba(X[:5])).all()


def test_a_network_too_large_for_the_memory_is_refused_before_any_work(monkeypatch):
    """``--hidden 100000 100000`` trained 80 s, then died allocating 40 GB: the weights and their
    training state are counted against the available memory first."""
    from dbn3d.errors import ModelTooLargeError
    from dbn3d.learn import _torch

    _torch.check_memory(1344, (600, 600), 10, available=2**30)  # 1.2 M weights: 19 MB to train
    with pytest.raises(ModelTooLargeError, match=r"hidden layers \(100000, 100000\) on 1344 inputs hold "
                                                 r"10,135,400,000 weights: about 151.0 GiB to train, and 24.0 GiB are available"):
        _torch.check_memory(1344, (100000, 100000), 10, available=24 * 2**30)
    monkeypatch.setattr(_torch, "available_memory", lambda: 2**20)  # 1 MiB: a 600-600 network does not fit
    X = np.random.default_rng(0).random((20, 1344)).astype(np.float32)
    clf = DBNClassifier((600, 600), epochs=1, pretrain_epochs=1)
    with pytest.raises(ModelTooLargeError, match="GiB are available; use narrower layers"):
        clf.fit(X, np.arange(20) % 2)
    assert not hasattr(clf, "history_")  # nothing was trained
