"""The open-set rule: when a Recognizer answers ``"unknown"`` for a view.

One function, :func:`decide`, makes the labels ``Recognizer.predict``, ``dbn3d predict``,
``dbn3d scene``, the tracker and ``evaluate`` report, and says why a view is unknown. Where the
model's open-set threshold applies (:meth:`dbn3d.Recognizer.rejection_threshold`; not in the
closed set, ``min_confidence=0``) a view is unknown when

* its highest posterior is below the threshold, or
* its **silhouette is smaller than any training view of the class it would be given**: either of
  the two largest of its 2-98 % extents along its principal axes (metres) is below that class's
  smallest training view's (``smallest_view_``) divided by the model's size margin
  (``size_margin_``, fitted on held-out views as the threshold is: :func:`fit_size_margin`), or
* its **silhouette's proportions are outside the class's**: where the view's cloud is at hand (the
  views a model describes itself: ``predict``, ``scene``), the ratio of the two largest extents of
  its silhouette without its shadow points (:func:`dbn3d.features.whole.veil_free_silhouette`) is
  outside the range of that class's training views (``aspect_range_``) by more than the model's
  aspect margin (``aspect_margin_``: :func:`fit_aspect_margin`, on the held-out views' silhouettes
  from their descriptors).

The size test reads the whole-view descriptor's extents (a descriptor that holds them:
:meth:`dbn3d.features.GlobalDescriptor.silhouette`). Sensor noise and mixed depth pixels make a
real view larger than its object, hardly ever smaller; a view smaller than every view of a class
the model was taught is a fragment, a part cut off by the image border or by another object, or an
object of another category with that class's shape (a battery or a glue stick shaped like a
marker, a comb like a flashlight). Only the lower bound of the size is tested: the mixed pixels at a real
crop's rim make its extents larger than any training view of its class (docs/shipped-model.md,
Open set, measures both on real views); without its shadow points a real view's proportions are
its object's, and cables or a robot arm's pieces are longer or rounder than the class they are
taken for. The smallest extent is not tested either: how deep a view
is seen depends on the sensor (a real soda can's shiny side returns a strip of depth a generated
one does not).
"""

from __future__ import annotations

import numpy as np

from ._validation import is_number

__all__ = ["UNKNOWN", "MIN_SIZE_MARGIN", "SIZE_REASON", "THRESHOLD_REASON", "ASPECT_REASON", "rejection_threshold",
           "silhouettes", "class_smallest", "fit_size_margin", "class_aspects", "class_ranges", "fit_aspect_margin", "decide"]

UNKNOWN = "unknown"
# the smallest size margin: a view is too small for a class only when it falls 20 % or more short of every
# training view of it, however tight the held-out views put the margin (from the training objects' own videos,
# they understate how far a new view may fall short: a model of 6 real apples and balls, fitted with margin
# 1.0, would have called 11 of its 238 test views unknown for falling 0.1-11 % short)
MIN_SIZE_MARGIN = 1.25
# how the reason of each test begins (what a report counts them by)
THRESHOLD_REASON = "its highest posterior"
SIZE_REASON = "its silhouette"
ASPECT_REASON = "its proportions"


def rejection_threshold(model, min_confidence=None) -> float | None:
    """The posterior threshold the open set applies (``Recognizer.rejection_threshold``).

    Parameters
    ----------
    min_confidence : None, "auto" or float in [0, 1)
        None: the model's own (``unknown_threshold_``: the shipped model's is its calibrated
        threshold; a model trained with ``unknown_threshold=None`` has none). ``"auto"``: the
        threshold calibrated on the held-out training views (``calibrated_threshold_``). A
        number: that threshold (0: the closed set, a class for every classifiable view).
    """
    if min_confidence is None:
        return getattr(model, "unknown_threshold_", None)
    if isinstance(min_confidence, str) and min_confidence == "auto":
        threshold = getattr(model, "calibrated_threshold_", None)
        if threshold is None:
            raise ValueError("min_confidence='auto': this model has no calibrated threshold (trained without "
                             "a validation split); give a number")
        return float(threshold)
    if not (is_number(min_confidence) and 0 <= min_confidence < 1):
        raise ValueError(f"min_confidence must be None, 'auto' or a number in [0, 1), got {min_confidence!r}")
    return float(min_confidence)


def silhouettes(model, global_descriptors) -> np.ndarray | None:
    """(n, 2) the two largest extents (metres) of each view's whole-view descriptor of ``model``
    (NaN rows where a view has none); None for a model without whole-view descriptors, one whose
    descriptor holds no extents, or descriptors of another width than its descriptor's (numbers a
    user fitted the whole-view expert on that are not the descriptor it names)."""
    from .features import global_descriptor

    if global_descriptors is None or getattr(model, "fusion", "local") == "local":
        return None
    kind = global_descriptor(model.global_descriptor)
    G = np.asarray(global_descriptors)
    if G.ndim != 2 or G.shape[1] != kind.length:
        return None
    return kind.silhouette(G)


def class_smallest(sizes, labels, classes) -> np.ndarray | None:
    """(n_classes, 2) the smallest of each of the two silhouette extents over the views of each
    class (``sizes``: (n, 2) from :func:`silhouettes`; NaN for a class without a view that has them)."""
    if sizes is None:
        return None
    sizes, labels = np.asarray(sizes, dtype=np.float64), np.asarray(labels)
    out = np.full((len(classes), 2), np.nan)
    for k, c in enumerate(classes):
        rows = sizes[(labels == c) & np.isfinite(sizes).all(axis=1)]
        if len(rows):
            out[k] = rows.min(axis=0)
    return out


def fit_size_margin(smallest, sizes, truth, quantile: float) -> float | None:
    """The size margin that keeps all but a fraction ``quantile`` of held-out views of known
    classes: the (1 - ``quantile``) quantile, over the views, of the factor by which a view's
    silhouette is smaller than its true class's smallest training view (at least
    :data:`MIN_SIZE_MARGIN`).

    Parameters
    ----------
    smallest : ndarray of shape (n_classes, 2)
        :func:`class_smallest` of the training views (of the model the held-out views were not
        trained on).
    sizes : ndarray of shape (n, 2)
        The held-out views' silhouettes.
    truth : ndarray of shape (n,)
        Their true class columns.
    """
    if smallest is None or sizes is None or not len(truth):
        return None
    ratio = np.asarray(smallest, dtype=np.float64)[np.asarray(truth)] / np.asarray(sizes, dtype=np.float64)
    ok = np.isfinite(ratio).all(axis=1)
    if not ok.any():
        return None
    return max(MIN_SIZE_MARGIN, float(np.quantile(ratio[ok].max(axis=1), 1.0 - quantile)))


def class_ranges(sizes, labels, classes) -> tuple[np.ndarray | None, np.ndarray | None]:
    """:func:`class_smallest` and :func:`class_aspects` of the same views: what the size and the
    proportions tests compare a view with."""
    return class_smallest(sizes, labels, classes), class_aspects(sizes, labels, classes)


def class_aspects(sizes, labels, classes) -> np.ndarray | None:
    """(n_classes, 2) the lowest and highest ratio of the two silhouette extents (largest over
    second) over the views of each class (``sizes``: (n, 2) from :func:`silhouettes`; NaN for a
    class without a view that has them)."""
    if sizes is None:
        return None
    sizes, labels = np.asarray(sizes, dtype=np.float64), np.asarray(labels)
    with np.errstate(invalid="ignore", divide="ignore"):
        ratio = sizes[:, 0] / sizes[:, 1]
    out = np.full((len(classes), 2), np.nan)
    for k, c in enumerate(classes):
        rows = ratio[(labels == c) & np.isfinite(ratio)]
        if len(rows):
            out[k] = rows.min(), rows.max()
    return out


def _outside(aspects, sizes, columns) -> np.ndarray:
    """The factor by which each view's ratio of extents lies outside its class's range (<= 1 inside)."""
    sizes = np.asarray(sizes, dtype=np.float64)
    lo_hi = np.asarray(aspects, dtype=np.float64)[np.asarray(columns)]
    with np.errstate(invalid="ignore", divide="ignore"):
        ratio = sizes[:, 0] / sizes[:, 1]
        return np.maximum(ratio / lo_hi[:, 1], lo_hi[:, 0] / ratio)


def fit_aspect_margin(aspects, sizes, truth, quantile: float) -> float | None:
    """The aspect margin that keeps all but a fraction ``quantile`` of held-out views: the
    (1 - ``quantile``) quantile of the factor by which a view's ratio of extents lies outside its
    true class's range (:func:`class_aspects` of the training views), at least
    :data:`MIN_SIZE_MARGIN`."""
    if aspects is None or sizes is None or not len(truth):
        return None
    factor = _outside(aspects, sizes, truth)
    ok = np.isfinite(factor)
    if not ok.any():
        return None
    return max(MIN_SIZE_MARGIN, float(np.quantile(factor[ok], 1.0 - quantile)))


def decide(model, proba, min_confidence=None, global_descriptors=None,
           view_silhouettes=None) -> tuple[np.ndarray, list]:
    """The label of each posterior row of ``model`` and why it is unknown.

    Parameters
    ----------
    model : Recognizer, fitted
    proba : ndarray of shape (n_views, n_classes)
        Its posteriors (NaN rows: no evidence).
    min_confidence : None, "auto" or float
        As :meth:`dbn3d.Recognizer.rejection_threshold` (0: the closed set, neither test applies).
    global_descriptors : ndarray of shape (n_views, G), optional
        The views' whole-view descriptors: the size test needs them (without them only the
        posterior is tested).
    view_silhouettes : ndarray of shape (n_views, 2), optional
        The views' silhouettes without their shadow points (metres; NaN rows: not measured): the
        proportions test needs them.

    Returns
    -------
    labels : ndarray of shape (n_views,)
        A class, or :data:`UNKNOWN`.
    reasons : list of str or None
        Why a view is unknown: None for a view with a class, and for a view without evidence
        (its description says why).
    """
    classes = model.classes_
    proba = np.asarray(proba, dtype=np.float64).reshape(-1, len(classes))
    none = np.isnan(proba).any(axis=1)
    filled = np.where(np.isnan(proba), -1.0, proba)
    best, confidence = filled.argmax(axis=1), filled.max(axis=1)
    threshold = rejection_threshold(model, min_confidence)
    open_set = threshold is not None and threshold > 0
    low = ~none & (confidence < threshold) if open_set else np.zeros(len(proba), bool)
    small = np.zeros(len(proba), bool)
    margin, smallest = getattr(model, "size_margin_", None), getattr(model, "smallest_view_", None)
    sizes = silhouettes(model, global_descriptors) if open_set and margin and smallest is not None else None
    if sizes is not None:
        floor = np.asarray(smallest)[best] / margin
        with np.errstate(invalid="ignore"):
            small = ~none & ~low & (sizes < floor).any(axis=1)
    odd = np.zeros(len(proba), bool)
    a_margin, aspects = getattr(model, "aspect_margin_", None), getattr(model, "aspect_range_", None)
    if open_set and a_margin and aspects is not None and view_silhouettes is not None and len(proba):
        outside = _outside(aspects, np.asarray(view_silhouettes, dtype=np.float64).reshape(-1, 2), best)
        with np.errstate(invalid="ignore"):
            odd = ~none & ~low & ~small & (outside > a_margin)
    labels = np.empty(len(proba), dtype=object)
    labels[:] = classes[best] if len(proba) else []
    labels[none | low | small | odd] = UNKNOWN
    reasons = [None] * len(proba)
    for i in np.flatnonzero(low):
        reasons[i] = (f"{THRESHOLD_REASON}, {confidence[i]:.3f} ({classes[best[i]]}), is below the model's "
                      f"open-set threshold, {threshold:.3f}")
    for i in np.flatnonzero(small):
        a, b = sizes[i] * 100
        fa, fb = np.asarray(smallest)[best[i]] * 100
        reasons[i] = (f"{SIZE_REASON}, {a:.1f} x {b:.1f} cm, is smaller than the smallest {classes[best[i]]} the "
                      f"model was taught, {fa:.1f} x {fb:.1f} cm, by more than its size margin ({margin:.2f}x); "
                      f"highest posterior {confidence[i]:.3f}")
    for i in np.flatnonzero(odd):
        a, b = np.asarray(view_silhouettes, dtype=np.float64).reshape(-1, 2)[i] * 100
        lo, hi = np.asarray(aspects)[best[i]]
        reasons[i] = (f"{ASPECT_REASON}, {a:.1f} x {b:.1f} cm ({a / b:.2f}:1), are outside those of the "
                      f"{classes[best[i]]} the model was taught, {lo:.2f}-{hi:.2f}:1, by more than its aspect margin "
                      f"({a_margin:.2f}x); highest posterior {confidence[i]:.3f}")
    if not (none | low | small | odd).any():
        labels = labels.astype(classes.dtype)
    return labels, reasons
