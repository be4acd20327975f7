"""Learning: RBMs and the Deep Belief Network classifier (scikit-learn API, PyTorch backend),
the model registry (:mod:`dbn3d.learn.models`) and safe persistence (:mod:`dbn3d.learn.persist`).

Imported on first use (PEP 562): the registry's names are read by the command line without
loading torch or scikit-learn.
"""

__all__ = ["RBM", "DBNClassifier", "ModelFormatError", "TrainingDivergedError", "holdout_split"]

_LAZY = {"RBM": ".rbm", "DBNClassifier": ".dbn", "ModelFormatError": ".dbn", "TrainingDivergedError": ".rbm",
         "holdout_split": ".split"}


def __getattr__(name):
    if name in _LAZY:
        import importlib

        value = getattr(importlib.import_module(_LAZY[name], __name__), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module 'dbn3d.learn' has no attribute {name!r}")


def __dir__():
    return sorted(set(globals()) | set(_LAZY))
