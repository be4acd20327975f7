"""Which way is up in a cloud's axes, and the turn that makes it +z.

The whole-view descriptor ``shape-upright`` reads how a view stands to the camera's up, which
the Washington axes (x right, y forward, z up: every RGB-D image dbn3d reads, the Washington
PCDs) put along +z. A cloud in other axes is turned first (:func:`turn_up`); when it does not
say its up, the up is read from its pixels' rows (:func:`image_up`) or from where its points
lie (:func:`axes_up`): :func:`camera_up`.
"""

from __future__ import annotations

import numpy as np

from .cloud import PointCloud, as_cloud

__all__ = ["turn_up", "image_up", "axes_up", "camera_up", "UP_SAMPLE", "RAY_SAMPLE", "AXES_CONE", "UP_SOURCES"]

UP_SOURCES = {"image": "its image rows", "axes": "where its points lie"}  # camera_up's sources, as the CLI says them


def turn_up(cloud: PointCloud, up) -> PointCloud:
    """The cloud turned about the camera (the origin) by the shortest turn that takes the camera's
    ``up`` (3,) to +z: the axes of the Washington views (x right, y forward, z up), which a
    whole-view descriptor that reads the up (``shape-upright``) needs. A camera's optical frame (x
    right, y down, z forward: ``up = (0, -1, 0)``) becomes exactly those axes. Points, normals and
    the viewpoint turn; ``up`` None or +z: the cloud itself."""
    cloud = as_cloud(cloud, "turn_up")
    if up is None:
        return cloud
    up = np.asarray(up, np.float64).reshape(3)
    norm = float(np.linalg.norm(up))
    if not (np.isfinite(norm) and norm > 0):
        raise ValueError(f"turn_up: up must be a non-zero direction (x, y, z), got {up.tolist()}")
    up = up / norm
    if up[2] >= 1.0 - 1e-9:  # within 5e-5 rad: 50 micrometres at a metre, far below a sensor's noise
        return cloud
    if up[2] <= -1.0 + 1e-9:  # upside down: half a turn about x
        rot = np.diag([1.0, -1.0, -1.0])
    else:  # Rodrigues
        v = np.cross(up, [0.0, 0.0, 1.0])
        k = np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])
        rot = np.eye(3) + k + k @ k / (1.0 + up[2])
    viewpoint = cloud.viewpoint.copy()
    viewpoint[:3] = rot @ viewpoint[:3]
    kept = {f: getattr(cloud, f) for f in ("rgb", "curvature", "pixels", "intensity")}
    if cloud.normals is not None:
        kept["normals"] = (cloud.normals.astype(np.float64) @ rot.T).astype(np.float32)
    return PointCloud((cloud.xyz.astype(np.float64) @ rot.T).astype(np.float32), **kept, extra=cloud.extra,
                      dense=cloud.dense, viewpoint=viewpoint)


UP_SAMPLE = 8000  # image_up reads an even stride of about this many of a cloud's points
RAY_SAMPLE = 512  # axes_up's mean ray: an even stride of about this many (a direction within a degree)


def image_up(cloud: PointCloud) -> np.ndarray | None:
    """The camera's up in the axes of a cloud whose points carry their image pixels, read from their
    rows: the image's up (the camera's -y), exact for a pinhole camera, its roll included; what
    :func:`turn_up` takes.

    A pinhole camera sees point p at row v where ``(f r2 + c r3) . p = v (r3 . p)`` (r2, r3 its y and z
    axes in the cloud's, f its focal length, c its centre row): linear in the six numbers of
    ``f r2 + c r3`` and ``r3``, their null space over the finite ones of :data:`UP_SAMPLE` of the points.

    Returns
    -------
    ndarray of shape (3,), float64, or None
        Unit up; None for a cloud without pixels or with pixels no pinhole camera gives.

    Examples
    --------
    >>> import numpy as np, dbn3d
    >>> u, v = np.meshgrid(np.arange(0, 640, 8), np.arange(0, 480, 8))
    >>> rays = np.c_[(u.ravel() - 320) / 570.3, (v.ravel() - 240) / 570.3, np.ones(u.size)]  # x right, y down
    >>> wall = dbn3d.PointCloud(rays * 2.0, pixels=np.c_[u.ravel(), v.ravel()])
    >>> (np.round(image_up(wall), 6) + 0.0).tolist()
    [0.0, -1.0, 0.0]
    """
    cloud = as_cloud(cloud, "image_up")
    if cloud.pixels is None:
        return None
    sample = np.arange(0, len(cloud), max(1, len(cloud) // UP_SAMPLE))
    p = cloud.xyz[sample].astype(np.float64)
    finite = np.isfinite(p).all(axis=1)
    if np.count_nonzero(finite) < 10:
        return None
    p, v = p[finite], cloud.pixels[sample[finite], 1].astype(np.float64)
    if np.ptp(v) < 2:
        return None
    rows = np.c_[p, -v[:, None] * p] / np.linalg.norm(p, axis=1, keepdims=True)
    _, sv, vt = np.linalg.svd(rows, full_matrices=False)
    if not sv[-2] >= 1e-9 * sv[0]:  # more than one null direction: points on one image column, or one ray
        return None
    if not sv[-1] <= 1e-4 * sv[-2]:  # no exact null space: not a pinhole camera's rows
        return None
    a, b = vt[-1, :3], vt[-1, 3:]
    if (p @ b).mean() < 0:  # the view axis points at the points
        a, b = -a, -b
    axis = b / np.linalg.norm(b)
    down = a - (a @ axis) * axis
    return -down / np.linalg.norm(down)


AXES_CONE = 45.0  # degrees: axes_up reads a convention from points within this of one of its forward axes


def axes_up(cloud: PointCloud) -> np.ndarray | None:
    """The camera's up by the axes convention where a view's points lie shows: a camera sees what
    is in front of it, within half its field of view (Kinect: 29 x 23 degrees) of its optical axis.
    Points within :data:`AXES_CONE` of +z: a camera's optical frame (x right, y down, z forward, as
    ROS and PCL save clouds), up (0, -1, 0); of -z: the OpenGL camera's (x right, y up, z backward:
    an Open3D cloud flipped for viewing, as its RGB-D tutorials do), up (0, 1, 0); of +y (the
    Washington axes, x right, y forward) or +x (a ROS body frame, x forward, y left): z up, (0, 0, 1).

    Returns
    -------
    ndarray of shape (3,), float64, or None
        None for points in none of those directions, or none finite.
    """
    cloud = as_cloud(cloud, "axes_up")
    xyz = cloud.xyz[::max(1, len(cloud) // RAY_SAMPLE)].astype(np.float64)
    xyz = xyz[np.isfinite(xyz).all(axis=1)]
    norms = np.linalg.norm(xyz, axis=1)
    xyz = xyz[norms > 0] / norms[norms > 0, None]
    if not len(xyz):
        return None
    ray = xyz.mean(axis=0)
    ray /= np.linalg.norm(ray)
    cone = np.cos(np.deg2rad(AXES_CONE))
    if ray[2] >= cone:
        return np.array([0.0, -1.0, 0.0])
    if ray[2] <= -cone:
        return np.array([0.0, 1.0, 0.0])
    if ray[1] >= cone or ray[0] >= cone:
        return np.array([0.0, 0.0, 1.0])
    return None


def camera_up(cloud: PointCloud) -> tuple[np.ndarray | None, str | None]:
    """The camera's up of a view or a frame that does not say it: :func:`image_up` for points that
    carry their pixels, else :func:`axes_up`; what :func:`turn_up` takes (``dbn3d predict`` and
    ``dbn3d scene`` without ``--up``).

    Returns
    -------
    up : ndarray of shape (3,), float64, or None
    source : str or None
        ``"image"`` (read from the rows), ``"axes"`` (the convention the points' place shows), or
        None when neither says.
    """
    up = image_up(cloud)
    if up is not None:
        return up, "image"
    up = axes_up(cloud)
    return up, None if up is None else "axes"
