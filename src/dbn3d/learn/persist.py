"""Saving and loading any registered classifier without pickle.

One owner for how a fitted classifier reaches the disk: a :class:`~dbn3d.learn.DBNClassifier`
goes to safetensors (weights, plus its metadata under a SHA-256 that covers both; see
:meth:`DBNClassifier.save`); any scikit-learn model of :data:`dbn3d.learn.models.MODELS` goes
through skops (``skops.io``), whose loader rebuilds objects from a schema instead of running
pickle, and refuses every type not in :data:`TRUSTED` beyond the ones skops itself trusts (its
scikit-learn estimators and numpy). The caller (the Recognizer) records the file's SHA-256, so a
swapped or edited file is refused before it is read.
"""

from __future__ import annotations

import hashlib
import json
import os
from pathlib import Path

import numpy as np

from ..errors import ModelFormatError, UnsafeModelError

__all__ = ["save_classifier", "load_classifier", "classifier_file_name", "is_classifier_file_name", "file_sha256", "save_tensors", "load_tensors", "tensor_digest",
           "TRUSTED", "FORMATS", "UnsafeModelError", "ModelFormatError"]

# types skops does not trust by itself, found in the registered baselines' files
TRUSTED = ("dbn3d.learn.proba.ProbaFromDecision", "sklearn.tree._tree.Tree")
FORMATS = {"safetensors": "classifier.safetensors", "skops": "classifier.skops"}


def file_sha256(path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def tensor_digest(tensors: dict, meta: dict | None = None) -> str:
    """SHA-256 of named arrays (names, dtypes, shapes, bytes) and of ``meta`` (its keys sorted;
    ``None`` for files of the first DBN format, whose checksum covered the tensors only), so
    that neither can be edited unnoticed."""
    h = hashlib.sha256()
    if meta is not None:
        h.update(json.dumps(meta, sort_keys=True).encode())
    for key in sorted(tensors):
        arr = np.ascontiguousarray(tensors[key])
        h.update(key.encode())
        h.update(arr.dtype.str.encode())
        h.update(str(arr.shape).encode())
        h.update(arr.tobytes())
    return h.hexdigest()


def save_tensors(path, tensors: dict, meta: dict, *, fmt: str, version: str) -> None:
    """Write named float arrays and string metadata to one ``.safetensors`` file, atomically,
    under ``format`` / ``format_version`` and a ``sha256`` (:func:`tensor_digest`) of both: the
    file format of any torch model of dbn3d (no pickle)."""
    from safetensors.numpy import save

    from .._atomic import atomic_write_bytes

    meta = {"format": fmt, "format_version": version, **meta}
    meta["sha256"] = tensor_digest(tensors, meta)
    # serialised in memory, written by Python: a full disk is an OSError naming the file (safetensors'
    # own writer raises its SafetensorError, without the path)
    atomic_write_bytes(path, save(tensors, metadata=meta))


def load_tensors(path, *, fmt: str, readable: tuple[str, ...], what: str,
                 tensors_only_checksum: tuple[str, ...] = ()) -> tuple[dict, dict]:
    """Read a file of :func:`save_tensors`: (metadata, tensors), after checking its format, its
    version (one of ``readable``) and its checksum. ``tensors_only_checksum``: versions whose
    checksum covered the tensors only. Never executes code from the file.

    Raises
    ------
    ModelFormatError
        If the file is missing, not a safetensors file, of another format or version, or does not
        match its checksum.
    """
    from safetensors import safe_open

    from .._files import not_a_regular_file

    path = Path(path)
    what = not_a_regular_file(path)
    if what:
        raise ModelFormatError(f"{path}: is {what}, not a file")
    try:
        with safe_open(os.fspath(path), framework="numpy") as fh:
            meta = fh.metadata() or {}
            tensors = {key: fh.get_tensor(key) for key in fh.keys()}
    except FileNotFoundError:
        raise ModelFormatError(f"{path}: no such model file") from None
    except Exception as exc:  # safetensors raises its own error types for bad headers
        raise ModelFormatError(f"{path}: not a readable model file ({exc})") from None
    if meta.get("format") != fmt:
        raise ModelFormatError(f"{path}: not a {what} (format {meta.get('format')!r})")
    version = meta.get("format_version")
    if version not in readable:
        raise ModelFormatError(f"{path}: model format version {version!r}, this dbn3d reads {', '.join(readable)}")
    covered = None if version in tensors_only_checksum else {k: v for k, v in meta.items() if k != "sha256"}
    if meta.get("sha256") != tensor_digest(tensors, covered):
        raise ModelFormatError(f"{path}: the weights or metadata do not match their checksum "
                               "(file modified or corrupt)")
    return meta, tensors


def classifier_file_name(fmt: str, sha256: str) -> str:
    """The name of a saved classifier's file: its format's name with its content's checksum
    (``classifier-<12 hex digits>.safetensors``), so that a new model is written beside the one
    it replaces, never over it."""
    stem, ext = FORMATS[fmt].split(".")
    return f"{stem}-{sha256[:12]}.{ext}"


def is_classifier_file_name(name) -> bool:
    """Whether ``name`` is one :func:`classifier_file_name` (or a model's older fixed name) gives:
    a plain file name, never a path."""
    import re

    return isinstance(name, str) and re.fullmatch(r"classifier(-[0-9a-f]{12})?\.(safetensors|skops)", name) is not None


def save_classifier(estimator, folder) -> dict:
    """Write ``estimator`` into ``folder`` under :func:`classifier_file_name`; returns ``{"format",
    "file", "sha256"}`` to record. Files already there are left as they are."""
    from .._atomic import atomic_path
    from .dbn import DBNClassifier

    folder = Path(folder)
    fmt = "safetensors" if isinstance(estimator, DBNClassifier) else "skops"
    new = folder / f"classifier-new.{FORMATS[fmt].split('.')[1]}"
    if fmt == "safetensors":
        estimator.save(new)  # atomic itself
    else:
        import skops.io as sio

        with atomic_path(new) as tmp:
            sio.dump(estimator, tmp)
            _check_types(tmp)  # what this file needs must load again: refuse to write what load would refuse
    sha = file_sha256(new)
    path = folder / classifier_file_name(fmt, sha)
    os.replace(new, path)
    return {"format": fmt, "file": path.name, "sha256": sha}


def _check_types(path):
    import skops.io as sio

    try:
        untrusted = sio.get_untrusted_types(file=os.fspath(path))
    except Exception as exc:  # a corrupt zip, a foreign file: skops raises many types
        raise UnsafeModelError(f"{path}: not a readable skops file ({exc})") from None
    unknown = sorted(set(untrusted) - set(TRUSTED))
    if unknown:
        raise UnsafeModelError(f"{path}: holds types dbn3d does not trust ({', '.join(unknown[:5])}); "
                               "it is not loaded")


def load_classifier(folder, fmt: str, file: str | None = None):
    """Read the classifier of ``format`` from ``folder`` (never unpickling anything): the file
    named ``file`` (a :func:`classifier_file_name`), or the format's fixed name."""
    folder = Path(folder)
    if fmt not in FORMATS:
        raise UnsafeModelError(f"{folder}: unknown classifier format {fmt!r} (expected {', '.join(FORMATS)})")
    if file is not None and not is_classifier_file_name(file):
        raise UnsafeModelError(f"{folder}: {file!r} is not a classifier file name")
    path = folder / (file or FORMATS[fmt])
    if fmt == "safetensors":
        from .dbn import DBNClassifier

        return DBNClassifier.load(path)
    import skops.io as sio

    _check_types(path)
    try:
        return sio.load(os.fspath(path), trusted=list(TRUSTED))
    except Exception as exc:
        raise UnsafeModelError(f"{path}: cannot be loaded ({type(exc).__name__}: {exc})") from None
