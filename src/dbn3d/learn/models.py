"""The model registry: every classifier dbn3d trains, by name, with its family and how it is saved.

``MODELS`` is the one name -> implementation table: ``dbn3d evaluate --models``, ``dbn3d train
--model``, the demo, the report (which rows are DBNs) and saved models read it, so a new model is
one entry here; importing it costs nothing (the estimators' libraries load when one is made). DBNs are saved as safetensors; every other model through skops (``skops.io``,
loaded with an explicit list of trusted types), so nothing is ever unpickled.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

__all__ = ["MODELS", "ModelSpec", "make_model", "model_family", "GLOBAL_MODEL", "DEFAULT_MODEL"]

GLOBAL_MODEL = "view-logreg"  # the model column of fusion="global" results: the view-level classifier


@dataclass(frozen=True)
class ModelSpec:
    """A registered classifier: ``factory(seed, quick) -> unfitted estimator``; ``family`` is
    ``"dbn"`` (saved as safetensors) or ``"baseline"`` (saved with skops)."""

    name: str
    family: str
    factory: Callable
    summary: str


def _dbn(preset, **fixed):
    def build(seed, quick):
        from .dbn import DBNClassifier

        # quick: the pipeline's smoke run (make test); its numbers are no claim
        small = {"hidden_layer_sizes": (256, 256), "epochs": 30, "pretrain_epochs": 5} if quick else {}
        if preset == "nolearn":
            small.pop("pretrain_epochs", None)
        return getattr(DBNClassifier, preset)(verbose=0, random_state=seed, **{**small, **fixed})

    return build


def _linear_svm(seed, quick):
    from sklearn.svm import LinearSVC

    from .proba import ProbaFromDecision

    return ProbaFromDecision(LinearSVC(C=1.0, random_state=seed))


def _rbf_svm(seed, quick):
    from sklearn.svm import SVC

    from .proba import ProbaFromDecision

    return ProbaFromDecision(SVC(kernel="rbf", C=10.0, gamma="scale", random_state=seed))


def _random_forest(seed, quick):
    from sklearn.ensemble import RandomForestClassifier

    return RandomForestClassifier(n_estimators=50 if quick else 200, n_jobs=-1, random_state=seed)


def _knn(seed, quick):
    from sklearn.neighbors import KNeighborsClassifier

    return KNeighborsClassifier(n_neighbors=5)


MODELS = {
    "dbn-regularized": ModelSpec("dbn-regularized", "dbn", _dbn("regularized"),
                                 "the Recognizer's default: Gaussian RBMs, backprop (DBNClassifier.regularized())"),
    "dbn-paper": ModelSpec("dbn-paper", "dbn", _dbn("paper"), "the paper's Table 1 (DBNClassifier.paper())"),
    "dbn-nolearn": ModelSpec("dbn-nolearn", "dbn", _dbn("nolearn"), "nolearn's DBN (DBNClassifier.nolearn())"),
    "dbn-smoothed": ModelSpec("dbn-smoothed", "dbn", _dbn("regularized", label_smoothing=0.05),
                              "regularized() with label smoothing 0.05: better on new objects, "
                              "worse on a held-out video (docs/accuracy.md)"),
    "dbn-no-pretraining": ModelSpec("dbn-no-pretraining", "dbn", _dbn("paper", pretrain_epochs=0),
                                    "the paper's schedule without pre-training"),
    "linear-svm": ModelSpec("linear-svm", "baseline", _linear_svm, "LinearSVC (C = 1), softmax of its decision"),
    "rbf-svm": ModelSpec("rbf-svm", "baseline", _rbf_svm, "SVC, RBF kernel (C = 10), softmax of its decision"),
    "random-forest": ModelSpec("random-forest", "baseline", _random_forest, "200 trees"),
    "knn": ModelSpec("knn", "baseline", _knn, "5 nearest neighbours"),
}


# the registered name of the Recognizer's default classifier (what `dbn3d evaluate` runs as the default)
DEFAULT_MODEL = "dbn-regularized"


def make_model(name: str, *, seed: int = 0, quick: bool = False):
    """A new, unfitted estimator of the registered model ``name``."""
    try:
        spec = MODELS[name]
    except KeyError:
        raise ValueError(f"unknown model {name!r}; choose from {', '.join(MODELS)}") from None
    return spec.factory(seed, quick)


def model_family(name: str) -> str:
    """``"dbn"`` or ``"baseline"`` for a registered name (``"other"`` for any other label)."""
    spec = MODELS.get(name)
    return spec.family if spec is not None else "other"
