"""Each object found labelled and located, and the annotated picture of a frame."""

from __future__ import annotations

import time

import numpy as np

from .._arrays import column_max, column_mean, column_min
from ..fusion import cascade_proba
from ..orientation import turn_up
from ..prediction import predictions
from ..render import draw_boxes
from .segment import distance_from_camera, plane_basis, segment_scene
from .types import SceneFrame, SceneObject, SceneParams, SceneResult, box_json


def _oriented_box(xyz, normal, basis):
    """A box whose third axis is the table normal and whose first two are the footprint's
    principal axes: (centre (3,), axes (3, 3) rows, size (3,)). ``basis``: two unit vectors
    spanning the table's plane (:func:`plane_basis` of ``normal``)."""
    pts = xyz.astype(np.float64)
    e1, e2 = basis
    uv = np.c_[pts @ e1, pts @ e2]
    uv_c = uv - column_mean(uv)
    cov = uv_c.T @ uv_c / max(len(uv_c) - 1, 1)
    evals, evecs = np.linalg.eigh(cov)
    major = evecs[:, 1]
    a1 = major[0] * e1 + major[1] * e2
    a1 /= np.linalg.norm(a1)
    a2 = np.cross(normal, a1)
    axes = np.stack([a1, a2, normal])
    local = pts @ axes.T
    lo, hi = column_min(local), column_max(local)
    return ((lo + hi) / 2) @ axes, axes, hi - lo


def recognize_scene(frame: SceneFrame, model, *, instance_model=None, params: SceneParams = SceneParams(),
                    tracker=None) -> SceneResult:
    """Segment ``frame`` and label every object with ``model`` (a fitted :class:`dbn3d.Recognizer`).

    ``instance_model``, when given, adds each object's instance (and its confidence). The objects
    are described turned to the frame's camera's up (given, or read: :func:`dbn3d.orientation.camera_up`;
    the result's ``up_from`` says which), as the Washington views are; their centroids and boxes stay
    in the frame's axes.

    ``tracker`` (a :class:`dbn3d.tracking.Tracker` of the frames so far, in order) follows the
    objects (each object's ``track``) and lends each object it holds the local descriptors of its
    last keypoint pass (``keypoints_reused``): see :mod:`dbn3d.tracking`.
    """
    t0 = time.perf_counter()
    seconds, rejected = {}, []
    plane, groups = segment_scene(frame, params, seconds=seconds, not_objects=rejected)
    seconds["segment"] = time.perf_counter() - t0
    cloud = frame.cloud
    selected = [cloud.select(g) for g in groups]
    clouds = [turn_up(c, frame.up) for c in selected]
    centroids = [column_mean(c.xyz) for c in selected]
    known = tracker.known_descriptions(centroids, [len(g) for g in groups]) if tracker is not None else {}
    proba, descs, keypoints = cascade_proba(model, clouds, params.cascade_of(model), seconds=seconds,
                                             known=known)
    inst_proba = None
    if instance_model is not None and clouds:
        t = time.perf_counter()
        inst_proba = instance_model.predict_proba(clouds)
        seconds["instance"] = time.perf_counter() - t
    said = predictions(model, proba, descs, params.min_confidence) if clouds else []
    objects, basis = [], plane_basis(plane[0])
    for i, g in enumerate(groups):
        box_c, box_axes, box_size = _oriented_box(selected[i].xyz, plane[0], basis)
        obj = SceneObject(said[i].label, said[i].confidence or 0.0, said[i].top3, len(g), centroids[i], box_c,
                          box_axes, box_size, _image_box(cloud, g), g, posterior=proba[i], keypoints=bool(keypoints[i]),
                          keypoints_reused=bool(descs[i].reused),
                          description=descs[i] if keypoints[i] and tracker is not None else None,
                          global_descriptor=descs[i].global_descriptor, silhouette=descs[i].silhouette,
                          reason=said[i].reason)
        if inst_proba is not None and not np.isnan(inst_proba[i]).any():
            j = int(np.argmax(inst_proba[i]))
            obj.instance = str(instance_model.classes_[j])
            obj.instance_confidence = float(inst_proba[i, j])
        objects.append(obj)
    seconds["total"] = time.perf_counter() - t0
    not_objects = []
    for g, reason in rejected:
        entry = {"reason": reason, "n_points": int(len(g)),
                 "centroid_m": [round(float(v), 4) for v in column_mean(cloud.xyz, g)]}
        box = _image_box(cloud, g)
        if box is not None:
            entry["box_2d"] = box_json(box)
        not_objects.append(entry)
    result = SceneResult(frame.path, objects, plane, seconds, frame.size, not_objects, frame.up,
                         None if frame.up is None else frame.up_from or "given")
    if tracker is not None:
        tracker.follow(result, model, params.min_confidence)
    return result


def _image_box(cloud, indices) -> tuple[int, int, int, int] | None:
    """The image box (top, bottom, left, right; 1-based, inclusive) of points of an organised frame."""
    if cloud.pixels is None:
        return None
    px = cloud.pixels[indices]
    return int(px[:, 1].min()) + 1, int(px[:, 1].max()) + 1, int(px[:, 0].min()) + 1, int(px[:, 0].max()) + 1


# ---------------------------------------------------------------------------- picture
def annotate(frame: SceneFrame, result: SceneResult, *, truth=None) -> np.ndarray:
    """The frame's colour image (or its depth as grey) with each object's box, label and confidence.

    ``truth`` (a list of :class:`dbn3d.datasets.scenes.SceneBox`) is drawn in thin white.
    Returns an (H, W, 3) uint8 image.
    """
    if frame.size is None:
        raise ValueError("annotate: the frame is not an image (an unorganised cloud)")
    w, h = frame.size
    if frame.image is not None:
        img = frame.image
    else:
        img = np.zeros((h, w, 3), np.uint8)
        px = frame.cloud.pixels
        r = distance_from_camera(frame.cloud.xyz)
        grey = np.clip(255 - (r - r.min()) / max(np.ptp(r), 1e-6) * 200, 0, 255).astype(np.uint8)
        img[px[:, 1], px[:, 0]] = grey[:, None]
    boxes = [(*obj.image_box, f"{obj.label} {obj.confidence:.2f}", None if obj.label == "unknown" else obj.label)
             for obj in result.objects if obj.image_box is not None]
    return draw_boxes(img, boxes, thin=[(b.top, b.bottom, b.left, b.right) for b in truth or []])
