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

import os
from pathlib import Path

from ..errors import ModelFormatError, UnsafeModelError
from ._tensor_file import file_sha256, load_tensors, save_tensors, tensor_digest

# the tensor container's functions are learn._tensor_file's, named here too
__all__ = ["save_classifier", "load_classifier", "classifier_file_name", "is_classifier_file_name", "file_sha256",
           "save_tensors", "load_tensors", "tensor_digest", "TRUSTED", "FORMATS", "UnsafeModelError", "ModelFormatError"]

# types skops does not trust by itself, found in the registered baselines' files
TRUSTED = ("dbn3d.learn.proba.ProbaFromDecision", "sklearn.tree._tree.Tree")
FORMATS = {"safetensors": "classifier.safetensors", "skops": "classifier.skops"}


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
