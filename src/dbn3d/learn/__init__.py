"""Learning: RBMs and the Deep Belief Network classifier (scikit-learn API, PyTorch backend)."""

from .dbn import DBNClassifier, ModelFormatError
from .rbm import RBM
from .split import holdout_split

__all__ = ["RBM", "DBNClassifier", "ModelFormatError", "holdout_split"]
