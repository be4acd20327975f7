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

Given to :func:`dbn3d.scene.recognize_scene` (``tracker=``), a tracker also keeps the local
descriptors of each object's last keypoint pass: an object the whole view is unsure of, found
again where its track is, of about the same size (``KEYPOINT_SIZE_RATIO``), within
``keypoint_refresh`` frames of that pass, is fused from them and its fresh whole view instead of
being described again. Keypoints are most of a frame's cost; an object that has not moved has
the same keypoints up to sensor noise, and its label is the evidence of every frame anyway.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

__all__ = ["Track", "Tracker", "KEYPOINT_SIZE_RATIO", "GATE", "KEYPOINT_REFRESH"]

GATE = 0.05  # metres: the largest move of a still camera's object between two frames it is found in
KEYPOINT_REFRESH = 10  # frames an object's kept keypoint pass stands in for a new one

# an object found again with more than this many times (or less than 1 / this) the points of the
# view its kept descriptors came from has changed (a hand over it, a neighbour merged): described anew
KEYPOINT_SIZE_RATIO = 1.3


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
    description: object = field(default=None, repr=False)  # its last keypoint pass (a Description)
    described_at: int = -1  # the tracker's frame of that pass
    described_points: int = 0  # the points of the view it described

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
    keypoint_refresh : int, default=10
        With :func:`dbn3d.scene.recognize_scene` (``tracker=``): an object's kept local
        descriptors stand in for its keypoint pass for this many frames after it (0: every
        frame describes its unsure objects anew).
    """

    def __init__(self, gate: float = GATE, max_missed: int = 5, keypoint_refresh: int = KEYPOINT_REFRESH):
        if not (np.isfinite(gate) and gate > 0):
            raise ValueError(f"gate must be a positive number of metres, got {gate!r}")
        if int(max_missed) < 0:
            raise ValueError(f"max_missed must be >= 0, got {max_missed!r}")
        if int(keypoint_refresh) < 0:
            raise ValueError(f"keypoint_refresh must be >= 0 frames, got {keypoint_refresh!r}")
        self.gate, self.max_missed, self.keypoint_refresh = float(gate), int(max_missed), int(keypoint_refresh)
        self.tracks: list[Track] = []
        self._next = 1
        self._frame = 0  # frames updated so far

    def _assign(self, c: np.ndarray) -> list:
        """The live track each centroid of ``c`` (n, 3) continues, or None (one object a track,
        nearest pairs first, within the gate)."""
        from scipy.optimize import linear_sum_assignment

        assigned: list[Track | None] = [None] * len(c)
        live = self.tracks
        if live and len(c):
            cost = np.linalg.norm(np.stack([t.centroid for t in live])[:, None, :] - c[None], axis=2)
            rows, cols = linear_sum_assignment(np.where(cost <= self.gate, cost, 1e6))
            for r, k in zip(rows, cols, strict=True):
                if cost[r, k] <= self.gate:
                    assigned[k] = live[r]
        return assigned

    def known_descriptions(self, centroids, n_points) -> dict:
        """The kept keypoint pass of each object that continues a track and may reuse it (see
        the module docstring): ``{object index: Description}``, for the next :meth:`update`."""
        c = np.asarray(centroids, dtype=np.float64).reshape(-1, 3)
        out = {}
        for k, t in enumerate(self._assign(c)):
            if (t is not None and t.description is not None and self._frame + 1 - t.described_at <= self.keypoint_refresh
                    and 1 / KEYPOINT_SIZE_RATIO <= n_points[k] / max(t.described_points, 1) <= KEYPOINT_SIZE_RATIO):
                out[k] = t.description
        return out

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
        c = np.asarray(centroids, dtype=np.float64).reshape(-1, 3)
        p = np.asarray(posteriors, dtype=np.float64)
        p = p.reshape(len(c), -1) if len(c) else p.reshape(0, p.shape[-1] if p.ndim > 1 else 0)
        self._frame += 1
        assigned = self._assign(c)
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
            if o.description is not None and not o.keypoints_reused:  # a fresh keypoint pass: kept
                t.description, t.described_at, t.described_points = o.description, self._frame, o.n_points
            p = t.posterior()
            if p is None:
                o.track = {"id": t.id, "label": "unknown", "confidence": 0.0, "frames": 0}
                continue
            G = None if o.global_descriptor is None else o.global_descriptor[None]  # its size in this frame
            S = None if o.silhouette is None else np.asarray(o.silhouette)[None]
            label = str(model.labels_from_proba(p[None], min_confidence, G, S)[0])
            o.track = {"id": t.id, "label": label, "confidence": round(float(p.max()), 4), "frames": t.frames}
        return result
