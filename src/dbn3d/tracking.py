"""Objects followed from frame to frame of a still camera, each label the evidence of every frame.

A robot looking at a table sees the same objects in frame after frame, each time through new
sensor noise: one frame's label is one noisy vote. :class:`Tracker` gives each object of
:func:`dbn3d.scene.recognize_scene`'s results an id that it keeps while it stays where it was
(its centroid within ``gate`` metres of the track's last one; one object a track, the nearest
pairs first by an optimal assignment), and a label from the mean log-posterior of all the frames
it was seen in (the product of the frames' posteriors, renormalised, the geometric mean: frames
treated as experts, as the keypoints of one view are), passed through the model's open-set rule
(:meth:`dbn3d.Recognizer.labels_from_proba`). The centroids are the camera's coordinates: the
camera must not move (tf-transformed clouds of a moving camera may be given instead).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

__all__ = ["Track", "Tracker"]


@dataclass
class Track:
    """One object followed across frames."""

    id: int
    centroid: np.ndarray  # (3,) metres, where it was last seen
    log_sum: np.ndarray | None = None  # (n_classes,) sum of log-posteriors of the frames with evidence
    frames: int = 0  # frames whose posterior it holds
    seen: int = 0  # frames it was found in
    missed: int = 0  # frames since it was last found
    history: list = field(default_factory=list, repr=False)  # the single-frame labels

    def posterior(self) -> np.ndarray | None:
        """The mean log-posterior of its frames, renormalised; None before any evidence."""
        if not self.frames:
            return None
        z = self.log_sum / self.frames
        p = np.exp(z - z.max())
        return p / p.sum()


class Tracker:
    """Nearest-centroid tracking of a still camera's objects (see the module docstring).

    Parameters
    ----------
    gate : float, default=0.05
        Largest move (metres) of an object's centroid between two frames it is found in.
    max_missed : int, default=5
        Frames a track may go unseen (an occlusion, a missed segmentation) before it ends.
    """

    def __init__(self, gate: float = 0.05, max_missed: int = 5):
        if not (np.isfinite(gate) and gate > 0):
            raise ValueError(f"gate must be a positive number of metres, got {gate!r}")
        if int(max_missed) < 0:
            raise ValueError(f"max_missed must be >= 0, got {max_missed!r}")
        self.gate, self.max_missed = float(gate), int(max_missed)
        self.tracks: list[Track] = []
        self._next = 1

    def update(self, centroids, posteriors) -> list[Track]:
        """Add one frame's objects; returns the track of each, in their order.

        Parameters
        ----------
        centroids : array-like of shape (n_objects, 3)
            Metres, the camera's axes.
        posteriors : array-like of shape (n_objects, n_classes)
            Each object's posterior in this frame; a NaN row (no evidence) moves its track
            without changing its label.
        """
        from scipy.optimize import linear_sum_assignment

        c = np.asarray(centroids, dtype=np.float64).reshape(-1, 3)
        p = np.asarray(posteriors, dtype=np.float64)
        p = p.reshape(len(c), -1) if len(c) else p.reshape(0, p.shape[-1] if p.ndim > 1 else 0)
        assigned: list[Track | None] = [None] * len(c)
        live = self.tracks
        if live and len(c):
            cost = np.linalg.norm(np.stack([t.centroid for t in live])[:, None, :] - c[None], axis=2)
            rows, cols = linear_sum_assignment(np.where(cost <= self.gate, cost, 1e6))
            for r, k in zip(rows, cols, strict=True):
                if cost[r, k] <= self.gate:
                    assigned[k] = live[r]
        for k in range(len(c)):
            if assigned[k] is None:
                assigned[k] = Track(self._next, c[k])
                self._next += 1
                self.tracks.append(assigned[k])
        found = {id(t) for t in assigned}
        for t in self.tracks:
            if id(t) not in found:
                t.missed += 1
        for k, t in enumerate(assigned):
            t.centroid, t.missed, t.seen = c[k], 0, t.seen + 1
            if np.isfinite(p[k]).all():
                log_p = np.log(np.clip(p[k], 1e-12, 1.0))
                t.log_sum = log_p if t.log_sum is None else t.log_sum + log_p
                t.frames += 1
        self.tracks = [t for t in self.tracks if t.missed <= self.max_missed]
        return assigned

    def follow(self, result, model, min_confidence=None):
        """:meth:`update` with the objects of one :class:`~dbn3d.scene.SceneResult` (in place: each
        object's ``track`` becomes ``{"id", "label", "confidence", "frames"}``, its label through
        ``model``'s open-set rule, :meth:`dbn3d.Recognizer.labels_from_proba`); returns ``result``."""
        n_classes = len(model.classes_)
        post = [o.posterior if o.posterior is not None else np.full(n_classes, np.nan) for o in result.objects]
        tracks = self.update(np.reshape([o.centroid for o in result.objects], (-1, 3)),
                             np.reshape(post, (len(post), n_classes)))
        for o, t in zip(result.objects, tracks, strict=True):
            t.history.append(o.label)
            p = t.posterior()
            if p is None:
                o.track = {"id": t.id, "label": "unknown", "confidence": 0.0, "frames": 0}
                continue
            label = str(model.labels_from_proba(p[None], min_confidence)[0])
            o.track = {"id": t.id, "label": label, "confidence": round(float(p.max()), 4), "frames": t.frames}
        return result
