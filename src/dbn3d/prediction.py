"""What a Recognizer says of a view: the one record that ``Recognizer.predict``'s label, ``dbn3d
predict``, ``dbn3d scene`` and ``evaluate`` are made of.

A view's label is a class, or ``"unknown"`` (:data:`dbn3d.pipeline.UNKNOWN`) for a view without
evidence or whose highest posterior is below the model's open-set threshold
(:meth:`dbn3d.Recognizer.rejection_threshold`); its confidence is the highest posterior; the record
says why a view is unknown.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from .pipeline import UNKNOWN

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


def predictions(model, proba, descriptions=None, min_confidence=None) -> list[Prediction]:
    """The :class:`Prediction` of each posterior row of ``model`` (a fitted Recognizer).

    Parameters
    ----------
    proba : ndarray of shape (n_views, n_classes)
        ``model``'s posteriors (NaN rows: no evidence).
    descriptions : list of Description, optional
        The views' descriptions: a view without evidence is then unknown with the reason its
        description gives.
    min_confidence : None, "auto" or float
        As :meth:`dbn3d.Recognizer.rejection_threshold`: None, the model's own threshold.
    """
    proba = np.asarray(proba, dtype=np.float64).reshape(-1, len(model.classes_))
    labels = model.labels_from_proba(proba, min_confidence)
    threshold = model.rejection_threshold(min_confidence)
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
            out.append(Prediction(UNKNOWN, top3[0][1], top3, f"its highest posterior, {top3[0][1]:.3f} ({top3[0][0]}), "
                                  f"is below the model's open-set threshold, {threshold:.3f}"))
        else:
            out.append(Prediction(str(labels[i]), top3[0][1], top3))
    return out
