"""Frames of the scene step: an RGB-D image pair, a cloud file, a camera's own images, a ROS recording."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from ..cloud import PointCloud, as_cloud
from ..errors import CloudFormatError, SceneError
from ..io import read_cloud
from ..io.pcd import read_pcd_header
from ..io.rgbd import KINECT_CENTER, KINECT_FOCAL, depth_to_cloud, read_image
from ..orientation import camera_up
from .types import UP_WASHINGTON, SceneFrame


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
    if len(xyz) and np.isfinite(xyz).all():  # every point finite: nothing to drop
        return frame
    finite = np.isfinite(xyz[:, 0]) & np.isfinite(xyz[:, 1]) & np.isfinite(xyz[:, 2])  # a column at a time: faster
    if not finite.any():
        raise SceneError(frame.path, "the frame has no valid depth (every point is missing or NaN)")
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
        axes. When not given, read from an image frame's rows, or from the axes convention the
        place of its points shows (:func:`dbn3d.orientation.camera_up`; the frame's ``up_from`` says
        which); when neither says, unknown: the support plane is then the largest plane, of any tilt.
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
            u, v = cloud.pixels[:, 0], cloud.pixels[:, 1]
            if not (u.min() >= 0 and v.min() >= 0 and u.max() < size[0] and v.max() < size[1]):
                raise SceneError(name, f"points lie at pixels outside the {size[0]}x{size[1]} image")
            image = np.zeros((size[1] * size[0], 3), np.uint8)
            at = v.astype(np.int64) * size[0] + u
            for c in range(3):  # a channel at a time: a fifth of the time of the rows' fancy assignment
                image[:, c][at] = cloud.rgb[:, c]
            image = image.reshape(size[1], size[0], 3)
    frame = _checked(SceneFrame(cloud, image, size, None if up is None else np.asarray(up, float), str(name)), up)
    if frame.up is None:  # an image frame's rows, or the place of its points, show its camera's up
        frame.up, frame.up_from = camera_up(frame.cloud)
    return frame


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
    from ..io.ros import read_recording, up_of_frame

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
