"""Learning: RBMs and the Deep Belief Network classifier (scikit-learn API, PyTorch backend),
the model registry (:mod:`dbn3d.learn.models`) and safe persistence (:mod:`dbn3d.learn.persist`).

Imported on first use (PEP 562): the registry's names are read by the command line without
loading torch or scikit-learn.
"""

__all__ = ["RBM", "DBNClassifier", "ModelFormatError", "TrainingDivergedError", "holdout_split"]

from .._lazy import lazy_attributes

_LAZY = {"RBM": ".rbm", "DBNClassifier": ".dbn", "ModelFormatError": ".dbn", "TrainingDivergedError": ".rbm",
         "holdout_split": ".split"}


__getattr__, __dir__ = lazy_attributes(__name__, _LAZY, globals())
