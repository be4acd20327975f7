"""A fitted :class:`~dbn3d.pipeline.Recognizer` on disk: ``recognizer.json`` and its classifier's file.

``recognizer.json`` holds the settings, the classes, the fusion weight, thresholds and
temperature, the whole-view classifier as plain numbers, the name and SHA-256 of the keypoint
classifier's file (:mod:`dbn3d.learn.persist` writes that file) and its own SHA-256. Saving is
atomic as a whole; loading validates every field before it is used and never unpickles anything.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from ._atomic import FolderLock, atomic_write_text
from ._validation import is_count, is_number
from .description import KEYPOINT_DETECTORS, renamed_params
from .errors import Dbn3dWarning, OutputLockedError, PipelineFormatError
from .settings import LEGACY_GLOBAL_SMOOTHING, LEGACY_PROBA_FLOOR, PARAM_RULES, PIPELINE_VERSION

__all__ = ["save_recognizer", "load_recognizer"]


def save_recognizer(model, folder) -> None:
    """``folder/recognizer.json`` (configuration, classes, checksums) and the keypoint classifier's
    file it names (``classifier-<checksum>.safetensors`` or ``.skops``).

    Atomic as a whole: the classifier is written beside the files of a model already in
    ``folder``, then ``recognizer.json`` is replaced in one rename, then the old files are
    removed; a run killed at any point leaves the old model or the new one, whole. One save a
    folder at a time (:class:`~dbn3d.errors.OutputLockedError` for a second)."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    with FolderLock(folder, error=OutputLockedError, doing="another dbn3d run is writing a model into this folder"):
        _write(model, folder)


def _write(model, folder: Path) -> None:
    from .learn.persist import save_classifier

    fusion = getattr(model, "fusion", "local")
    whole = _global_to_json(model.global_classifier_) if fusion != "local" else None
    saved = save_classifier(model.classifier_, folder) if fusion != "global" else None
    params = {k: v for k, v in model.get_params(deep=False).items()
              if k not in ("classifier", "global_classifier")}
    config = {"format": "dbn3d-recognizer", "version": PIPELINE_VERSION, "params": params,
              "n_unknown_fit": int(model.n_unknown_fit_), "n_descriptors_fit": int(model.n_descriptors_fit_),
              "descriptor_prior": [float(x) for x in model.descriptor_prior_],
              "classes": model.classes_.tolist(), "fusion_weight": float(getattr(model, "fusion_weight_", 1.0)),
              "local_part": getattr(model, "local_part_", None),
              "global_part": getattr(model, "global_part_", None),
              "unknown_threshold": getattr(model, "unknown_threshold_", None),
              "calibrated_threshold": getattr(model, "calibrated_threshold_", None),
              "temperature": float(getattr(model, "temperature_", 1.0)),
              "smallest_view": _smallest_to_json(getattr(model, "smallest_view_", None)),
              "size_margin": getattr(model, "size_margin_", None),
              "aspect_range": _smallest_to_json(getattr(model, "aspect_range_", None)),
              "aspect_margin": getattr(model, "aspect_margin_", None),
              "global_classifier": whole,
              "classifier_format": None if saved is None else saved["format"],
              "classifier_file": None if saved is None else saved["file"],
              "classifier_sha256": None if saved is None else saved["sha256"]}
    config["sha256"] = _config_checksum(config)
    atomic_write_text(folder / "recognizer.json", json.dumps(config, indent=1) + "\n")
    _remove_stale_classifiers(folder, keep=None if saved is None else saved["file"])


def load_recognizer(cls, folder, *, trust_unverified: bool = False):
    """Read a Recognizer (of class ``cls``) written by :func:`save_recognizer` (no pickle; clear
    errors for missing parts).

    ``recognizer.json`` must carry the checksums :func:`save_recognizer` records (of itself and of the
    classifier's file): a file without them cannot be told from one edited after saving,
    and is refused unless ``trust_unverified`` (then loaded with a warning; every field is
    still validated)."""
    from .learn.persist import FORMATS, is_classifier_file_name, load_classifier

    folder = Path(folder)
    cfg_path = folder / "recognizer.json"
    if not cfg_path.exists():
        raise PipelineFormatError(f"{folder}: not a dbn3d model folder (recognizer.json is missing)")
    from ._files import not_a_regular_file

    what = not_a_regular_file(cfg_path)
    if what:
        raise PipelineFormatError(f"{cfg_path}: is {what}, not a file")
    try:
        config = json.loads(cfg_path.read_text())
    except ValueError as exc:
        raise PipelineFormatError(f"{cfg_path}: unreadable ({exc})") from None
    except RecursionError:  # nested deeper than the interpreter's stack: no model file is
        raise PipelineFormatError(f"{cfg_path}: unreadable (nested too deeply)") from None
    if not isinstance(config, dict) or config.get("format") != "dbn3d-recognizer":
        raise PipelineFormatError(f"{cfg_path}: not a dbn3d recognizer")
    if not isinstance(config.get("params"), dict):
        raise PipelineFormatError(f"{cfg_path}: 'params' is missing or not an object")
    if config.get("version") != PIPELINE_VERSION:
        raise PipelineFormatError(f"{cfg_path}: recognizer version {config.get('version')!r}, this dbn3d reads "
                                  f"{PIPELINE_VERSION}")
    fmt = config.get("classifier_format") or "safetensors"  # models before dbn3d 0.3: always a DBN
    if not isinstance(fmt, str) or fmt not in FORMATS:
        raise PipelineFormatError(f"{cfg_path}: unknown classifier_format {fmt!r}")
    name = config.get("classifier_file")  # models saved before it: the format's fixed name
    if name is not None and not is_classifier_file_name(name):
        raise PipelineFormatError(f"{cfg_path}: classifier_file {json.dumps(name)[:60]} is not a classifier file name")
    weights = folder / (name or FORMATS[fmt])
    missing = [k for k in ("sha256", "classifier_sha256") if config.get(k) is None
               and not (k == "classifier_sha256" and config["params"].get("fusion") == "global")]
    if missing and not trust_unverified:
        raise PipelineFormatError(f"{cfg_path}: carries no {' or '.join(missing)} checksum, so it cannot be told "
                                  "from a file edited after saving; load it with trust_unverified=True "
                                  "(--trust-unverified) only if you trust where it came from")
    if missing:
        import warnings

        warnings.warn(f"{cfg_path}: loaded without its {' and '.join(missing)} checksum (trust_unverified)",
                      Dbn3dWarning, stacklevel=2)
    if config.get("sha256") is not None and config["sha256"] != _config_checksum(config):
        raise PipelineFormatError(f"{cfg_path}: does not match its checksum (file modified or corrupt)")
    what = not_a_regular_file(weights)
    if what:
        raise PipelineFormatError(f"{weights}: is {what}, not a file")
    expected = config.get("classifier_sha256")
    if expected is not None and (not weights.exists() or _file_checksum(weights) != expected):
        raise PipelineFormatError(f"{folder}: {weights.name} is not the file this model was saved "
                                  "with (missing, replaced or modified)")
    config = {**config, "params": renamed_params(config["params"])}
    _validate_config(config, cfg_path)
    params = dict(config["params"])
    params.setdefault("fusion", "local")  # models saved before fusion existed
    params.setdefault("local_part", None)  # models saved before parts existed read whole descriptors
    params.setdefault("global_part", None)
    params.setdefault("proba_floor", LEGACY_PROBA_FLOOR)  # models saved before the setting: their rule
    params.setdefault("global_smoothing", LEGACY_GLOBAL_SMOOTHING)  # as proba_floor
    fusion = params["fusion"]
    if fusion != "global" and not weights.exists():
        raise PipelineFormatError(f"{folder}: {weights.name} is missing")
    model = cls(**params)
    model.classifier = None
    model.local_part_ = config.get("local_part")
    if fusion != "global":
        model.classifier_ = load_classifier(folder, fmt, weights.name)
        _check_part(model, "local", model.classifier_, cfg_path)
        model.classes_ = np.asarray(model.classifier_.classes_)
        saved = config.get("classes")
        if saved is not None and [str(c) for c in saved] != [str(c) for c in model.classes_]:
            raise PipelineFormatError(f"{cfg_path}: its classes differ from {weights.name}'s classes")
    else:
        model.classes_ = np.asarray(config.get("classes", []))
    model.fusion_weight_ = float(config.get("fusion_weight", 1.0))
    model.global_part_ = config.get("global_part")
    if fusion != "local":
        model.global_classifier_ = _global_from_json(config.get("global_classifier"), cfg_path)
        _check_part(model, "global", model.global_classifier_, cfg_path)
        if fusion == "global":
            model.classes_ = np.asarray(model.global_classifier_.classes_)
        elif not np.array_equal(np.asarray(model.global_classifier_.classes_).astype(str),
                                np.asarray(model.classes_).astype(str)):
            raise PipelineFormatError(f"{cfg_path}: the global classifier's classes differ from the DBN's")
    if not 0.0 <= model.fusion_weight_ <= 1.0:
        raise PipelineFormatError(f"{cfg_path}: fusion_weight {model.fusion_weight_!r} is not in [0, 1]")
    model.unknown_threshold_ = config.get("unknown_threshold")
    model.calibrated_threshold_ = config.get("calibrated_threshold")
    model.temperature_ = float(config.get("temperature", 1.0))  # models saved before calibration: none
    # models saved before the size test or the proportions test: neither
    model.smallest_view_, model.size_margin_ = _class_rows(config, "smallest_view", "size_margin", model, cfg_path)
    model.aspect_range_, model.aspect_margin_ = _class_rows(config, "aspect_range", "aspect_margin", model, cfg_path)
    model.n_unknown_fit_ = config.get("n_unknown_fit", 0)
    model.n_descriptors_fit_ = config.get("n_descriptors_fit", 0)
    prior = config.get("descriptor_prior")
    if prior is not None:
        if len(prior) != len(model.classes_):
            raise PipelineFormatError(f"{cfg_path}: descriptor_prior has {len(prior)} values for "
                                      f"{len(model.classes_)} classes")
        model.descriptor_prior_ = np.asarray(prior, dtype=np.float64)
    return model


def _remove_stale_classifiers(folder: Path, keep: str | None) -> None:
    """Remove the classifier files of models ``folder`` held before (and the temporary files of
    a save that was killed), once ``recognizer.json`` names ``keep``."""
    from .learn.persist import is_classifier_file_name

    for path in folder.iterdir():
        name = path.name
        stale = (is_classifier_file_name(name) or name.startswith("classifier-new.")
                 or (name.startswith((".classifier", ".recognizer.json.")) and name.endswith(".tmp")))
        if stale and name != keep and path.is_file():
            path.unlink(missing_ok=True)


def _check_part(model, kind, classifier, path) -> None:
    """A loaded model's ``local_part_`` / ``global_part_`` is a part of its descriptor, and its
    classifier reads as many numbers as that part has: an edited file must not read other columns
    than the ones it was fitted on."""
    part, cols = getattr(model, f"{kind}_part_"), model._part_columns(kind)
    name = model.descriptor if kind == "local" else model.global_descriptor
    if part is None:
        return
    if not (isinstance(part, str) and part in cols):
        raise PipelineFormatError(f"{path}: {kind}_part {part!r} is not a part of {name!r} "
                                  f"({', '.join(cols) or 'it has none'})")
    n, width = getattr(classifier, "n_features_in_", None), cols[part].stop - cols[part].start
    if n is not None and n != width:
        raise PipelineFormatError(f"{path}: the {kind} classifier reads {n} numbers, the {part} part of {name!r} "
                                  f"has {width}")


def _validate_config(config: dict, path) -> None:
    """Every field of a saved recognizer's configuration, checked before it is used: an edited file
    (its checksum recomputed) must fail here with one clear line, never later with a traceback."""
    params = config["params"]
    unknown = sorted(set(params) - set(PARAM_RULES))
    if unknown:
        raise PipelineFormatError(f"{path}: unknown parameter{'s' if len(unknown) > 1 else ''} {', '.join(unknown)}")
    for key, value in params.items():
        ok, what = PARAM_RULES[key]
        try:
            good = bool(ok(value))
        except TypeError:
            good = False
        if not good:
            raise PipelineFormatError(f"{path}: params.{key} = {json.dumps(value)[:60]} must be {what}")
    kp = params.get("keypoint_params")
    if kp:
        detector = KEYPOINT_DETECTORS[params.get("keypoints", "sift")]
        for key, value in kp.items():
            if not detector.accepts(key, value):
                raise PipelineFormatError(f"{path}: keypoint_params.{key} = {json.dumps(value)[:60]} is not a valid "
                                          f"{detector.name} parameter ({', '.join(detector.defaults)})")
    classes = config.get("classes")
    if classes is not None and not (isinstance(classes, list) and classes
                                    and all(isinstance(c, str | int) and not isinstance(c, bool) for c in classes)):
        raise PipelineFormatError(f"{path}: 'classes' must be a non-empty list of names")
    prior = config.get("descriptor_prior")
    if prior is not None and not (isinstance(prior, list) and all(is_number(x) and x >= 0 for x in prior)):
        raise PipelineFormatError(f"{path}: 'descriptor_prior' must be a list of non-negative numbers")
    if "fusion_weight" in config and not (is_number(config["fusion_weight"]) and 0 <= config["fusion_weight"] <= 1):
        raise PipelineFormatError(f"{path}: 'fusion_weight' must be a number in [0, 1]")
    for key in ("unknown_threshold", "calibrated_threshold"):
        t = config.get(key)
        if t is not None and not (is_number(t) and 0 <= t <= 1):
            raise PipelineFormatError(f"{path}: '{key}' must be null or a number in [0, 1]")
    t = config.get("temperature", 1.0)
    if not (is_number(t) and 0.01 <= t <= 100):
        raise PipelineFormatError(f"{path}: 'temperature' must be a number in [0.01, 100]")
    for key in ("size_margin", "aspect_margin"):
        t = config.get(key)
        if t is not None and not (is_number(t) and t >= 1):
            raise PipelineFormatError(f"{path}: '{key}' must be null or a number of at least 1")
    for key, what in (("smallest_view", "extents in metres"), ("aspect_range", "ratios of extents, lowest and highest")):
        rows = config.get(key)
        if rows is not None and not (isinstance(rows, list) and all(
                isinstance(r, list) and len(r) == 2 and all(v is None or is_number(v) for v in r) for r in rows)):
            raise PipelineFormatError(f"{path}: '{key}' must be null or a list of [a, b] {what} "
                                      "(null for a class without one)")
    for key in ("n_unknown_fit", "n_descriptors_fit"):
        v = config.get(key, 0)
        if not (isinstance(v, int) and not isinstance(v, bool) and v >= 0):
            raise PipelineFormatError(f"{path}: '{key}' must be a count")


def _class_rows(config, rows_key, margin_key, model, cfg_path):
    """A (K, 2) array of per-class numbers and the margin that reads it, both None when absent."""
    rows, margin = config.get(rows_key), config.get(margin_key)
    if rows is not None and len(rows) != len(model.classes_):
        raise PipelineFormatError(f"{cfg_path}: {rows_key} has {len(rows)} rows for {len(model.classes_)} classes")
    if margin is not None and rows is None:
        raise PipelineFormatError(f"{cfg_path}: a{'n' if margin_key[0] in 'aeiou' else ''} {margin_key} without {rows_key}")
    return (None if rows is None else np.array(rows, dtype=np.float64)), margin


def _smallest_to_json(smallest) -> list | None:
    """``smallest_view_`` or ``aspect_range_`` (K, 2) as JSON: NaN (a class without a whole view) as null."""
    if smallest is None:
        return None
    return [[None if not np.isfinite(v) else float(v) for v in row] for row in np.asarray(smallest)]


def _global_to_json(clf) -> dict:
    """The default view-level classifier (StandardScaler + LogisticRegression) as plain numbers."""
    from sklearn.linear_model import LogisticRegression
    from sklearn.pipeline import Pipeline
    from sklearn.preprocessing import StandardScaler

    steps = clf.steps if isinstance(clf, Pipeline) else []
    if len(steps) != 2 or not isinstance(steps[0][1], StandardScaler) or not isinstance(steps[1][1], LogisticRegression):
        raise ValueError("only the default global classifier (StandardScaler + LogisticRegression) can be saved "
                         "(other estimators would need pickle, which dbn3d never loads)")
    scaler, lr = steps[0][1], steps[1][1]
    return {"kind": "standard-scaler+logistic-regression", "mean": scaler.mean_.tolist(),
            "scale": scaler.scale_.tolist(), "coef": lr.coef_.tolist(), "intercept": lr.intercept_.tolist(),
            "classes": lr.classes_.tolist(), "C": float(lr.C), "max_iter": int(lr.max_iter)}


def _global_from_json(data, path):
    """The saved view-level classifier: fitted as it was, with its C and max_iter (a file without
    them has the default classifier's), so that a clone of it refits as it was fitted."""
    from sklearn.pipeline import make_pipeline

    from .settings import default_global_classifier

    default = default_global_classifier().steps[-1][1]
    try:
        if data["kind"] != "standard-scaler+logistic-regression":
            raise ValueError(f"unknown kind {data['kind']!r}")
        mean, scale = np.asarray(data["mean"], float), np.asarray(data["scale"], float)
        coef, intercept = np.asarray(data["coef"], float), np.asarray(data["intercept"], float)
        classes = np.asarray(data["classes"])
        n = len(mean)
        if mean.shape != (n,) or scale.shape != (n,) or coef.ndim != 2 or coef.shape[1] != n \
                or intercept.shape != (coef.shape[0],) or len(classes) < 2 \
                or coef.shape[0] != (1 if len(classes) == 2 else len(classes)):
            raise ValueError("inconsistent shapes")
        if not (np.isfinite(mean).all() and np.isfinite(scale).all() and (scale > 0).all()
                and np.isfinite(coef).all() and np.isfinite(intercept).all()):
            raise ValueError("non-finite or non-positive values")
        C, max_iter = data.get("C", default.C), data.get("max_iter", default.max_iter)
        if not (is_number(C) and C > 0 and is_count(max_iter)):
            raise ValueError(f"C must be a positive number and max_iter a positive integer, got {C!r}, {max_iter!r}")
    except (KeyError, TypeError, ValueError) as exc:
        raise PipelineFormatError(f"{path}: global_classifier is unreadable ({exc})") from None
    scaler, lr = (step for _, step in default_global_classifier().steps)
    scaler.mean_, scaler.scale_, scaler.var_ = mean, scale, scale ** 2
    scaler.n_features_in_, scaler.n_samples_seen_ = n, 1
    lr.set_params(C=float(C), max_iter=max_iter)
    lr.coef_, lr.intercept_, lr.classes_, lr.n_features_in_ = coef, intercept, classes, n
    lr.n_iter_ = np.array([0])
    return make_pipeline(scaler, lr)


def _config_checksum(config: dict) -> str:
    """SHA-256 of recognizer.json's content (every key but the checksum itself, sorted)."""
    import hashlib

    body = {k: v for k, v in config.items() if k != "sha256"}
    return hashlib.sha256(json.dumps(body, sort_keys=True).encode()).hexdigest()


def _file_checksum(path) -> str:
    from .learn.persist import file_sha256

    return file_sha256(path)
