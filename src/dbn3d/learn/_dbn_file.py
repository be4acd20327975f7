"""The file of a :class:`~dbn3d.learn.DBNClassifier`: which tensors and metadata it holds, and
the checks that a loaded network is one a DBNClassifier could have written. The container (one
safetensors file, its format/version and checksum) is :mod:`dbn3d.learn.persist`'s."""

from __future__ import annotations

import json
import warnings

import numpy as np
import torch

from ..errors import ModelFormatError
from ._tensor_file import load_tensors, save_tensors
from ._torch import resolve_device

FORMAT = "dbn3d-dbn"
FORMAT_VERSION = "2"  # 2: the checksum covers the metadata too
READABLE_VERSIONS = ("1", "2")


def write_dbn(model, path) -> None:
    """``model`` (fitted) to ``path``: layer{i}.weight / .bias, input_offset / input_scale
    (and label_bias for up-down), with the parameters, classes and training history."""
    tensors = {"input_offset": model.input_offset_, "input_scale": model.input_scale_}
    for i, (w, c) in enumerate(zip(model.coefs_, model.intercepts_, strict=True)):
        tensors[f"layer{i}.weight"] = np.ascontiguousarray(w, np.float32)
        tensors[f"layer{i}.bias"] = np.ascontiguousarray(c, np.float32)
    if model.fine_tune == "up-down":
        tensors["label_bias"] = np.ascontiguousarray(model.label_bias_, np.float32)
    params = model.get_params()
    params["hidden_layer_sizes"] = list(np.atleast_1d(params["hidden_layer_sizes"]).astype(int).tolist())
    if not isinstance(params["random_state"], int | type(None)):
        params["random_state"] = None
    classes = model.classes_
    meta = {"params": json.dumps(params),
            "classes": json.dumps(classes.tolist()), "classes_dtype": classes.dtype.str,
            "n_features_in": str(model.n_features_in_), "n_layers": str(len(model.coefs_)),
            "history": json.dumps(getattr(model, "history_", []))}
    save_tensors(path, tensors, meta, fmt=FORMAT, version=FORMAT_VERSION)


def read_dbn(cls, path):
    """The model of :func:`write_dbn`, an instance of ``cls``, every part checked."""
    meta, tensors = load_tensors(path, fmt=FORMAT, readable=READABLE_VERSIONS, what="dbn3d DBN model",
                                 tensors_only_checksum=("1",))
    try:
        params = json.loads(meta["params"])
        params["hidden_layer_sizes"] = tuple(params["hidden_layer_sizes"])
        model = cls(**params)
        model.classes_ = np.array(json.loads(meta["classes"]), dtype=np.dtype(meta["classes_dtype"]))
        model.n_features_in_ = int(meta["n_features_in"])
        n_layers = int(meta["n_layers"])
        model.coefs_ = [tensors[f"layer{i}.weight"] for i in range(n_layers)]
        model.intercepts_ = [tensors[f"layer{i}.bias"] for i in range(n_layers)]
        model.input_offset_ = tensors["input_offset"]
        model.input_scale_ = tensors["input_scale"]
        if model.fine_tune == "up-down":
            model.label_bias_ = tensors["label_bias"]
        model.history_ = json.loads(meta.get("history", "[]"))
    except (KeyError, TypeError, ValueError, RecursionError) as exc:
        raise ModelFormatError(f"{path}: model file is missing a part ({exc or 'nested too deeply'})") from None
    check_structure(model, tensors, path)
    return model


def check_structure(model, tensors, path) -> None:
    """The loaded network must be one a DBNClassifier could have written: the layers chain from
    ``n_features_in_`` inputs to the classes, float32 and finite, no stray tensor, a usable device
    (a checksum recomputed after an edit must not let a wrong shape through to ``predict``)."""
    try:
        _check_structure_parts(model, tensors, path)
    except (TypeError, ValueError, IndexError) as exc:
        if isinstance(exc, ModelFormatError):
            raise
        raise ModelFormatError(f"{path}: an inconsistent model file ({type(exc).__name__}: {exc})") from None


def _check_structure_parts(model, tensors, path) -> None:
    def bad(problem):
        raise ModelFormatError(f"{path}: {problem}")

    try:
        model._check_params()
    except (ValueError, TypeError) as exc:
        bad(f"parameter {exc}")
    classes = np.asarray(model.classes_)
    if classes.ndim != 1 or len(classes) < 1 or len(np.unique(classes)) != len(classes):
        bad(f"classes must be a list of distinct names, got {classes.tolist()!r:.60}")
    if not isinstance(model.history_, list):
        bad("history is not a list")
    n_in, n_layers, n_classes = model.n_features_in_, len(model.coefs_), len(model.classes_)
    hidden = [int(h) for h in model.hidden_layer_sizes]
    up_down = model.fine_tune == "up-down"
    # backprop / none: in -> h1 -> ... -> classes; up-down: the top RBM joins the labels to the
    # penultimate layer: in -> h1 -> ... -> (h_{k-1} + classes) -> h_k
    widths = [n_in, *hidden] if up_down else [n_in, *hidden, n_classes]
    shapes = [(a, b) for a, b in zip(widths[:-1], widths[1:], strict=False)]
    if up_down:
        shapes[-1] = (shapes[-1][0] + n_classes, shapes[-1][1])
    if n_in < 1 or n_classes < 1 or n_layers != len(shapes):
        bad(f"{n_layers} layers, {n_in} inputs and {n_classes} classes do not fit hidden_layer_sizes {hidden}")
    expected = {f"layer{i}.{k}" for i in range(n_layers) for k in ("weight", "bias")}
    expected |= {"input_offset", "input_scale"} | ({"label_bias"} if up_down else set())
    if set(tensors) != expected:
        bad(f"unexpected tensors {sorted(set(tensors) ^ expected)}")
    for name in ("input_offset", "input_scale"):
        if tensors[name].shape != (n_in,):
            bad(f"{name} has shape {tensors[name].shape}, expected ({n_in},)")
    for i, shape in enumerate(shapes):
        w, c = tensors[f"layer{i}.weight"], tensors[f"layer{i}.bias"]
        if w.shape != shape or c.shape != (shape[1],):
            bad(f"layer {i} has weights {w.shape} and bias {c.shape}, expected {shape} and ({shape[1]},)")
    if up_down and tensors["label_bias"].shape != (n_classes,):
        bad(f"label_bias has shape {tensors['label_bias'].shape}, expected ({n_classes},)")
    for name, arr in tensors.items():
        if arr.dtype != np.float32 or not np.isfinite(arr).all():
            bad(f"tensor {name} is not finite float32")
    try:
        device = resolve_device(model.device)
    except ValueError as exc:
        bad(str(exc))
    if device.type == "cuda" and not torch.cuda.is_available():
        warnings.warn(f"{path}: saved for device {model.device!r}, which this machine lacks; loaded on the CPU",
                      stacklevel=4)
        model.device = "cpu"
