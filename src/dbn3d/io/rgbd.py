"""RGB-D images (Kinect v1, Washington RGB-D Object Dataset) to point clouds.

The Washington release puts its segmented clouds in its own axes: ``y`` forward (depth),
``x`` right, ``z`` up, with ``y = depth_mm / 1000``, ``x = (u - cx) * y / f`` and
``z = (cy - v) * y / f`` for the 0-based pixel (u, v) of the 640x480 frame, f = 570.3 px,
(cx, cy) = (320, 240). dbn3d uses exactly these axes for every RGB-D view, so a view read
from its crop images and from the PCD release gives the same points.
"""

from __future__ import annotations

import os
import warnings
from pathlib import Path

import numpy as np

from ..cloud import PointCloud
from ..errors import CloudFormatError

__all__ = ["KINECT_FOCAL", "KINECT_CENTER", "read_image", "read_loc", "depth_to_cloud", "rgbd_to_cloud"]

KINECT_FOCAL = 570.3
KINECT_CENTER = (320.0, 240.0)
FRAME_SIZE = (640, 480)
MAX_IMAGE_PIXELS = 4096 * 3072  # the largest RGB-D camera frame (Azure Kinect's colour camera)


def read_image(path: str | os.PathLike, kind: str) -> np.ndarray:
    """Read a PNG as an array: ``kind`` is ``"rgb"`` (H, W, 3) uint8, ``"depth"`` (H, W) uint16 mm,
    or ``"mask"`` (H, W) bool.

    Raises
    ------
    CloudFormatError
        If the file is missing, not an image, or not of the expected kind.
    """
    from PIL import Image, UnidentifiedImageError

    from .._files import require_regular_file

    require_regular_file(path)
    try:
        with warnings.catch_warnings():  # PIL's decompression-bomb warning: the size check below says it
            warnings.simplefilter("ignore", Image.DecompressionBombWarning)
            im = Image.open(path)
        with im:
            w, h = im.size
            if w * h > MAX_IMAGE_PIXELS:  # checked before decoding: a small PNG may unpack to gigabytes
                raise CloudFormatError(path, f"image of {w} x {h} pixels, larger than any RGB-D camera's frame "
                                             f"(at most {MAX_IMAGE_PIXELS // 1_000_000} million pixels)")
            im.load()
            mode = im.mode
            if kind == "rgb":
                arr = np.asarray(im if mode == "RGB" else im.convert("RGB"))
            elif kind == "depth":
                if mode == "L":  # a picture of the depth (scaled for the eye), not millimetres
                    raise CloudFormatError(path, "depth image is 8-bit greyscale; depth must be 16-bit greyscale "
                                                 "in millimetres (as the Kinect and the Washington dataset save it)")
                if mode not in ("I;16", "I;16B", "I;16L", "I"):
                    raise CloudFormatError(path, f"depth image must be 16-bit greyscale, got mode {mode}")
                arr = np.asarray(im)
                if arr.size and (arr.min() < 0 or arr.max() > np.iinfo(np.uint16).max):
                    raise CloudFormatError(path, f"depth values {arr.min()}..{arr.max()} are not 16-bit millimetres")
                arr = arr.astype(np.uint16)
            elif kind == "mask":
                arr = np.asarray(im.convert("L")) > 0
            else:
                raise ValueError(f"read_image: unknown kind {kind!r}")
    except FileNotFoundError:
        raise CloudFormatError(path, "file not found") from None
    except (UnidentifiedImageError, OSError, SyntaxError) as exc:
        raise CloudFormatError(path, f"not a readable image: {exc}") from None
    except Image.DecompressionBombError as exc:
        raise CloudFormatError(path, f"image too large: {exc}") from None
    return arr


def read_loc(path: str | os.PathLike) -> tuple[int, int]:
    """Read a Washington ``_loc.txt``: the 1-based ``col,row`` of the crop in the frame."""
    try:
        text = Path(path).read_text(encoding="ascii").strip()
    except FileNotFoundError:
        raise CloudFormatError(path, "file not found") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise CloudFormatError(path, f"cannot read: {exc}") from None
    parts = text.replace(",", " ").split()
    try:
        col, row = (int(float(p)) for p in parts)
    except (ValueError, OverflowError):
        raise CloudFormatError(path, f"expected 'col,row', got {text[:40]!r}") from None
    if not (0 <= col <= 100_000 and 0 <= row <= 100_000):  # no frame is that large: a corrupt file
        raise CloudFormatError(path, f"crop position {text[:40]!r}{'...' if len(text) > 40 else ''} is not a pixel "
                               "of a frame")
    return col, row


def depth_to_cloud(
    depth_mm: np.ndarray,
    rgb: np.ndarray | None = None,
    mask: np.ndarray | None = None,
    *,
    offset: tuple[int, int] = (0, 0),
    focal: float | tuple[float, float] = KINECT_FOCAL,
    center: tuple[float, float] = KINECT_CENTER,
    depth_scale: float = 1000.0,
) -> PointCloud:
    """Back-project a depth image to a cloud in the Washington axes (pinhole model).

    Pixel (u, v) at depth ``d / depth_scale`` metres goes to ``x = (u - cx) y / fx``,
    ``y = d / depth_scale``, ``z = (cy - v) y / fy``.

    Parameters
    ----------
    depth_mm : ndarray of shape (H, W)
        Depth, ``depth_scale`` values a metre (millimetres by default); 0, negative or
        non-finite = no reading (dropped).
    rgb : ndarray of shape (H, W, 3), uint8, optional
    mask : ndarray of shape (H, W), bool, optional
        Object mask; pixels outside are dropped.
    offset : (int, int)
        0-based frame column and row of pixel (0, 0) of the images (a crop's position).
    focal : float or (float, float)
        Focal length in pixels, or (fx, fy).
    center : (float, float)
        Principal point (cx, cy) in pixels.
    depth_scale : float, default=1000.0
        Depth values a metre, as Open3D's ``depth_scale``: 1000 for millimetres (Kinect,
        RealSense at its default unit, a ROS ``16UC1`` image), 1 for metres (``32FC1``).

    Returns
    -------
    PointCloud
        ``xyz`` in metres (y forward, x right, z up), ``rgb`` and ``pixels`` (frame pixels).
    """
    depth = np.asarray(depth_mm)
    if not depth.dtype.isnative:  # a big-endian image (PNG's own byte order)
        depth = depth.astype(depth.dtype.newbyteorder("="))
    fx, fy = (float(focal), float(focal)) if np.ndim(focal) == 0 else (float(focal[0]), float(focal[1]))
    with np.errstate(invalid="ignore"):
        valid = depth > 0
    if depth.dtype.kind == "f":
        valid &= np.isfinite(depth)
    if mask is not None:
        valid &= mask
    from ._rgbd_kernel import backproject

    rgb = None if rgb is None else np.asarray(rgb)
    same = rgb is not None and rgb.ndim == 3 and rgb.shape[:2] == depth.shape and rgb.dtype == np.uint8
    # y rounded to float32 first, as the release's own writer did (y = 0.766 -> 0.76599997)
    xyz, pixels, colors = backproject(depth, np.ascontiguousarray(valid), int(offset[0]), int(offset[1]), fx, fy,
                                      float(center[0]), float(center[1]), float(depth_scale),
                                      np.ascontiguousarray(rgb) if same else np.empty((1, 1, 0), np.uint8))
    if rgb is None:
        colors = None
    elif not same:
        colors = rgb[pixels[:, 1] - offset[1], pixels[:, 0] - offset[0]]
    return PointCloud(xyz, rgb=colors, pixels=pixels)


def rgbd_to_cloud(
    rgb_path: str | os.PathLike | None,
    depth_path: str | os.PathLike,
    mask_path: str | os.PathLike | None = None,
    loc_path: str | os.PathLike | None = None,
) -> PointCloud:
    """Read a Washington view's images (crop or full frame) into the object's cloud.

    ``loc_path`` (``_loc.txt``) places a crop in the frame; leave it None for full frames.

    Raises
    ------
    CloudFormatError
        If a file is unreadable or the images differ in size (naming both files).
    """
    depth = read_image(depth_path, "depth")
    rgb = None if rgb_path is None else read_image(rgb_path, "rgb")
    mask = None if mask_path is None else read_image(mask_path, "mask")
    for other, other_path in ((rgb, rgb_path), (mask, mask_path)):
        if other is not None and other.shape[:2] != depth.shape:
            raise CloudFormatError(
                other_path,
                f"image is {other.shape[1]}x{other.shape[0]} but depth image {depth_path} is "
                f"{depth.shape[1]}x{depth.shape[0]}",
            )
    offset = (0, 0)
    if loc_path is not None:
        col, row = read_loc(loc_path)
        offset = (col - 1, row - 1)
        w, h = FRAME_SIZE
        if not (0 <= offset[0] < w and 0 <= offset[1] < h):
            raise CloudFormatError(loc_path, f"crop position {col},{row} lies outside the 640x480 frame")
    return depth_to_cloud(depth, rgb, mask, offset=offset)
