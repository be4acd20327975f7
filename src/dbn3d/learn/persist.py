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
import os
from pathlib import Path

from ..errors import UnsafeModelError

__all__ = ["save_classifier", "load_classifier", "file_sha256", "TRUSTED", "FORMATS", "UnsafeModelError"]

# types skops does not trust by itself, found in the registered baselines' files
TRUSTED = ("dbn3d.learn.proba.ProbaFromDecision", "sklearn.tree._tree.Tree")
FORMATS = {"safetensors": "classifier.safetensors", "skops": "classifier.skops"}


def file_sha256(path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def save_classifier(estimator, folder) -> dict:
    """Write ``estimator`` into ``folder``; returns ``{"format", "file", "sha256"}`` to record."""
    from .._atomic import atomic_path
    from .dbn import DBNClassifier

    folder = Path(folder)
    if isinstance(estimator, DBNClassifier):
        fmt = "safetensors"
        estimator.save(folder / FORMATS[fmt])
    else:
        import skops.io as sio

        fmt = "skops"
        with atomic_path(folder / FORMATS[fmt]) as tmp:
            sio.dump(estimator, tmp)
        try:  # what this file needs must load again: refuse to write what load would refuse
            _check_types(folder / FORMATS[fmt])
        except UnsafeModelError:
            (folder / FORMATS[fmt]).unlink()
            raise
    path = folder / FORMATS[fmt]
    return {"format": fmt, "file": path.name, "sha256": file_sha256(path)}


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


def load_classifier(folder, fmt: str):
    """Read the classifier of ``format`` from ``folder`` (never unpickling anything)."""
    folder = Path(folder)
    if fmt not in FORMATS:
        raise UnsafeModelError(f"{folder}: unknown classifier format {fmt!r} (expected {', '.join(FORMATS)})")
    path = folder / FORMATS[fmt]
    if fmt == "safetensors":
        from .dbn import DBNClassifier

        return DBNClassifier.load(path)
    import skops.io as sio

    _check_types(path)
    try:
        return sio.load(os.fspath(path), trusted=list(TRUSTED))
    except Exception as exc:
        raise UnsafeModelError(f"{path}: cannot be loaded ({type(exc).__name__}: {exc})") from None
