"""Scenes: find, recognise and locate every object on a table in one RGB-D frame.

The tabletop pipeline of PCL's tutorials and of Lai et al.'s RGB-D Scenes work, in four steps:

1. **Support plane** -- RANSAC over a subsample of the frame (:func:`dbn3d.filters.fit_plane_ransac`),
   restricted to planes whose normal lies within ``max_tilt`` of the camera's up direction when it
   is known (PCL's ``SACMODEL_PERPENDICULAR_PLANE`` with ``setAxis``/``setEpsAngle``), then refined on
   all inliers. The table is the plane inliers' largest connected part; its convex hull bounds
   the objects (PCL's ``ExtractPolygonalPrismData``).
2. **Objects above it** -- points ``min_height``..``max_height`` metres above the plane whose
   foot lies inside the hull, grouped by Euclidean clustering (``cluster_tolerance``, on the shared
   :class:`dbn3d.search.RadiusSearch`; PCL's ``EuclideanClusterExtraction``). A cluster larger
   than ``max_extent``, or whose base is over ``max_base_height`` above the table (held above it:
   a robot arm, a shelf), is not an object; the result lists it under ``not_objects`` with its reason.
3. **Touching objects split at depth edges** -- in an organised frame each cluster is cut where
   image neighbours jump in depth by more than ``edge_jump`` (relative to their depth), the
   edge the depth image shows between an object and one behind it; parts of at least
   ``min_points`` become objects, crumbs go back to the nearest part.
4. **Per object** -- the category model (and optionally an instance model) labels the object's
   cloud; the result holds label, confidence, top-3, point count, 3D centroid and oriented box
   (metres, frame axes: the box's third axis is the table normal), and the 2D image box in
   pixels (top, bottom, left, right; 1-based and inclusive, as RGB-D Scenes stores them).
   ``"unknown"`` where the model's confidence is below its open-set threshold (or ``min_confidence``).

Frames are read by :func:`read_frame`: an RGB-D Scenes or Washington full frame (``X.png`` +
``X_depth.png``, depth in mm, Kinect v1 intrinsics unless others are given; the Washington axes
y forward, z up), or a PCD/PLY file (organised or not; in its own axes). A camera's own images
(a ROS ``16UC1`` / ``32FC1`` depth image, a RealSense or Azure Kinect frame) become a frame by
:func:`frame_from_rgbd`, with that camera's intrinsics.
"""

from __future__ import annotations

import os
import time
import zlib
from dataclasses import dataclass, field
from pathlib import Path

import numba as nb
import numpy as np

from .cloud import PointCloud, as_cloud
from .errors import CloudFormatError, SceneError
from .filters import euclidean_clusters
from .io import read_cloud
from .io.pcd import read_pcd_header
from .io.rgbd import KINECT_CENTER, KINECT_FOCAL, depth_to_cloud, read_image
from .search import find_root

__all__ = ["SceneError", "SceneFrame", "SceneParams", "SceneObject", "SceneResult", "read_frame", "frame_from_rgbd",
           "find_support_plane", "segment_scene", "recognize_scene", "annotate", "frame_paths", "UP_WASHINGTON"]

UP_WASHINGTON = (0.0, 0.0, 1.0)  # the camera's up in the Washington axes (y forward, z up)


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
    max_depth : float
        Points farther than this from the camera are ignored.
    min_confidence : None, "auto" or float in [0, 1)
        The open-set threshold: below it an object is labelled ``"unknown"``. None: the model's
        own (:meth:`dbn3d.Recognizer.rejection_threshold`, the rule ``predict`` applies too).
    plane_iterations, seed : int
        RANSAC hypotheses and seed.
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
    max_depth: float = 3.0
    min_confidence: float | str | None = None
    plane_iterations: int = 300
    seed: int = 0

    def __post_init__(self):
        for name in ("plane_threshold", "min_height", "max_height", "cluster_tolerance", "max_extent", "max_depth",
                     "table_margin", "max_base_height"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and np.isfinite(v) and v > 0):
                raise ValueError(f"SceneParams: {name} must be a positive number of metres, got {v!r}")
        if not 0 < self.max_tilt <= 90:
            raise ValueError(f"SceneParams: max_tilt must be in (0, 90] degrees, got {self.max_tilt!r}")
        if not 0 <= self.edge_jump < 1:
            raise ValueError(f"SceneParams: edge_jump must be in [0, 1), got {self.edge_jump!r}")
        m = self.min_confidence
        if not (m is None or m == "auto" or (isinstance(m, (int, float)) and 0 <= m < 1)):
            raise ValueError(f"SceneParams: min_confidence must be None, 'auto' or a number in [0, 1), got {m!r}")
        if self.min_height >= self.max_height:
            raise ValueError("SceneParams: min_height must be below max_height")
        if int(self.min_points) < 3 or int(self.plane_iterations) < 1:
            raise ValueError("SceneParams: min_points must be >= 3 and plane_iterations >= 1")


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
    """

    cloud: PointCloud
    image: np.ndarray | None
    size: tuple[int, int] | None
    up: np.ndarray | None
    path: str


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

    def to_json(self) -> dict:
        out = {"label": self.label, "confidence": round(float(self.confidence), 4),
               "top3": [[c, round(float(p), 4)] for c, p in self.top3], "n_points": int(self.n_points),
               "centroid_m": [round(float(v), 4) for v in self.centroid],
               "box_3d": {"centre_m": [round(float(v), 4) for v in self.box_centre],
                          "axes": [[round(float(v), 5) for v in a] for a in self.box_axes],
                          "size_m": [round(float(v), 4) for v in self.box_size]}}
        if self.image_box is not None:
            out["box_2d"] = _box_json(self.image_box)
        if self.instance is not None:
            out["instance"] = self.instance
            out["instance_confidence"] = round(float(self.instance_confidence), 4)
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

    def to_json(self) -> dict:
        normal, d = self.plane
        return {"frame": self.path, "image_size": None if self.size is None else list(self.size),
                "plane": {"normal": [round(float(v), 5) for v in normal], "d_m": round(float(d), 5)},
                "objects": [o.to_json() for o in self.objects], "not_objects": self.not_objects,
                "seconds": {k: round(float(v), 4) for k, v in self.seconds.items()}}


# ------------------------------------------------------------------------------ reading
def frame_paths(path: str | os.PathLike) -> tuple[Path, Path]:
    """The colour and depth images of an image frame given by either (``X.png`` / ``X_depth.png``)."""
    p = Path(path)
    stem = p.name[:-len(p.suffix)]
    if stem.endswith("_depth"):
        return p.with_name(stem[:-len("_depth")] + p.suffix), p
    return p, p.with_name(stem + "_depth" + p.suffix)


def _intrinsics(intrinsics, width: int, height: int) -> tuple[float, float, float, float]:
    """(fx, fy, cx, cy) in pixels; None: Kinect v1's (the Washington and RGB-D Scenes camera),
    scaled to a frame of another resolution."""
    if intrinsics is None:
        sx, sy = width / 640.0, height / 480.0
        return KINECT_FOCAL * sx, KINECT_FOCAL * sx, KINECT_CENTER[0] * sx, KINECT_CENTER[1] * sy
    try:
        values = tuple(float(v) for v in intrinsics)
    except (TypeError, ValueError):
        values = ()
    if len(values) != 4 or not all(np.isfinite(values)) or values[0] <= 0 or values[1] <= 0:
        raise ValueError(f"intrinsics must be (fx, fy, cx, cy) in pixels, fx and fy > 0, got {intrinsics!r}")
    return values


def frame_from_rgbd(depth, colour=None, *, intrinsics=None, depth_scale: float = 1000.0, up=UP_WASHINGTON,
                    name: str = "<rgbd frame>") -> SceneFrame:
    """A frame from a camera's depth (and colour) image, for :func:`recognize_scene`.

    Parameters
    ----------
    depth : ndarray of shape (H, W)
        Depth image, ``depth_scale`` values a metre: ``uint16`` millimetres as Kinect, RealSense
        and Azure Kinect drivers publish it (a ROS ``16UC1`` image), or ``float32`` metres
        (``32FC1``) with ``depth_scale=1``. 0, negative or NaN = no reading.
    colour : ndarray of shape (H, W, 3), uint8, optional
        The colour image registered to the depth image (RGB order).
    intrinsics : (fx, fy, cx, cy), optional
        The depth camera's pinhole intrinsics in pixels (a ROS ``CameraInfo``'s ``K[0], K[4],
        K[2], K[5]``; Open3D's ``intrinsic_matrix``). Default: Kinect v1's (focal 570.3, centre
        (320, 240)) scaled to the image size, the camera of the Washington and RGB-D Scenes data.
    depth_scale : float, default=1000.0
        Depth values a metre (Open3D's ``depth_scale``).
    up : array-like of shape (3,) or None, default=(0, 0, 1)
        The camera's up in the frame's axes; (0, 0, 1) is a camera held level, and the support
        plane may tilt from it by ``SceneParams.max_tilt``. None: unknown.
    name : str
        Named in errors and in the result (``SceneResult.path``).

    Returns
    -------
    SceneFrame
        Points in metres in the Washington axes (x right, y forward along the optical axis, z
        up): a camera's optical frame (x right, y down, z forward) has ``(x, -z, y)``.

    Raises
    ------
    SceneError
        Images of different sizes, no valid depth, or depth whose median lies beyond 20 m or
        within 5 cm of the camera (``depth_scale`` does not match the image's units).
    ValueError
        Bad ``intrinsics``, ``depth_scale`` or ``up``.
    """
    depth = np.asarray(depth)
    if depth.ndim != 2 or depth.dtype.kind not in "uif" or min(depth.shape) < 1:
        raise SceneError(name, f"the depth image must be a 2-D array of numbers, got shape {depth.shape} "
                               f"of {depth.dtype}")
    h, w = depth.shape
    image = None
    if colour is not None:
        image = np.asarray(colour)
        if image.ndim != 3 or image.shape[2] < 3 or image.dtype != np.uint8:
            raise SceneError(name, f"the colour image must be (H, W, 3) uint8, got shape {image.shape} of {image.dtype}")
        image = np.ascontiguousarray(image[:, :, :3])
        if image.shape[:2] != depth.shape:
            raise SceneError(name, f"colour image is {image.shape[1]}x{image.shape[0]} but the depth image is "
                                   f"{w}x{h}")
    if not (np.isfinite(depth_scale) and depth_scale > 0):
        raise ValueError(f"depth_scale must be a positive number of depth values a metre, got {depth_scale!r}")
    fx, fy, cx, cy = _intrinsics(intrinsics, w, h)
    cloud = depth_to_cloud(depth, image, focal=(fx, fy), center=(cx, cy), depth_scale=float(depth_scale))
    if len(cloud):
        median = float(np.median(cloud.xyz[:, 1]))
        if not 0.05 <= median <= 20.0:
            raise SceneError(name, f"the depth image's median depth is {median:.4g} m at depth_scale {depth_scale:g} "
                                   "(depth values a metre: 1000 for millimetres, 1 for metres); no table scene lies "
                                   "there")
    return _checked(SceneFrame(cloud, image, (w, h), None if up is None else np.asarray(up, float), str(name)), up)


def _checked(frame: SceneFrame, up) -> SceneFrame:
    """The frame with a unit ``up`` and only its finite points; a frame without any is refused."""
    if frame.up is not None:
        norm = np.linalg.norm(frame.up) if frame.up.shape == (3,) else np.nan
        if not (np.isfinite(norm) and norm > 0):
            raise ValueError(f"up must be a non-zero direction (x, y, z), got {up!r}")
        frame.up = frame.up / norm
    xyz = frame.cloud.xyz
    finite = np.isfinite(xyz).all(axis=1) if len(xyz) else np.zeros(0, bool)
    if not finite.any():
        raise SceneError(frame.path, "the frame has no valid depth (every point is missing or NaN)")
    if not finite.all():
        frame.cloud = frame.cloud.select(finite)
    return frame


def read_frame(path: str | os.PathLike, *, up=None, intrinsics=None) -> SceneFrame:
    """Read one frame: an RGB-D image pair (``X.png`` + ``X_depth.png``) or a PCD/PLY cloud.

    Parameters
    ----------
    path : str or path-like
        Either image of an image pair, or a ``.pcd`` / ``.ply`` file.
    up : array-like of shape (3,), optional
        The camera's up direction in the cloud's axes. Image pairs are read in the Washington
        axes, where it is (0, 0, 1); for a cloud file it is unknown unless given.
    intrinsics : (fx, fy, cx, cy), optional
        An image pair's camera intrinsics in pixels (:func:`frame_from_rgbd`); default Kinect
        v1's, the Washington and RGB-D Scenes camera. Depth PNGs are 16-bit millimetres.

    Raises
    ------
    SceneError
        Missing partner image, images of different sizes, or a frame without a single valid point.
    """
    p = Path(path)
    if p.suffix.lower() == ".png":
        rgb_path, depth_path = frame_paths(p)
        if not depth_path.exists():
            raise SceneError(p, f"the frame's depth image {depth_path.name} is missing")
        depth = read_image(depth_path, "depth")
        image = read_image(rgb_path, "rgb") if rgb_path.exists() else None
        if image is not None and image.shape[:2] != depth.shape:
            raise SceneError(rgb_path, f"colour image is {image.shape[1]}x{image.shape[0]} but depth image "
                             f"{depth_path.name} is {depth.shape[1]}x{depth.shape[0]}")
        return frame_from_rgbd(depth, image, intrinsics=intrinsics, up=UP_WASHINGTON if up is None else up,
                               name=str(rgb_path))
    if intrinsics is not None:
        raise ValueError(f"read_frame: intrinsics are for image pairs; {p.name} is a cloud, already in metres")
    if p.suffix.lower() not in (".pcd", ".ply"):
        raise SceneError(p, f"unknown extension {p.suffix or '(none)'!r}: a frame is a .png beside its _depth.png, "
                         "or a .pcd or .ply cloud")
    cloud = read_cloud(p)
    size = None
    if cloud.pixels is not None and len(cloud) and not cloud.is_organized and p.suffix.lower() == ".pcd":
        header = read_pcd_header(p)
        if header is not None and header.height > 1:  # organised, its NaN points dropped
            size = (int(header.width), int(header.height))
    return frame_from_cloud(cloud, up=up, size=size, name=str(p))


def frame_from_cloud(cloud, *, up=None, size=None, name: str = "<cloud>") -> SceneFrame:
    """A frame from a cloud of a whole scene, for :func:`recognize_scene`: a PCD or PLY file's
    cloud, Open3D's, or a robot's ``sensor_msgs/PointCloud2`` through
    :func:`dbn3d.io.ros.from_pointcloud2`.

    Parameters
    ----------
    cloud : PointCloud or (N, 3) array
        Points in metres. An organised cloud (``shape`` (H, W)), or one whose points carry their
        ``pixels``, is also an image: touching objects are then split at depth edges and the
        result has image boxes.
    up : array-like of shape (3,), optional
        The camera's up direction in the cloud's axes: (0, -1, 0) in a camera's optical frame
        (x right, y down, z forward; a ROS ``*_optical_frame``), (0, 0, 1) in the Washington
        axes. Unknown when not given: the support plane is then the largest plane, of any tilt.
    size : (int, int), optional
        The image's width and height, when the cloud's invalid points were dropped and its
        ``pixels`` do not reach the last row or column; by default from its ``shape`` or pixels.
    name : str
        Named in errors and in the result.

    Raises
    ------
    SceneError
        A cloud without a single finite point.
    """
    cloud = as_cloud(cloud, name)
    image = None
    if cloud.pixels is None or not len(cloud):
        size = None
    elif size is None:
        if cloud.is_organized:  # a (1, N) shape is an unorganised cloud's, not a frame's
            size = (int(cloud.shape[1]), int(cloud.shape[0]))
        else:
            size = (int(cloud.pixels[:, 0].max()) + 1, int(cloud.pixels[:, 1].max()) + 1)
    if size is not None:
        size = (int(size[0]), int(size[1]))
        if size[0] * size[1] > 640 * 480 + 64 * len(cloud):  # the pixels of a few points, far apart
            raise SceneError(name, f"its {len(cloud)} points' pixels span a {size[0]} x {size[1]} image, far more "
                                   "than they fill: not the pixels of an image (give the cloud without them)")
        if cloud.has_color:
            image = np.zeros((size[1], size[0], 3), np.uint8)
            inside = (cloud.pixels[:, 0] < size[0]) & (cloud.pixels[:, 1] < size[1]) & (cloud.pixels >= 0).all(axis=1)
            if not inside.all():
                raise SceneError(name, f"points lie at pixels outside the {size[0]}x{size[1]} image")
            image[cloud.pixels[:, 1], cloud.pixels[:, 0]] = cloud.rgb
    return _checked(SceneFrame(cloud, image, size, None if up is None else np.asarray(up, float), str(name)), up)


def recording_frames(path, topic: str | None = None, *, colour_topic: str | None = None,
                     info_topic: str | None = None, every: int = 1, up=None, intrinsics=None,
                     skip_errors: bool = False, lazy: bool = False):
    """The frames of a ROS recording (a ROS 1 ``.bag`` or a ROS 2 bag folder), for
    :func:`recognize_scene`: one a ``PointCloud2`` message, or one a depth ``Image`` with its
    colour image (:func:`dbn3d.io.ros.read_recording` reads them; ``pip install 'dbn3d[ros]'``).

    Parameters
    ----------
    path, topic, colour_topic, info_topic, every
        As :func:`dbn3d.io.ros.read_recording`.
    up : array-like of shape (3,), optional
        The camera's up in the message's frame, whose axes the points, centroids and boxes are
        in. Default: for PointCloud2 messages by REP 103 from each message's ``frame_id``
        (:func:`dbn3d.io.ros.up_of_frame`); for depth images, whose points are put in the image's
        optical frame (x right, y down, z forward, its ``frame_id``'s by REP 103), (0, -1, 0): a
        level camera.
    intrinsics : (fx, fy, cx, cy), optional
        For depth images when the recording has no ``CameraInfo`` beside the depth topic (or to
        override it).
    skip_errors : bool, default=False
        A message that makes no frame (malformed, no valid point, no colour image near a depth
        image) raises; with True its error is yielded in place of the frame and the rest is read.

    lazy : bool, default=False
        Yield ``(index, receive time (ns), frame_of)`` instead, ``frame_of()`` giving ``(stamp_ns,
        frame_id, frame)``: a PointCloud2 message is read only when asked for (what a live replay
        drops is never decoded).

    Yields
    ------
    index, stamp_ns, frame_id : int, int, str
        The message's place on its topic, its stamp (ns) and frame.
    frame : SceneFrame
        Named ``<path>:<topic>#<index>``.

    Raises
    ------
    CloudFormatError
        As :func:`dbn3d.io.ros.read_recording`; depth images without intrinsics.
    """
    from .io.ros import read_recording, up_of_frame

    def make(index, frame_id, data):
        name = f"{path}:{topic or ''}#{index}"
        camera = data["intrinsics"] if isinstance(data, dict) and intrinsics is None else intrinsics
        if isinstance(data, dict) and camera is None:  # the recording's problem, not one message's
            raise SceneError(path, "no camera_info beside the depth topic (or --info-topic): give the "
                                   "depth camera's intrinsics (--intrinsics FX,FY,CX,CY)")
        try:
            if isinstance(data, Exception):
                raise data
            if isinstance(data, PointCloud):
                return frame_from_cloud(data, up=up if up is not None else up_of_frame(frame_id), name=name)
            frame = frame_from_rgbd(data["depth"], data["colour"], intrinsics=camera,
                                    depth_scale=data["depth_scale"], name=name)
            c = frame.cloud  # into the image's optical frame (x right, y down, z forward), as its frame_id
            frame.cloud = PointCloud(np.c_[c.xyz[:, 0], -c.xyz[:, 2], c.xyz[:, 1]], rgb=c.rgb, pixels=c.pixels)
            frame.up = np.array([0.0, -1.0, 0.0]) if up is None else np.asarray(up, float)  # None: level
            return _checked(frame, up)
        except (CloudFormatError, ValueError) as exc:
            if not skip_errors:
                raise
            return exc

    messages = read_recording(path, topic, every=every, colour_topic=colour_topic, info_topic=info_topic,
                              skip_errors=skip_errors, lazy=lazy)
    if lazy:
        for index, received, decode in messages:
            def frame_of(index=index, decode=decode):
                stamp, frame_id, data = decode()
                return stamp, frame_id, make(index, frame_id, data)

            yield index, received, frame_of
        return
    for index, stamp, frame_id, data in messages:
        yield index, stamp, frame_id, make(index, frame_id, data)


# ------------------------------------------------------------------------------- plane
def _ransac_plane(sample, axis, cos_tilt, threshold, iterations, rng):
    """Best (normal, d, count) over ``iterations`` admissible hypotheses, or (None, None, 0)."""
    best, best_count = (None, None), 0
    if len(sample) < 3:
        return None, None, 0
    triples = rng.integers(0, len(sample), size=(int(iterations) * 4, 3))
    tried = 0
    for a, b, c in triples:
        normal = np.cross(sample[b] - sample[a], sample[c] - sample[a])
        norm = np.linalg.norm(normal)
        if norm < 1e-9:
            continue
        normal /= norm
        d = -normal @ sample[a]
        if d < 0:  # oriented to the camera's side
            normal, d = -normal, -d
        if axis is not None and normal @ axis < cos_tilt:
            continue  # not a surface seen from above: a wall, a box side
        tried += 1
        count = int(np.count_nonzero(np.abs(sample @ normal + d) < threshold))
        if count > best_count:
            best, best_count = (normal, d), count
            # PCL's RandomSampleConsensus: enough hypotheses for a 99 % chance that one of them was
            # drawn from inliers alone, given the inlier ratio found so far
            w3 = (count / len(sample)) ** 3
            needed = np.log(0.01) / np.log1p(-w3) if 0 < w3 < 1 else 1.0
            iterations = min(iterations, max(int(np.ceil(needed)), 50))
        if tried >= iterations:
            break
    return best[0], best[1], best_count


def find_support_plane(xyz: np.ndarray, *, threshold: float = 0.012, up=None, max_tilt: float = 75.0,
                       iterations: int = 300, seed: int = 0, path=None):
    """The table: the largest plane (within ``max_tilt`` degrees of ``up`` when given), as PCL's
    tabletop segmentation takes it.

    Returns
    -------
    normal : ndarray of shape (3,)
        Unit normal pointing to the camera's side (the origin's), so heights above it are
        ``xyz @ normal + d > 0``.
    d : float
        Offset (metres): the plane is ``normal . p + d = 0``.
    inliers : ndarray of shape (n_points,), bool

    Raises
    ------
    SceneError
        When no plane of at least 1 % of the sampled points is found.
    """
    pts = np.asarray(xyz, dtype=np.float64)
    if len(pts) < 500:
        raise SceneError(path, f"too few valid points ({len(pts)}) to find a support plane")
    rng = np.random.default_rng(seed)
    sample = pts[rng.choice(len(pts), size=min(len(pts), 20000), replace=False)]
    axis = None if up is None else np.asarray(up, float) / np.linalg.norm(up)
    normal, d, count = _ransac_plane(sample, axis, np.cos(np.deg2rad(max_tilt)), threshold, iterations, rng)
    if normal is None or count < max(0.01 * len(sample), 50):
        what = f" within {max_tilt:g} degrees of horizontal" if axis is not None else ""
        raise SceneError(path, f"no support plane{what} found (the largest holds {count} of "
                         f"{len(sample)} sampled points)")
    inliers = np.abs(pts @ normal + d) < threshold
    centre = pts[inliers].mean(axis=0)
    _, _, vt = np.linalg.svd(pts[inliers][:: max(1, int(inliers.sum()) // 50000)] - centre, full_matrices=False)
    normal = vt[-1]
    d = -normal @ centre
    if d < 0:  # the camera (origin) on the positive side
        normal, d = -normal, -d
    return normal, float(d), np.abs(pts @ normal + d) < threshold


def _plane_basis(normal):
    helper = np.array([1.0, 0.0, 0.0]) if abs(normal[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    e1 = np.cross(normal, helper)
    e1 /= np.linalg.norm(e1)
    return e1, np.cross(normal, e1)


def _table_hull(xyz_in, normal, margin, path):
    """2D convex hull (plane coordinates) of the plane inliers' largest Euclidean part."""
    from scipy.spatial import ConvexHull, QhullError

    # the table's pieces are linked across the occlusion shadows objects cast on it
    labels = euclidean_clusters(xyz_in, 0.1, leaf=0.02)
    table = xyz_in[labels == 0]
    table = table[:: max(1, len(table) // 50000)]
    e1, e2 = _plane_basis(normal)
    uv = np.c_[table @ e1, table @ e2]
    try:
        hull = ConvexHull(uv)
        # grown by ``margin``: an object at the image border stands partly beyond the visible table
        ring = margin * np.c_[np.cos(np.linspace(0, 2 * np.pi, 16, endpoint=False)),
                              np.sin(np.linspace(0, 2 * np.pi, 16, endpoint=False))]
        grown = (uv[hull.vertices][:, None, :] + ring[None]).reshape(-1, 2)
        hull = ConvexHull(grown)
    except (QhullError, ValueError):
        raise SceneError(path, "the support plane is degenerate (a line of points)") from None
    return grown[hull.vertices], (e1, e2)


@nb.njit(cache=True)
def _inside_convex(uv, poly):
    """Points inside a counter-clockwise convex polygon (Qhull's 2D vertex order)."""
    n = uv.shape[0]
    m = poly.shape[0]
    out = np.ones(n, dtype=np.bool_)
    for i in range(n):
        x, y = uv[i, 0], uv[i, 1]
        for k in range(m):
            ax, ay = poly[k, 0], poly[k, 1]
            bx, by = poly[(k + 1) % m, 0], poly[(k + 1) % m, 1]
            if (bx - ax) * (y - ay) - (by - ay) * (x - ax) < 0:
                out[i] = False
                break
    return out


# ------------------------------------------------------------------------ segmentation
@nb.njit(cache=True)
def _edge_components(index_img, depth, jump):
    """Connected parts of the points in ``index_img`` (-1 = none), 8-neighbours joined unless
    their depths differ by more than ``jump`` x depth. Returns the root of every point."""
    h, w = index_img.shape
    n = depth.shape[0]
    parent = np.arange(n)
    for v in range(h):
        for u in range(w):
            i = index_img[v, u]
            if i < 0:
                continue
            for dv, du in ((0, 1), (1, -1), (1, 0), (1, 1)):
                vv = v + dv
                uu = u + du
                if vv >= h or uu < 0 or uu >= w:
                    continue
                j = index_img[vv, uu]
                if j < 0:
                    continue
                if abs(depth[i] - depth[j]) <= jump * min(depth[i], depth[j]):
                    ri = find_root(parent, i)
                    rj = find_root(parent, j)
                    if ri != rj:
                        parent[max(ri, rj)] = min(ri, rj)
    for i in range(n):
        parent[i] = find_root(parent, i)
    return parent


def _footprints_overlap(a, b, share=0.2) -> bool:
    """Whether over ``share`` of either 2D point set lies inside the other's convex hull."""
    from scipy.spatial import ConvexHull, QhullError

    for p, q in ((a, b), (b, a)):
        try:
            hull = ConvexHull(q[:: max(1, len(q) // 2000)])
        except (QhullError, ValueError):
            continue
        poly = np.ascontiguousarray(hull.points[hull.vertices])
        if _inside_convex(np.ascontiguousarray(p[:: max(1, len(p) // 2000)]), poly).mean() > share:
            return True
    return False


def _split_at_edges(pixels, depth, xyz, normal, params):
    """Labels (0..k-1) of the parts of one cluster cut at depth edges; crumbs join the nearest part.

    Parts whose footprints on the table overlap are one object seen in two pieces (a bowl's
    inside behind its front rim) and are joined again: only objects standing side by side split."""
    from scipy.spatial import cKDTree

    u0, v0 = pixels.min(axis=0)
    u1, v1 = pixels.max(axis=0)
    index_img = np.full((v1 - v0 + 1, u1 - u0 + 1), -1, np.int64)
    index_img[pixels[:, 1] - v0, pixels[:, 0] - u0] = np.arange(len(pixels))
    roots = _edge_components(index_img, depth.astype(np.float64), float(params.edge_jump))
    _, inverse, counts = np.unique(roots, return_inverse=True, return_counts=True)
    big = np.flatnonzero(counts >= params.min_points)
    if len(big) <= 1:
        return np.zeros(len(pixels), np.int64)
    e1, e2 = _plane_basis(normal)
    feet = [np.c_[xyz[inverse == b] @ e1, xyz[inverse == b] @ e2] for b in big]
    owner = np.arange(len(big))
    for i in range(len(big)):
        for j in range(i + 1, len(big)):
            if owner[i] != owner[j] and _footprints_overlap(feet[i], feet[j]):
                owner[owner == owner[j]] = owner[i]
    _, owner = np.unique(owner, return_inverse=True)
    if owner.max() == 0:
        return np.zeros(len(pixels), np.int64)
    part = np.full(len(pixels), -1, np.int64)
    for k, b in enumerate(big):
        part[inverse == b] = owner[k]
    crumbs = part < 0
    if crumbs.any():
        tree = cKDTree(xyz[~crumbs])
        _, nearest = tree.query(xyz[crumbs])
        part[crumbs] = part[~crumbs][nearest]
    return part


def segment_scene(frame: SceneFrame, params: SceneParams = SceneParams(), *, seconds: dict | None = None,
                  not_objects: list | None = None):
    """The support plane and the objects on it.

    Returns
    -------
    plane : (ndarray of shape (3,), float)
        Normal (towards the camera) and offset (metres).
    objects : list of ndarray of int64
        Indices into ``frame.cloud`` of each object's points, largest first.

    ``seconds``, when given, receives the time of each stage (plane, table, clusters);
    ``not_objects``, when given, receives a ``(indices, reason)`` pair for each cluster of at least
    ``min_points`` that is not an object (too large, or held above the table).

    Raises
    ------
    SceneError
        When the frame has no support plane.
    """
    seconds = {} if seconds is None else seconds
    t = time.perf_counter()
    cloud = frame.cloud
    xyz = cloud.xyz
    near = np.linalg.norm(xyz, axis=1) <= params.max_depth
    idx_near = np.flatnonzero(near)
    pts = xyz[idx_near].astype(np.float64)
    normal, d, inliers = find_support_plane(pts, threshold=params.plane_threshold, up=frame.up,
                                            max_tilt=params.max_tilt, iterations=params.plane_iterations,
                                            seed=params.seed, path=frame.path)
    seconds["plane"] = time.perf_counter() - t
    t = time.perf_counter()
    height = pts @ normal + d
    candidate = (height > params.min_height) & (height < params.max_height)
    poly, (e1, e2) = _table_hull(pts[inliers], normal, params.table_margin, frame.path)
    cand_idx = np.flatnonzero(candidate)
    foot = np.c_[pts[cand_idx] @ e1, pts[cand_idx] @ e2]
    cand_idx = cand_idx[_inside_convex(foot, np.ascontiguousarray(poly))]
    above = pts[cand_idx]
    seconds["table"] = time.perf_counter() - t
    t = time.perf_counter()
    labels = euclidean_clusters(above, params.cluster_tolerance, min_size=params.min_points,
                                leaf=params.cluster_tolerance / 4)
    objects = []
    for k in range(labels.max() + 1 if len(labels) else 0):
        members = np.flatnonzero(labels == k)
        if (frame.size is not None and cloud.pixels is not None and params.edge_jump > 0):
            sub = idx_near[cand_idx[members]]
            parts = _split_at_edges(cloud.pixels[sub].astype(np.int64), _range(xyz[sub]), above[members],
                                    normal, params)
            groups = [members[parts == p] for p in range(parts.max() + 1)]
        else:
            groups = [members]
        for g in groups:
            if len(g) < params.min_points:
                continue
            ext = above[g].max(axis=0) - above[g].min(axis=0)
            base = float(np.quantile(height[cand_idx[g]], 0.02))
            if ext.max() > params.max_extent:
                reason = f"{ext.max() * 100:.0f} cm across, larger than an object ({params.max_extent * 100:g} cm)"
            elif base > params.max_base_height:
                reason = (f"held above the table: its base is {base * 100:.0f} cm above it "
                          f"(an object stands within {params.max_base_height * 100:g} cm)")
            else:
                objects.append(idx_near[cand_idx[g]])
                continue
            if not_objects is not None:
                not_objects.append((idx_near[cand_idx[g]], reason))
    objects.sort(key=len, reverse=True)
    seconds["clusters"] = time.perf_counter() - t
    return (normal, d), objects


def _range(xyz):
    return np.linalg.norm(xyz.astype(np.float64), axis=1)


# ------------------------------------------------------------------------- recognition
def _oriented_box(xyz, normal):
    """A box whose third axis is the table normal and whose first two are the footprint's
    principal axes: (centre (3,), axes (3, 3) rows, size (3,))."""
    pts = xyz.astype(np.float64)
    e1, e2 = _plane_basis(normal)
    uv = np.c_[pts @ e1, pts @ e2]
    uv_c = uv - uv.mean(axis=0)
    cov = uv_c.T @ uv_c / max(len(uv_c) - 1, 1)
    evals, evecs = np.linalg.eigh(cov)
    major = evecs[:, 1]
    a1 = major[0] * e1 + major[1] * e2
    a1 /= np.linalg.norm(a1)
    a2 = np.cross(normal, a1)
    axes = np.stack([a1, a2, normal])
    local = pts @ axes.T
    lo, hi = local.min(axis=0), local.max(axis=0)
    return ((lo + hi) / 2) @ axes, axes, hi - lo


def recognize_scene(frame: SceneFrame, model, *, instance_model=None, params: SceneParams = SceneParams()) -> SceneResult:
    """Segment ``frame`` and label every object with ``model`` (a fitted :class:`dbn3d.Recognizer`).

    ``instance_model``, when given, adds each object's instance (and its confidence).
    """
    t0 = time.perf_counter()
    seconds, rejected = {}, []
    plane, groups = segment_scene(frame, params, seconds=seconds, not_objects=rejected)
    seconds["segment"] = time.perf_counter() - t0
    cloud = frame.cloud
    clouds = [cloud.select(g) for g in groups]
    t = time.perf_counter()
    descs = [model.describe(c) for c in clouds]
    seconds["describe"] = time.perf_counter() - t
    t = time.perf_counter()
    whole = None
    if getattr(model, "fusion", "local") != "local" and clouds:
        whole = np.stack([d.global_descriptor for d in descs])
    proba = (model.proba_from_descriptors([d.descriptors for d in descs], whole) if clouds
             else np.zeros((0, len(model.classes_))))
    seconds["classify"] = time.perf_counter() - t
    inst_proba = None
    if instance_model is not None and clouds:
        t = time.perf_counter()
        inst_proba = instance_model.predict_proba(clouds)
        seconds["instance"] = time.perf_counter() - t
    classes = [str(c) for c in model.classes_]
    labels = model.labels_from_proba(proba, params.min_confidence) if clouds else []
    objects = []
    for i, g in enumerate(groups):
        p = proba[i]
        label = str(labels[i])
        if np.isnan(p).any():
            conf, top3 = 0.0, []
        else:
            order = np.argsort(-p)[:3]
            top3 = [(classes[j], float(p[j])) for j in order]
            conf = float(p[order[0]])
        box_c, box_axes, box_size = _oriented_box(cloud.xyz[g], plane[0])
        obj = SceneObject(label, conf, top3, len(g), cloud.xyz[g].mean(axis=0, dtype=np.float64), box_c, box_axes,
                          box_size, _image_box(cloud, g), g, posterior=p)
        if inst_proba is not None and not np.isnan(inst_proba[i]).any():
            j = int(np.argmax(inst_proba[i]))
            obj.instance = str(instance_model.classes_[j])
            obj.instance_confidence = float(inst_proba[i, j])
        objects.append(obj)
    seconds["total"] = time.perf_counter() - t0
    not_objects = []
    for g, reason in rejected:
        entry = {"reason": reason, "n_points": int(len(g)),
                 "centroid_m": [round(float(v), 4) for v in cloud.xyz[g].mean(axis=0, dtype=np.float64)]}
        box = _image_box(cloud, g)
        if box is not None:
            entry["box_2d"] = _box_json(box)
        not_objects.append(entry)
    return SceneResult(frame.path, objects, plane, seconds, frame.size, not_objects)


def _box_json(box) -> dict:
    return dict(zip(("top", "bottom", "left", "right"), (int(v) for v in box), strict=True))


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
    from PIL import Image, ImageDraw

    if frame.size is None:
        raise ValueError("annotate: the frame is not an image (an unorganised cloud)")
    w, h = frame.size
    if frame.image is not None:
        img = frame.image.copy()
    else:
        img = np.zeros((h, w, 3), np.uint8)
        px = frame.cloud.pixels
        r = _range(frame.cloud.xyz)
        grey = np.clip(255 - (r - r.min()) / max(np.ptp(r), 1e-6) * 200, 0, 255).astype(np.uint8)
        img[px[:, 1], px[:, 0]] = grey[:, None]
    im = Image.fromarray(img)
    draw = ImageDraw.Draw(im)
    for box in truth or []:
        draw.rectangle([box.left - 1, box.top - 1, box.right - 1, box.bottom - 1], outline=(255, 255, 255), width=1)
    palette = [(230, 25, 75), (60, 180, 75), (255, 225, 25), (0, 130, 200), (245, 130, 48), (145, 30, 180),
               (70, 240, 240), (240, 50, 230), (210, 245, 60), (250, 190, 212)]
    for obj in result.objects:
        if obj.image_box is None:
            continue
        top, bottom, left, right = obj.image_box
        colour = (160, 160, 160) if obj.label == "unknown" else palette[zlib.crc32(obj.label.encode()) % len(palette)]
        draw.rectangle([left - 1, top - 1, right - 1, bottom - 1], outline=colour, width=2)
        text = f"{obj.label} {obj.confidence:.2f}"
        ty = max(top - 12, 0)
        tw = draw.textlength(text)
        draw.rectangle([left - 1, ty, left - 1 + tw + 4, ty + 11], fill=colour)
        draw.text((left + 1, ty), text, fill=(0, 0, 0))
    return np.asarray(im)
