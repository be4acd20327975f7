"""Saved models edited by hand or by an adversary, their checksums recomputed: every field is
validated on load, so the answer is one clear ``PipelineFormatError`` / ``ModelFormatError``
naming the file, never a traceback later in ``predict``."""

from __future__ import annotations

import json
import os
import shutil

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from safetensors import safe_open
from safetensors.numpy import save_file

from conftest import WASHINGTON, classifier_file, lock_held_by_another_process
from dbn3d import DBNClassifier, read_cloud
from dbn3d.cli import main
from dbn3d.datasets.synthetic import generate
from dbn3d.datasets.washington import load_view, scan
from dbn3d.errors import Dbn3dError, ModelFormatError
from dbn3d.learn.persist import tensor_digest as _digest
from dbn3d.model_file import _config_checksum, _file_checksum
from dbn3d.pipeline import PipelineFormatError, Recognizer

BOWL = WASHINGTON / "rgbd-dataset_pcd_ascii" / "bowl_2_1_1.pcd"


@pytest.fixture(scope="module")
def saved(tmp_path_factory):
    root = tmp_path_factory.mktemp("mf")
    generate(root / "d", categories=["bowl", "marker"], instances=1, frames=2, seed=3, workers=1, progress=False)
    views = [v for v in scan(root / "d") if v.kind == "pcd"]
    rec = Recognizer(classifier=DBNClassifier((16,), epochs=2, pretrain_epochs=1, random_state=0, verbose=0),
                     random_state=0)
    rec.fit([load_view(v) for v in views], [v.category for v in views], groups=[v.video for v in views])
    rec.save(root / "model")
    return root / "model"


def _copy(saved, tmp_path):
    out = tmp_path / "m"
    shutil.copytree(saved, out)
    return out


def _rewrite_config(folder, edit):
    path = folder / "recognizer.json"
    config = json.loads(path.read_text())
    config = edit(config)
    if isinstance(config, dict):
        config["sha256"] = _config_checksum(config)
    path.write_text(json.dumps(config))


def _rewrite_weights(folder, edit):
    path = classifier_file(folder)
    with safe_open(str(path), framework="numpy") as fh:
        meta, tensors = dict(fh.metadata()), {k: fh.get_tensor(k) for k in fh.keys()}
    edit(meta, tensors)
    meta["sha256"] = _digest(tensors, {k: v for k, v in meta.items() if k != "sha256"})
    save_file(tensors, str(path), metadata=meta)
    _rewrite_config(folder, lambda c: {**c, "classifier_sha256": _file_checksum(path)})


def _params(c, **kw):
    return {**c, "params": {**c["params"], **kw}}


CONFIG_EDITS = {
    "a list": (lambda c: [1, 2], "not a dbn3d recognizer"),
    "no params": (lambda c: {k: v for k, v in c.items() if k != "params"}, "'params' is missing"),
    "params null": (lambda c: {**c, "params": None}, "'params' is missing"),
    "unknown param": (lambda c: _params(c, bogus=1), "unknown parameter bogus"),
    "prior a number": (lambda c: {**c, "descriptor_prior": 5}, "descriptor_prior"),
    "radius a string": (lambda c: _params(c, support_radius="abc"), "params.support_radius"),
    "radius 1e308": (lambda c: _params(c, support_radius=1e308), "params.support_radius"),
    "unknown keypoint parameter": (lambda c: _params(c, keypoint_params={"foo": 1}), "keypoint_params.foo"),
    "negative budget": (lambda c: _params(c, max_descriptors=-3), "params.max_descriptors"),
    "classes renamed": (lambda c: {**c, "classes": ["HACKED", "marker"]}, "classes differ"),
    "fusion weight a string": (lambda c: {**c, "fusion_weight": "a"}, "fusion_weight"),
    "probability floor 0": (lambda c: _params(c, proba_floor=0), "params.proba_floor"),
    "whole-view smoothing 1": (lambda c: _params(c, global_smoothing=1), "params.global_smoothing"),
}


@pytest.mark.parametrize("name", list(CONFIG_EDITS))
def test_edited_recognizer_json_is_refused_on_load(saved, tmp_path, capsys, name):
    edit, message = CONFIG_EDITS[name]
    folder = _copy(saved, tmp_path)
    _rewrite_config(folder, edit)
    with pytest.raises(PipelineFormatError, match=message):
        Recognizer.load(folder)
    assert main(["predict", str(folder), str(BOWL)]) == 2
    err = capsys.readouterr().err
    assert "recognizer.json" in err and "Traceback" not in err


def test_a_deeply_nested_recognizer_json_or_store_meta_is_one_line(saved, store, tmp_path, capsys):
    """JSON nested deeper than the interpreter's stack raised RecursionError with a traceback."""
    import shutil

    nested = "[" * 200_000 + "]" * 200_000
    folder = _copy(saved, tmp_path)
    (folder / "recognizer.json").write_text(nested)
    with pytest.raises(PipelineFormatError, match="recognizer.json: unreadable"):
        Recognizer.load(folder)
    assert main(["predict", str(folder), str(BOWL)]) == 2
    assert "nested too deeply" in capsys.readouterr().err
    copy = tmp_path / "store"
    shutil.copytree(store.folder, copy)
    (copy / "meta.json").write_text(nested)
    assert main(["info", str(copy)]) == 2
    err = capsys.readouterr().err
    assert "meta.json: not readable JSON (nested too deeply)" in err and "Traceback" not in err


def test_a_model_saved_with_a_setting_s_old_name_loads(saved, tmp_path):
    """``preprocess`` is ``voxel_leaf`` now (RENAMED_PARAMS): a file with the old name loads
    with the new one, its value kept, and the model describes clouds with it."""
    folder = _copy(saved, tmp_path)

    def old_name(c):
        params = {k: v for k, v in c["params"].items() if k != "voxel_leaf"}
        return {**c, "params": {**params, "preprocess": 0.004}}

    _rewrite_config(folder, old_name)
    rec = Recognizer.load(folder)
    assert rec.voxel_leaf == 0.004 and "preprocess" not in rec.get_params()
    cloud = read_cloud(BOWL)
    assert rec.describe(cloud).n_points < Recognizer(voxel_leaf=None).describe(cloud).n_points
    assert rec.feature_params().voxel_leaf == 0.004


def test_a_model_saved_before_the_probability_floor_keeps_its_answers(saved, tmp_path):
    """``proba_floor`` is new: a file without it loads with the rule its model was measured with
    (1e-12, whatever the default becomes), so a saved model answers as it did; a saved floor loads
    as saved, and the answers follow it."""
    from dbn3d.settings import LEGACY_PROBA_FLOOR

    folder = _copy(saved, tmp_path)
    assert Recognizer.load(folder).proba_floor == Recognizer().proba_floor
    _rewrite_config(folder, lambda c: _params(c, proba_floor=0.3))
    assert Recognizer.load(folder).proba_floor == 0.3
    _rewrite_config(folder, lambda c: {**c, "params": {k: v for k, v in c["params"].items() if k != "proba_floor"}})
    assert Recognizer.load(folder).proba_floor == LEGACY_PROBA_FLOOR == 1e-12


def test_a_model_saved_before_the_whole_view_smoothing_keeps_its_answers(saved, tmp_path):
    """``global_smoothing`` is new: a file without it loads with the plain product it was
    measured with (0), whatever the default; a saved value loads as saved."""
    from dbn3d.settings import LEGACY_GLOBAL_SMOOTHING

    folder = _copy(saved, tmp_path)
    assert Recognizer.load(folder).global_smoothing == Recognizer().global_smoothing
    _rewrite_config(folder, lambda c: _params(c, global_smoothing=0.3))
    assert Recognizer.load(folder).global_smoothing == 0.3
    _rewrite_config(folder, lambda c: {**c, "params": {k: v for k, v in c["params"].items()
                                                       if k != "global_smoothing"}})
    assert Recognizer.load(folder).global_smoothing == LEGACY_GLOBAL_SMOOTHING == 0.0


def test_a_model_saved_before_its_scene_cascade_answers_scenes_as_it_did(saved, tmp_path):
    """``cascade`` is new: a file without it loads with 0.95, the confidence the scene step used for
    every model before it; a saved value, or None (every object's keypoints), loads as saved; a
    value out of range is refused with its name."""
    from dbn3d.fusion import CASCADE_CONFIDENCE

    folder = _copy(saved, tmp_path)
    _rewrite_config(folder, lambda c: {**c, "params": {k: v for k, v in c["params"].items() if k != "cascade"}})
    assert Recognizer.load(folder).cascade == CASCADE_CONFIDENCE == 0.95
    for value in (0.0, None):
        _rewrite_config(folder, lambda c, v=value: _params(c, cascade=v))
        assert Recognizer.load(folder).cascade == value
    _rewrite_config(folder, lambda c: _params(c, cascade=1.5))
    with pytest.raises(PipelineFormatError, match="params.cascade"):
        Recognizer.load(folder)


def _set_param(meta, **kw):
    params = json.loads(meta["params"])
    params.update(kw)
    meta["params"] = json.dumps(params)


WEIGHT_EDITS = {
    "n_layers '0'": (lambda m, t: m.update(n_layers="0"), "layers"),
    "a weight of another shape": (lambda m, t: t.update({"layer1.weight": t["layer1.weight"][:, :1].copy()}),
                                  "layer 1 has weights"),
    "a NaN bias": (lambda m, t: t["layer0.bias"].__setitem__(0, np.nan), "not finite"),
    "an extra tensor": (lambda m, t: t.update(evil=np.zeros(3, np.float32)), "unexpected tensors"),
    "an unknown activation": (lambda m, t: _set_param(m, activation="tanh"), "activation"),
    "a bad device": (lambda m, t: _set_param(m, device="quantum"), "device"),
    "classes renamed": (lambda m, t: m.update(classes=json.dumps(["HACKED", "marker"])), "classes differ"),
}


@pytest.mark.parametrize("name", list(WEIGHT_EDITS))
def test_edited_weights_file_is_refused_on_load(saved, tmp_path, name):
    edit, message = WEIGHT_EDITS[name]
    folder = _copy(saved, tmp_path)
    _rewrite_weights(folder, edit)
    with pytest.raises((ModelFormatError, PipelineFormatError), match=message):
        Recognizer.load(folder)


def test_a_model_saved_for_a_missing_gpu_loads_on_the_cpu(saved, tmp_path):
    import torch

    if torch.cuda.is_available():
        pytest.skip("this machine has CUDA")
    folder = _copy(saved, tmp_path)
    _rewrite_weights(folder, lambda m, t: _set_param(m, device="cuda:7"))
    with pytest.warns(UserWarning, match="loaded on the CPU"):
        model = Recognizer.load(folder)
    assert model.predict([read_cloud(BOWL)])[0] in ("bowl", "marker")


JSON_VALUES = st.recursive(st.none() | st.booleans() | st.integers(-10**6, 10**6) | st.floats(allow_nan=False)
                           | st.text(max_size=8),
                           lambda inner: st.lists(inner, max_size=3) | st.dictionaries(st.text(max_size=6), inner,
                                                                                       max_size=3), max_leaves=6)


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(data=st.data())
def test_any_edit_of_the_configuration_loads_or_fails_cleanly(saved, tmp_path_factory, data):
    folder = tmp_path_factory.mktemp("fuzz") / "m"
    shutil.copytree(saved, folder)
    config = json.loads((folder / "recognizer.json").read_text())
    keys = sorted(set(config) - {"sha256"}) + [f"params.{k}" for k in sorted(config["params"])]
    key = data.draw(st.sampled_from(keys))
    value = data.draw(JSON_VALUES)

    def edit(c):
        if key.startswith("params."):
            return _params(c, **{key[len("params."):]: value})
        return {**c, key: value}

    _rewrite_config(folder, edit)
    try:
        model = Recognizer.load(folder)
    except (PipelineFormatError, ModelFormatError):
        return
    try:  # what passed validation must work, or fail as a dbn3d error would
        model.predict([read_cloud(BOWL)])
    except (Dbn3dError, ValueError):
        pass


# ------------------------------------------------------------------ any registered model
@pytest.fixture(scope="module")
def store(tmp_path_factory):
    from dbn3d.store import extract

    root = tmp_path_factory.mktemp("anymodel")
    generate(root / "d", categories=["bowl", "marker"], instances=1, frames=2, seed=3, workers=1, progress=False)
    return extract(root / "d", root / "s", progress=False)


@pytest.mark.parametrize("name", ["rbf-svm", "random-forest", "knn", "linear-svm"])
def test_train_any_registered_model_and_predict_without_pickle(store, tmp_path, capsys, name, monkeypatch):
    import pickle

    assert main(["train", str(store.folder), "-o", str(tmp_path / "m"), "--model", name, "--quiet"]) == 0
    assert classifier_file(tmp_path / "m").suffix == ".skops"
    capsys.readouterr()

    def no_pickle(*args, **kwargs):
        raise AssertionError("pickle was used")

    monkeypatch.setattr(pickle, "load", no_pickle)
    monkeypatch.setattr(pickle, "loads", no_pickle)
    assert main(["predict", str(tmp_path / "m"), str(BOWL), "--json"]) == 0
    (result,) = json.loads(capsys.readouterr().out)
    assert result["label"] in ("bowl", "marker")
    model = Recognizer.load(tmp_path / "m")
    assert type(model.classifier_).__name__ in ("ProbaFromDecision", "RandomForestClassifier",
                                                "KNeighborsClassifier")


def test_a_malicious_skops_file_is_refused(store, tmp_path):
    import skops.io as sio

    assert main(["train", str(store.folder), "-o", str(tmp_path / "m"), "--model", "knn", "--quiet"]) == 0
    # a file whose schema asks for an arbitrary callable (os.system) at load time
    skops_file = classifier_file(tmp_path / "m")
    sio.dump({"payload": os.system}, skops_file)
    _rewrite_config(tmp_path / "m", lambda c: {**c, "classifier_sha256": _file_checksum(skops_file)})
    with pytest.raises(Dbn3dError, match="does not trust"):
        Recognizer.load(tmp_path / "m")
    skops_file.write_bytes(b"PK\x03\x04 not a zip")
    _rewrite_config(tmp_path / "m", lambda c: {**c, "classifier_sha256": _file_checksum(skops_file)})
    with pytest.raises(Dbn3dError, match="not a readable skops file"):
        Recognizer.load(tmp_path / "m")


def test_train_global_part_flag_is_what_the_saved_model_reads(store, tmp_path, capsys):
    for flag, part in (("shape", "shape"), ("whole", None)):
        out = tmp_path / flag
        assert main(["train", str(store.folder), "-o", str(out), "--model", "knn", "--global-part", flag,
                     "--quiet"]) == 0
        model = Recognizer.load(out)
        assert model.global_part_ == part
        assert model.global_classifier_.n_features_in_ == (22 if part else 172)
        assert model.local_part is None  # --local-part left out: a baseline reads whole descriptors, as evaluated
    out = tmp_path / "default"  # the default model (the regularized DBN) chooses its keypoint part
    assert main(["train", str(store.folder), "-o", str(out), "--hidden", "8", "--epochs", "1", "--pretrain-epochs", "1",
                 "--quiet"]) == 0
    model = Recognizer.load(out)
    assert model.local_part == "auto" and model.local_part_ in (None, "shot")
    assert main(["info", str(tmp_path / "shape")]) == 0
    assert "(shape part)" in capsys.readouterr().out
    out = tmp_path / "shot"  # the keypoints' CSHOT read as SHOT alone
    assert main(["train", str(store.folder), "-o", str(out), "--model", "knn", "--local-part", "shot", "--quiet"]) == 0
    assert Recognizer.load(out).classifier_.n_features_in_ == 352
    _rewrite_config(tmp_path / "whole", lambda c: {**c, "local_part": "shot"})  # an edit: it reads all 1344
    with pytest.raises(Dbn3dError, match="reads 1344 numbers, the shot part of 'cshot' has 352"):
        Recognizer.load(tmp_path / "whole")


def test_a_part_the_descriptor_does_not_have_is_a_clear_error(store, tmp_path, capsys):
    from dbn3d.store import extract

    shape_only = extract(store.meta["root"], tmp_path / "s", global_descriptor="shape", progress=False, limit=8)
    assert main(["train", str(shape_only.folder), "-o", str(tmp_path / "m"), "--model", "knn", "--global-part",
                 "colour", "--quiet"]) == 2
    assert "--global-part colour: the store's whole-view descriptor is shape; it has no parts" in capsys.readouterr().err
    assert not (tmp_path / "m").exists()  # refused before any output folder is made
    # a failure once train has made its output folder (fused, but the store has no whole-view descriptors):
    # the folder train created is removed with the failure; a folder the user made is left
    no_whole = extract(store.meta["root"], tmp_path / "n", global_descriptor=None, progress=False, limit=8)
    for argv in (["-o", str(tmp_path / "m")], ["-o", str(tmp_path / "kept" / "a" / "b")]):
        (tmp_path / "kept").mkdir(exist_ok=True)
        assert main(["train", str(no_whole.folder), *argv, "--model", "knn", "--fusion", "fused", "--quiet"]) == 2
        assert "needs global descriptors" in capsys.readouterr().err
    assert not (tmp_path / "m").exists()
    assert (tmp_path / "kept").is_dir() and not (tmp_path / "kept" / "a").exists()
    # evaluate finds it before the first fit, not after every local run (the fused ones came last)
    assert main(["evaluate", str(no_whole.folder), "--protocol", "lai-instance", "--models", "knn", "--fusion",
                 "local", "fused", "-o", str(tmp_path / "r"), "--quiet"]) == 2
    assert "needs global descriptors" in capsys.readouterr().err and not (tmp_path / "r").exists()


def test_baseline_flags_for_a_dbn_are_refused(store, tmp_path, capsys):
    assert main(["train", str(store.folder), "-o", str(tmp_path / "m"), "--model", "knn", "--epochs", "3"]) == 2
    assert "--model knn is not one" in capsys.readouterr().err


# ------------------------------------------------------------------ safetensors and store fuzz
@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(data=st.data())
def test_any_edit_of_the_weights_metadata_loads_or_fails_cleanly(saved, tmp_path_factory, data):
    folder = tmp_path_factory.mktemp("fuzzw") / "m"
    shutil.copytree(saved, folder)
    with safe_open(str(classifier_file(folder)), framework="numpy") as fh:
        keys = sorted(k for k in fh.metadata() if k != "sha256")
    key = data.draw(st.sampled_from(keys))
    value = data.draw(st.one_of(JSON_VALUES.map(json.dumps), st.text(max_size=12)))
    _rewrite_weights(folder, lambda m, t: m.update({key: value}))
    try:
        model = Recognizer.load(folder)
    except (PipelineFormatError, ModelFormatError):
        return
    try:
        model.predict([read_cloud(BOWL)])
    except (Dbn3dError, ValueError):
        pass


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(data=st.data())
def test_any_edit_of_a_store_file_loads_or_fails_cleanly(store, tmp_path_factory, data):
    from dbn3d.store import FeatureStore

    folder = tmp_path_factory.mktemp("fuzzs") / "s"
    shutil.copytree(store.folder, folder)
    target = data.draw(st.sampled_from(["meta.json", "views.csv", "descriptors.npy", "global.npy"]))
    raw = bytearray((folder / target).read_bytes())
    how = data.draw(st.sampled_from(["truncate", "flip", "json-field"]))
    if how == "truncate":
        raw = raw[: data.draw(st.integers(0, len(raw)))]
    elif how == "flip":
        at = data.draw(st.integers(0, len(raw) - 1))
        raw[at] = data.draw(st.integers(0, 255))
    elif target == "meta.json":
        meta = json.loads(raw)
        key = data.draw(st.sampled_from(sorted(meta) + [f"features.{k}" for k in sorted(meta["features"])]))
        value = data.draw(JSON_VALUES)
        if key.startswith("features."):
            meta["features"][key[len("features."):]] = value
        else:
            meta[key] = value
        raw = bytearray(json.dumps(meta).encode())
    (folder / target).write_bytes(bytes(raw))
    try:
        s = FeatureStore(folder)
    except (PipelineFormatError, Dbn3dError):
        return
    for i in range(len(s)):  # what loaded must be usable
        s.per_view([i])


def test_train_with_an_unknown_threshold_saves_it_and_predict_answers_unknown_below_it(store, tmp_path, capsys):
    out = tmp_path / "m"
    assert main(["train", str(store.folder), "-o", str(out), "--model", "random-forest", "--unknown-threshold", "0.9",
                 "--quiet"]) == 0
    assert json.loads((out / "recognizer.json").read_text())["unknown_threshold"] == 0.9
    capsys.readouterr()
    assert main(["predict", str(out), str(BOWL), "--json"]) == 0
    (result,) = json.loads(capsys.readouterr().out)
    assert (result["label"] == "unknown") == (result["confidence"] < 0.9)
    assert result["top3"][0][0] in ("bowl", "marker")  # the ranking is still reported
    assert main(["predict", str(out), str(BOWL), "--json", "--min-confidence", "0"]) == 0  # overrides the model's
    assert json.loads(capsys.readouterr().out)[0]["label"] in ("bowl", "marker")
    calibrated = json.loads((out / "recognizer.json").read_text())["calibrated_threshold"]
    assert 0 < calibrated <= 1
    assert main(["predict", str(out), str(BOWL), "--json", "--min-confidence", "auto"]) == 0
    (result,) = json.loads(capsys.readouterr().out)
    assert (result["label"] == "unknown") == (result["confidence"] < calibrated)
    assert main(["train", str(store.folder), "-o", str(tmp_path / "t"), "--model", "random-forest", "--calibration",
                 "temperature", "--unknown-threshold", "auto", "--quiet"]) == 0
    cfg = json.loads((tmp_path / "t" / "recognizer.json").read_text())
    assert cfg["params"]["calibration"] == "temperature" and cfg["temperature"] != 1.0
    with pytest.raises(SystemExit) as exc:
        main(["train", str(store.folder), "-o", str(out), "--unknown-threshold", "1.5", "--quiet"])
    assert exc.value.code == 2 and "must be 'auto' or a number in [0, 1)" in capsys.readouterr().err


@pytest.mark.parametrize("removed", [("sha256",), ("classifier_sha256",), ("sha256", "classifier_sha256")])
def test_a_model_without_its_checksums_is_refused_unless_trusted(saved, tmp_path, capsys, removed):
    """Deleting the checksum keys of recognizer.json turned every check off: a swapped classifier
    or an edited fusion weight then loaded silently. Without them a model is refused; trusted
    explicitly, it loads with a warning (its fields still validated)."""
    import warnings

    from dbn3d.errors import Dbn3dWarning

    folder = _copy(saved, tmp_path)
    config = json.loads((folder / "recognizer.json").read_text())
    for key in removed:
        config.pop(key)
    config["fusion_weight"] = 0.77  # an edit the checksums would have caught
    if "sha256" in config:  # an editor who recomputed the configuration's own checksum
        config["sha256"] = _config_checksum(config)
    (folder / "recognizer.json").write_text(json.dumps(config))
    with pytest.raises(PipelineFormatError, match=f"carries no {' or '.join(removed)} checksum"):
        Recognizer.load(folder)
    assert main(["predict", str(folder), str(BOWL)]) == 2
    assert "--trust-unverified" in capsys.readouterr().err
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        model = Recognizer.load(folder, trust_unverified=True)
    assert model.fusion_weight_ == 0.77
    assert any(issubclass(w.category, Dbn3dWarning) and "trust_unverified" in str(w.message) for w in caught)
    assert main(["predict", str(folder), str(BOWL), "--trust-unverified"]) == 0


def _tiny_model(seed):
    rng = np.random.default_rng(0)
    views = [rng.normal(size=(4, 6)).astype(np.float32) + (i % 3) for i in range(30)]
    clf = DBNClassifier((8,), epochs=2, pretrain_epochs=1, random_state=seed, verbose=0)
    return Recognizer(classifier=clf, fusion="local", random_state=seed).fit_descriptors(
        views, np.array(["a", "b", "c"])[np.arange(30) % 3]), views


_KILLED_SAVE = """
import os, signal, sys
from pathlib import Path
from dbn3d.pipeline import Recognizer
new, target, step = Path(sys.argv[1]), Path(sys.argv[2]), sys.argv[3]
model = Recognizer.load(new)
replace, unlink = os.replace, Path.unlink
def kill():
    os.kill(os.getpid(), signal.SIGKILL)
def replacing(src, dst):
    if step == "before recognizer.json" and str(dst).endswith("recognizer.json"):
        kill()
    return replace(src, dst)
def unlinking(self, missing_ok=False):
    if step == "before the old files are removed" and self.name.startswith("classifier-"):
        kill()
    return unlink(self, missing_ok=missing_ok)
os.replace, Path.unlink = replacing, unlinking
model.save(target)
"""


@pytest.mark.parametrize("step", ["before recognizer.json", "before the old files are removed"])
def test_a_save_killed_at_any_step_leaves_the_old_model_or_the_new_one_whole(tmp_path, step):
    """``train -o M`` over a working model M: the new model is written beside the old one and
    recognizer.json replaced in one rename, so a run killed (SIGKILL, for real) at any point
    leaves a model that loads and answers as the old or the new one did."""
    import subprocess
    import sys

    old, views = _tiny_model(0)
    new, _ = _tiny_model(1)
    old.save(tmp_path / "m")
    new.save(tmp_path / "new")
    expected = (old if step == "before recognizer.json" else new).proba_from_descriptors(views)
    run = subprocess.run([sys.executable, "-c", _KILLED_SAVE, str(tmp_path / "new"), str(tmp_path / "m"), step],
                         capture_output=True, text=True, timeout=120)
    assert run.returncode == -9, run.stderr[-2000:]
    back = Recognizer.load(tmp_path / "m")  # checksums verified: the whole of one model
    np.testing.assert_array_equal(back.proba_from_descriptors(views), expected)
    assert not np.array_equal(old.proba_from_descriptors(views), new.proba_from_descriptors(views))
    old.save(tmp_path / "m")  # the next save removes what the killed one left
    assert sorted(p.name for p in (tmp_path / "m").iterdir()) == sorted(
        ["recognizer.json", classifier_file(tmp_path / "m").name])


def test_a_second_train_into_a_folder_being_written_is_refused_before_it_trains(store, tmp_path, capsys):
    (tmp_path / "m").mkdir()
    with lock_held_by_another_process(tmp_path / "m") as pid:  # as another process's train holds it
        assert main(["train", str(store.folder), "-o", str(tmp_path / "m"), "--model", "knn", "--quiet"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and f"another dbn3d run is writing a model into this folder (pid {pid})" in err[0]
    assert not (tmp_path / "m" / "recognizer.json").exists()


def test_train_over_an_existing_model_says_it_replaces_it(store, tmp_path, capsys):
    out = tmp_path / "m"
    argv = ["train", str(store.folder), "-o", str(out), "--model", "knn", "--quiet"]
    assert main(argv) == 0
    assert "replaces" not in capsys.readouterr().out
    assert main(argv) == 0
    assert capsys.readouterr().out.splitlines()[0].endswith("; it replaces the model that was in the folder")


def test_a_loaded_view_classifier_keeps_its_hyperparameters_and_refits_as_it_was_fitted(store, tmp_path):
    """A saved whole-view classifier is its numbers; loaded, it also has the C and max_iter it was
    fitted with (a model file without them: the default classifier's), so that a clone of it
    refits to the same classifier as the one it came from."""
    from sklearn.base import clone
    from sklearn.linear_model import LogisticRegression
    from sklearn.pipeline import make_pipeline
    from sklearn.preprocessing import StandardScaler

    from dbn3d.pretrained_model import pretrained
    from dbn3d.settings import default_global_classifier

    idx = np.arange(len(store))
    G, y = store.globals(idx), store.labels("category")
    mine = make_pipeline(StandardScaler(), LogisticRegression(C=0.05, max_iter=777))
    rec = Recognizer.from_store(store, fusion="global", global_classifier=mine, random_state=0)
    rec.fit_descriptors(store.per_view(idx), y, global_descriptors=G).save(tmp_path / "m")
    loaded = Recognizer.load(tmp_path / "m").global_classifier_
    assert loaded.steps[-1][1].get_params()["C"] == 0.05 and loaded.steps[-1][1].max_iter == 777
    refit = clone(loaded).fit(G, y)
    np.testing.assert_allclose(refit.predict_proba(G), clone(mine).fit(G, y).predict_proba(G), atol=1e-6)
    # the shipped model's file names neither: the default classifier's, not LogisticRegression()'s
    shipped = pretrained().global_classifier_.steps[-1][1]
    assert shipped.max_iter == default_global_classifier().steps[-1][1].max_iter != LogisticRegression().max_iter
    _rewrite_config(tmp_path / "m", lambda c: {**c, "global_classifier": {**c["global_classifier"], "max_iter": 0}})
    with pytest.raises(Dbn3dError, match="max_iter a positive integer"):
        Recognizer.load(tmp_path / "m")
