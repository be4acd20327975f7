"""Open3D's RGB-D images in (``open3d.geometry.RGBDImage`` -> :class:`PointCloud`).

The point-cloud conversions themselves are :meth:`PointCloud.from_open3d` and
:meth:`PointCloud.to_open3d` (``dbn3d/cloud.py``). Open3D is optional (``pip install
dbn3d[open3d]``): nothing imports it unless a conversion to Open3D is asked for.
"""

from __future__ import annotations

import numpy as np

from ..cloud import PointCloud

__all__ = ["from_open3d_rgbd"]


def from_open3d_rgbd(rgbd, intrinsic, *, extrinsic=None) -> PointCloud:
    """A cloud from an ``open3d.geometry.RGBDImage`` and its ``PinholeCameraIntrinsic``: the
    points Open3D's ``PointCloud.create_from_rgbd_image`` gives (camera frame: x right, y down,
    z forward, metres; pixels with no depth dropped), with 8-bit colour when the image has it and
    each point's pixel (column, row) in ``pixels``.

    Parameters
    ----------
    rgbd : open3d.geometry.RGBDImage
        Depth in metres, as ``RGBDImage.create_from_color_and_depth`` makes it (its
        ``depth_scale`` and ``depth_trunc`` already applied); colour kept with
        ``convert_rgb_to_intensity=False``, else the intensity is stored.
    intrinsic : open3d.camera.PinholeCameraIntrinsic
    extrinsic : ndarray of shape (4, 4), optional
        World-to-camera transform, as Open3D takes it (points are returned in the world frame).
    """
    depth = np.asarray(rgbd.depth, dtype=np.float64)
    colour = np.asarray(rgbd.color)
    K = np.asarray(intrinsic.intrinsic_matrix, dtype=np.float64)
    fx, fy, cx, cy = K[0, 0], K[1, 1], K[0, 2], K[1, 2]
    rows, cols = np.nonzero(depth > 0)
    z = depth[rows, cols]
    xyz = np.c_[(cols - cx) * z / fx, (rows - cy) * z / fy, z]
    if extrinsic is not None:
        T = np.linalg.inv(np.asarray(extrinsic, dtype=np.float64))
        xyz = xyz @ T[:3, :3].T + T[:3, 3]
    rgb = intensity = None
    if colour.ndim == 3:
        values = colour[rows, cols, :3]
        rgb = values if values.dtype == np.uint8 else np.clip(np.round(values * 255.0), 0, 255).astype(np.uint8)
    elif colour.ndim == 2 and colour.shape == depth.shape:
        intensity = colour[rows, cols].astype(np.float32)
    return PointCloud(xyz.astype(np.float32), rgb=rgb, intensity=intensity, pixels=np.c_[cols, rows])
