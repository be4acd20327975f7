"""The Recognizer's settings: their defaults, the rule each must keep (checked when a Recognizer is
fitted and when a saved one is loaded), and the value a model saved before a setting existed
behaves by. One owner: :class:`dbn3d.Recognizer` and :mod:`dbn3d.model_file` read them here."""

from __future__ import annotations

from ._validation import is_count, is_number
from .description import KEYPOINT_DETECTORS, MAX_RADIUS, MIN_RADIUS, is_radius
from .features import LOCAL_DESCRIPTORS

__all__ = ["PARAM_RULES", "FUSIONS", "PIPELINE_VERSION", "DEFAULT_PROBA_FLOOR", "LEGACY_PROBA_FLOOR",
           "DEFAULT_GLOBAL_SMOOTHING", "LEGACY_GLOBAL_SMOOTHING", "DEFAULT_CLASSIFIER_GRID", "default_classifier",
           "default_global_classifier"]

PIPELINE_VERSION = 1
# mean_log_proba floors each keypoint's posterior here before the logs (1e-12: only to keep them finite);
# a higher floor lets no keypoint veto a class but shifts the fused weight's scale (docs/accuracy.md,
# "One keypoint's veto")
DEFAULT_PROBA_FLOOR = 1e-12
LEGACY_PROBA_FLOOR = 1e-12  # the rule of models saved before the setting existed
# a fused model mixes the whole-view expert's posterior with the uniform one at this weight before the
# product, so that a confidently wrong whole view cannot veto the keypoints' class (docs/accuracy.md,
# "A whole view's veto"); models saved before the setting: none
DEFAULT_GLOBAL_SMOOTHING = 0.1
LEGACY_GLOBAL_SMOOTHING = 0.0
FUSIONS = ("local", "global", "fused")
# what classifier_grid="auto" searches for the default classifier (docs/accuracy.md: choosing the default classifier)
DEFAULT_CLASSIFIER_GRID = {"input_dropout": [0.0, 0.2]}


def default_classifier(random_state=None):
    """The Recognizer's classifier when none is given: ``DBNClassifier.regularized()``."""
    from .learn import DBNClassifier

    return DBNClassifier.regularized(verbose=0, random_state=random_state)


def default_global_classifier():
    """The view-level classifier of ``fusion="global"`` / ``"fused"``: standardised inputs and a
    multinomial logistic regression (C = 1), the most accurate of those compared on the real balls
    (docs/accuracy.md)."""
    from sklearn.linear_model import LogisticRegression
    from sklearn.pipeline import make_pipeline
    from sklearn.preprocessing import StandardScaler

    return make_pipeline(StandardScaler(), LogisticRegression(C=1.0, max_iter=5000))


# the rule of each Recognizer setting: checked when a Recognizer is fitted and when a saved one is loaded
PARAM_RULES = {
    "keypoints": (lambda v: v in KEYPOINT_DETECTORS, ", ".join(KEYPOINT_DETECTORS)),
    "descriptor": (lambda v: v in LOCAL_DESCRIPTORS, "a keypoint descriptor name (" + ", ".join(LOCAL_DESCRIPTORS) + ")"),
    "support_radius": (is_radius, f"a radius in [{MIN_RADIUS:g}, {MAX_RADIUS:g}] m"),
    "normal_radius": (is_radius, f"a radius in [{MIN_RADIUS:g}, {MAX_RADIUS:g}] m"),
    "keypoint_params": (lambda v: v is None or isinstance(v, dict), "null or an object"),
    "aggregate": (lambda v: v in ("mean_log_proba", "vote", "global"), "mean_log_proba, vote or global"),
    "voxel_leaf": (lambda v: v is None or is_radius(v), f"null or a leaf in [{MIN_RADIUS:g}, {MAX_RADIUS:g}] m"),
    "max_descriptors_per_view": (lambda v: v is None or is_count(v), "null or a count >= 1"),
    "max_descriptors": (lambda v: v is None or is_count(v), "null or a count >= 1"),
    "fusion": (lambda v: v in FUSIONS, "local, global or fused"),
    "global_descriptor": (lambda v: v is None or v in _global_names(), "a whole-view descriptor name"),
    "local_part": (lambda v: v is None or v == "auto" or any(v in d.part_columns() for d in LOCAL_DESCRIPTORS.values()),
                   "null, auto or a part of a keypoint descriptor"),
    "global_part": (lambda v: v is None or v == "auto" or any(v in d.part_columns() for d in _global_names().values()),
                    "null, auto or a part of a whole-view descriptor"),
    "fusion_weight": (lambda v: v == "auto" or (is_number(v) and 0 <= v <= 1), "auto or a number in [0, 1]"),
    "classifier_grid": (lambda v: v is None or v == "auto" or isinstance(v, dict), "null, auto or an object"),
    "unknown_threshold": (lambda v: v is None or v == "auto" or (is_number(v) and 0 <= v < 1),
                          "null, auto or a number in [0, 1)"),
    "proba_floor": (lambda v: is_number(v) and 0 < v < 1, "a number in (0, 1)"),
    "global_smoothing": (lambda v: is_number(v) and 0 <= v < 1, "a number in [0, 1)"),
    "calibration": (lambda v: v is None or v == "temperature", "null or \"temperature\""),
    "cascade": (lambda v: v is None or (is_number(v) and 0 <= v <= 1), "null or a number in [0, 1]"),
    "random_state": (lambda v: v is None or (isinstance(v, int) and not isinstance(v, bool)), "null or an integer"),
}


def _global_names():
    from .features import GLOBAL_DESCRIPTORS

    return GLOBAL_DESCRIPTORS

