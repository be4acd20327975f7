"""Scenes: find, recognise and locate every object on a table in one RGB-D frame.

The tabletop pipeline of PCL's tutorials and of Lai et al.'s RGB-D Scenes work, in four steps:

1. **Support plane** -- RANSAC over a subsample of the frame (:func:`dbn3d.filters.best_plane_hypothesis`),
   restricted to planes whose normal lies within ``max_tilt`` of the camera's up direction when it
   is known (PCL's ``SACMODEL_PERPENDICULAR_PLANE`` with ``setAxis``/``setEpsAngle``), then refined on
   all inliers. The table is the plane inliers' largest connected part; its convex hull bounds
   the objects (PCL's ``ExtractPolygonalPrismData``).
2. **Objects above it** -- points ``min_height``..``max_height`` metres above the plane whose
   foot lies inside the hull, grouped by Euclidean clustering (``cluster_tolerance``, on the shared
   :class:`dbn3d.search.RadiusSearch`; PCL's ``EuclideanClusterExtraction``). A cluster larger
   than ``max_extent``, whose base is over ``max_base_height`` above the table (held above it:
   a robot arm, a shelf), or whose centroid is over ``max_object_distance`` from the camera (beyond
   the working range of object views) is not an object; the result lists it under ``not_objects``
   with its reason. Objects whose footprints on the table overlap are the pieces of one thing
   (a bowl's inside seen past its rim) and are joined.
3. **Touching objects split at depth edges** -- in an organised frame each cluster is cut where
   image neighbours jump in depth by more than ``edge_jump`` (relative to their depth), the
   edge the depth image shows between an object and one behind it; parts of at least
   ``min_points`` become objects, crumbs go back to the nearest part. Steps 1-3 run on every
   ``stride``-th pixel of each row and column of an image frame; each object then takes the
   frame's points of its pixel blocks, so that it keeps the full resolution.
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

from .._lazy import lazy_attributes
from ..errors import SceneError
from .types import UP_WASHINGTON, SceneFrame, SceneObject, SceneParams, SceneResult

# the steps are imported on first use (PEP 562): the settings and result types alone need no kernel,
# so the command line can build its options from SceneParams and still start at once
_LAZY = {"frame_from_cloud": ".frames", "frame_from_rgbd": ".frames", "frame_paths": ".frames",
         "read_frame": ".frames", "recording_frames": ".frames", "annotate": ".recognise",
         "recognize_scene": ".recognise", "find_support_plane": ".segment", "segment_scene": ".segment"}


__getattr__, __dir__ = lazy_attributes(__name__, _LAZY, globals())

__all__ = ["SceneError", "SceneFrame", "SceneParams", "SceneObject", "SceneResult", "read_frame", "frame_from_rgbd",
           "frame_from_cloud", "recording_frames", "find_support_plane", "segment_scene", "recognize_scene", "annotate",
           "frame_paths", "UP_WASHINGTON"]
