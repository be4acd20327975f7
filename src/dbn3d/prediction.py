"""What a Recognizer says of a view: the one record that ``Recognizer.predict``'s label, ``dbn3d
predict``, ``dbn3d scene`` and ``evaluate`` are made of.

A view's label is a class, or ``"unknown"`` (:data:`dbn3d.openset.UNKNOWN`) for a view without
evidence or that the model's open-set rule rejects (:func:`dbn3d.openset.decide`: a highest
posterior below the threshold, or a view smaller than any the model was taught); its confidence
is the highest posterior; the record says why a view is unknown.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from .description import view_silhouettes
from .openset import UNKNOWN, decide

__all__ = ["Prediction", "predictions"]


class Prediction(NamedTuple):
    """One view's answer.

    Attributes
    ----------
    label : str
        A class of the model, or ``"unknown"``.
    confidence : float or None
        The highest posterior; None for a view without evidence.
    top3 : list of (str, float)
        The three most probable classes with their posteriors, most probable first ([] without
        evidence).
    reason : str or None
        Why the label is ``"unknown"`` (None otherwise).
    """

    label: str
    confidence: float | None
    top3: list
    reason: str | None = None

    def to_json(self) -> dict:
        """``label``, ``confidence`` (rounded to 4 places), ``top3`` and, for an unknown view, ``reason``."""
        out = {"label": self.label, "confidence": None if self.confidence is None else round(self.confidence, 4),
               "top3": [[c, round(p, 4)] for c, p in self.top3]}
        if self.reason is not None:
            out["reason"] = self.reason
        return out


def predictions(model, proba, descriptions=None, min_confidence=None, global_descriptors=None) -> list[Prediction]:
    """The :class:`Prediction` of each posterior row of ``model`` (a fitted Recognizer), by the
    open-set rule (:func:`dbn3d.openset.decide`).

    Parameters
    ----------
    proba : ndarray of shape (n_views, n_classes)
        ``model``'s posteriors (NaN rows: no evidence).
    descriptions : list of Description, optional
        The views' descriptions: a view without evidence is then unknown with the reason its
        description gives, their whole-view descriptors are the size test's and their
        silhouettes the proportions test's.
    min_confidence : None, "auto" or float
        As :meth:`dbn3d.Recognizer.rejection_threshold`: None, the model's own threshold.
    global_descriptors : ndarray of shape (n_views, G), optional
        The views' whole-view descriptors, when no ``descriptions`` are given.
    """
    proba = np.asarray(proba, dtype=np.float64).reshape(-1, len(model.classes_))
    if global_descriptors is None and descriptions and all(d.global_descriptor is not None for d in descriptions):
        global_descriptors = np.stack([d.global_descriptor for d in descriptions])
    labels, reasons = decide(model, proba, min_confidence, global_descriptors,
                             None if not descriptions else view_silhouettes(descriptions))
    out = []
    for i, row in enumerate(proba):
        top3 = model.top_classes(row)
        if not top3:
            d = descriptions[i] if descriptions is not None else None
            reason = (d.reason if d is not None else None) or "no evidence"
            if d is not None and d.n_keypoints and d.global_descriptor is not None:  # fused: no whole view either
                reason += "; nor a whole-view descriptor"
            out.append(Prediction(UNKNOWN, None, [], reason))
        elif labels[i] == UNKNOWN:
            out.append(Prediction(UNKNOWN, top3[0][1], top3, reasons[i]))
        else:
            out.append(Prediction(str(labels[i]), top3[0][1], top3))
    return out
