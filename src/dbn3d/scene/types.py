"""What the scene step reads and returns: its settings, a frame, an object found, a frame's result."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..cloud import PointCloud
from ..fusion import CASCADE_CONFIDENCE

UP_WASHINGTON = (0.0, 0.0, 1.0)  # the camera's up in the Washington axes (y forward, z up)
MAX_STRIDE = 8  # the largest SceneParams.stride (and dbn3d scene --stride) accepted


@dataclass(frozen=True)
class SceneParams:
    """Settings of the scene step (lengths in metres, angles in degrees).

    Parameters
    ----------
    plane_threshold : float
        RANSAC inlier distance of the support plane.
    max_tilt : float
        Largest angle between the support plane's normal (oriented to the camera) and the
        camera's up, when known. A wall facing the camera points away from up and never passes.
    min_height, max_height : float
        Objects are the points this far above the plane (the lowest ``min_height`` is the table's
        own noise).
    cluster_tolerance : float
        Euclidean clustering distance.
    edge_jump : float
        Relative depth jump between image neighbours that separates two touching objects
        (0 disables the split).
    min_points : int
        Smallest object (points); smaller clusters are dropped.
    max_extent : float
        Clusters larger than this along any axis are not objects (the table's edge, a wall).
    max_base_height : float
        Objects stand on the table: a cluster whose base (the 2nd percentile of its points'
        heights above the plane) is higher than this is held above it (a robot arm, a shelf, a
        window sill behind the table) and is not an object. An object partly hidden behind
        another keeps some of its base in view.
    table_margin : float
        The table's outline is grown by this much (objects at the image border overhang the
        visible table).
    min_on_table : float in [0, 1]
        Objects stand on the table: a cluster of which less than this fraction of the points lies
        over the table's visible outline (the convex hull of the plane's inliers, not grown)
        stands at or beyond its far edge (a window sill, a wall, a shelf behind the table) and is
        not an object. 0 keeps every cluster the grown outline holds.
    max_depth : float
        Points farther than this from the camera are ignored.
    max_object_distance : float
        A cluster whose centroid is farther than this from the camera is beyond the working
        range of a model of object views and is not an object (the legs of a chair across the
        room). At 1.8 m a Kinect pixel (f = 570 px) is 3.2 mm across, coarser than the finest
        keypoint scale (3 mm), and its depth error, growing with the square of the distance
        (Khoshelham and Elberink 2012), over three times that of a Washington view taken about a
        metre away; the RGB-D Scenes tables' objects stand 0.7-1.3 m from the camera, the
        generated scenes' within 1.8 m.
    min_confidence : None, "auto" or float in [0, 1)
        The open-set threshold: below it an object is labelled ``"unknown"``. None: the model's
        own (:meth:`dbn3d.Recognizer.rejection_threshold`, the rule ``predict`` applies too).
    cascade : "model", float in [0, 1] or None
        A fused model answers an object whose whole-view posterior reaches this without its
        keypoints (:func:`dbn3d.fusion.cascade_proba`); 0: every object by its whole view alone,
        None: every object's keypoints are consulted. ``"model"``: the model's own
        (:attr:`dbn3d.Recognizer.cascade`, 0.95 unless it was made with another; the shipped
        model's is 0).
    plane_iterations, seed : int
        RANSAC hypotheses and seed.
    stride : int
        An image frame is segmented on every ``stride``-th pixel of each row and column (1: every
        pixel); its objects keep every point of their pixels (:func:`dbn3d.scene.segment_scene`).
    """

    plane_threshold: float = 0.012
    max_tilt: float = 75.0
    min_height: float = 0.008
    max_height: float = 0.5
    cluster_tolerance: float = 0.02
    edge_jump: float = 0.03
    min_points: int = 300
    max_extent: float = 0.6
    max_base_height: float = 0.05
    table_margin: float = 0.05
    min_on_table: float = 0.75
    max_depth: float = 3.0
    max_object_distance: float = 1.8
    min_confidence: float | str | None = None
    cascade: float | str | None = "model"
    plane_iterations: int = 300
    seed: int = 0
    stride: int = 2

    def __post_init__(self):
        for name in ("plane_threshold", "min_height", "max_height", "cluster_tolerance", "max_extent", "max_depth",
                     "table_margin", "max_base_height", "max_object_distance"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and np.isfinite(v) and v > 0):
                raise ValueError(f"SceneParams: {name} must be a positive number of metres, got {v!r}")
        if not 0 < self.max_tilt <= 90:
            raise ValueError(f"SceneParams: max_tilt must be in (0, 90] degrees, got {self.max_tilt!r}")
        if not (isinstance(self.min_on_table, (int, float)) and 0 <= self.min_on_table <= 1):
            raise ValueError(f"SceneParams: min_on_table must be a fraction in [0, 1], got {self.min_on_table!r}")
        if not 0 <= self.edge_jump < 1:
            raise ValueError(f"SceneParams: edge_jump must be in [0, 1), got {self.edge_jump!r}")
        m = self.min_confidence
        if not (m is None or m == "auto" or (isinstance(m, (int, float)) and 0 <= m < 1)):
            raise ValueError(f"SceneParams: min_confidence must be None, 'auto' or a number in [0, 1), got {m!r}")
        c = self.cascade
        if not (c is None or c == "model" or (isinstance(c, (int, float)) and 0 <= c <= 1)):
            raise ValueError(f"SceneParams: cascade must be 'model', None or a number in [0, 1], got {c!r}")
        if self.min_height >= self.max_height:
            raise ValueError("SceneParams: min_height must be below max_height")
        if int(self.min_points) < 3 or int(self.plane_iterations) < 1:
            raise ValueError("SceneParams: min_points must be >= 3 and plane_iterations >= 1")
        if not (isinstance(self.stride, int) and 1 <= self.stride <= MAX_STRIDE):
            raise ValueError(f"SceneParams: stride must be a whole number of pixels from 1 to {MAX_STRIDE}, "
                             f"got {self.stride!r}")

    def cascade_of(self, model) -> float | None:
        """The cascade confidence in use with ``model``: ``cascade``, or for ``"model"`` the model's
        own (a Recognizer's ``cascade``)."""
        return getattr(model, "cascade", CASCADE_CONFIDENCE) if self.cascade == "model" else self.cascade


@dataclass
class SceneFrame:
    """One frame to segment.

    Attributes
    ----------
    cloud : PointCloud
        The frame's finite points (metres), with ``pixels`` when the frame is an image.
    image : ndarray of shape (H, W, 3), uint8, or None
        The colour image (for the annotated picture), when the frame has one.
    size : (int, int) or None
        Image width and height in pixels of an organised frame.
    up : ndarray of shape (3,) or None
        The camera's up direction in the cloud's axes, when known.
    path : str
        The file the frame was read from (named in errors).
    up_from : str or None
        Where ``up`` came from when the frame was not given it (:func:`dbn3d.orientation.camera_up`):
        ``"image"`` (read from an image frame's rows) or ``"axes"`` (the convention the place of its
        points shows).
    """

    cloud: PointCloud
    image: np.ndarray | None
    size: tuple[int, int] | None
    up: np.ndarray | None
    path: str
    up_from: str | None = None


@dataclass
class SceneObject:
    """One object found in a frame (see the module docstring for the fields' meaning)."""

    label: str
    confidence: float
    top3: list
    n_points: int
    centroid: np.ndarray
    box_centre: np.ndarray
    box_axes: np.ndarray
    box_size: np.ndarray
    image_box: tuple[int, int, int, int] | None
    indices: np.ndarray = field(repr=False)
    instance: str | None = None
    instance_confidence: float | None = None
    posterior: np.ndarray | None = field(default=None, repr=False)  # (n_classes,) the model's; NaN: none
    track: dict | None = None  # {"id", "label", "confidence", "frames"} when a Tracker follows it
    keypoints: bool = True  # whether its keypoints were consulted (SceneParams.cascade)
    keypoints_reused: bool = False  # consulted from its track's earlier frame (recognize_scene's tracker)
    description: object = field(default=None, repr=False)  # its keypoint pass (a Description) for a tracker
    global_descriptor: np.ndarray | None = field(default=None, repr=False)  # its whole view (the open set's size test)
    silhouette: np.ndarray | None = field(default=None, repr=False)  # (2,) without shadow points (its proportions test)
    reason: str | None = None  # why it is "unknown" (dbn3d.prediction.Prediction.reason)

    def to_json(self) -> dict:
        out = {"label": self.label, "confidence": round(float(self.confidence), 4),
               "top3": [[c, round(float(p), 4)] for c, p in self.top3], "n_points": int(self.n_points),
               "keypoints": bool(self.keypoints),
               **({"keypoints_reused": True} if self.keypoints_reused else {}),
               "centroid_m": [round(float(v), 4) for v in self.centroid],
               "box_3d": {"centre_m": [round(float(v), 4) for v in self.box_centre],
                          "axes": [[round(float(v), 5) for v in a] for a in self.box_axes],
                          "size_m": [round(float(v), 4) for v in self.box_size]}}
        if self.image_box is not None:
            out["box_2d"] = box_json(self.image_box)
        if self.instance is not None:
            out["instance"] = self.instance
            out["instance_confidence"] = round(float(self.instance_confidence), 4)
        if self.reason is not None:
            out["reason"] = self.reason
        if self.track is not None:
            out["track"] = self.track
        return out


@dataclass
class SceneResult:
    """Everything the scene step found in one frame."""

    path: str
    objects: list[SceneObject]
    plane: tuple[np.ndarray, float]
    seconds: dict
    size: tuple[int, int] | None = None
    not_objects: list[dict] = field(default_factory=list)  # clusters that are not objects, each with its reason
    up: np.ndarray | None = None  # (3,) the camera's up its objects were turned by (None: not turned)
    up_from: str | None = None  # "given", or where it was read (SceneFrame.up_from: "image", "axes")

    def to_json(self) -> dict:
        normal, d = self.plane
        out = {"frame": self.path, "image_size": None if self.size is None else list(self.size),
               "plane": {"normal": [round(float(v), 5) for v in normal], "d_m": round(float(d), 5)}}
        if self.up is not None:
            out["camera_up"] = {"direction": [round(float(v), 5) for v in self.up], "from": self.up_from}
        return {**out, "objects": [o.to_json() for o in self.objects], "not_objects": self.not_objects,
                "seconds": {k: round(float(v), 4) for k, v in self.seconds.items()}}


def box_json(box) -> dict:
    """An image box (top, bottom, left, right) as JSON: ``{"top": .., "bottom": .., "left": .., "right": ..}``."""
    return dict(zip(("top", "bottom", "left", "right"), (int(v) for v in box), strict=True))
