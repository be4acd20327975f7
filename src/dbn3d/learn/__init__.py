"""Learning: RBMs and the Deep Belief Network classifier (scikit-learn API, PyTorch backend)."""

from .dbn import DBNClassifier, ModelFormatError
from .rbm import RBM

__all__ = ["RBM", "DBNClassifier", "ModelFormatError"]
