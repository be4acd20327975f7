"""Pictures: a cloud seen from its camera, coloured by RGB or depth, with keypoints; labelled boxes
drawn on an image; every matplotlib figure as PNG bytes."""

from __future__ import annotations

import io
import zlib
from pathlib import Path

import numpy as np

from ._atomic import atomic_write_bytes
from .cloud import PointCloud, as_cloud
from .io.rgbd import KINECT_CENTER, KINECT_FOCAL


def pyplot():
    """matplotlib's pyplot on the Agg backend (no display needed)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def figure_png(fig, dpi: int = 100, format: str = "png") -> bytes:  # noqa: A002 - matplotlib's name
    """The PNG (or ``format``: a :data:`PICTURE_FORMATS` value) bytes of a matplotlib figure, which
    is then closed: every picture dbn3d writes (clouds with keypoints, confusion matrices, report
    figures, scenes) ends here."""
    buf = io.BytesIO()
    fig.savefig(buf, format=format, dpi=dpi)
    pyplot().close(fig)
    return buf.getvalue()


PICTURE_FORMATS = {".png": "png", ".jpg": "jpg", ".jpeg": "jpg", ".svg": "svg", ".pdf": "pdf"}


def picture_format(path) -> str:
    """The picture format a file name asks for, by its extension (ValueError for another one)."""
    suffix = Path(path).suffix.lower()
    if suffix not in PICTURE_FORMATS:
        raise ValueError(f"{path}: pictures are written as {', '.join(PICTURE_FORMATS)}; not {suffix or 'no extension'}")
    return PICTURE_FORMATS[suffix]

__all__ = ["project", "render_cloud", "load_keypoints", "figure_png", "pyplot"]


def _axes(xyz: np.ndarray) -> str:
    """'washington' (y forward, z up) or 'camera' (z forward, y down), from where the points lie."""
    med = np.median(xyz, axis=0)
    return "washington" if med[1] > abs(med[2]) and med[1] > 0 else "camera"


def project(xyz: np.ndarray, axes: str) -> tuple[np.ndarray, np.ndarray]:
    """Pixel coordinates (n, 2) and depth (n,) of points with the Kinect intrinsics."""
    f, (cx, cy) = KINECT_FOCAL, KINECT_CENTER
    if axes == "washington":
        depth = xyz[:, 1]
        return np.c_[cx + xyz[:, 0] * f / depth, cy - xyz[:, 2] * f / depth], depth
    depth = xyz[:, 2]
    return np.c_[cx + xyz[:, 0] * f / depth, cy + xyz[:, 1] * f / depth], depth


def load_keypoints(path) -> np.ndarray:
    """Keypoint positions (k, 3) from .npy, .csv/.txt (first three columns) or a cloud file.

    Raises
    ------
    CloudFormatError
        Naming the file: no keypoint in it, fewer than three columns, or values that are not
        numbers.
    """
    from .errors import CloudFormatError

    p = Path(path)
    if p.suffix == ".npy":
        try:
            arr = np.load(p, allow_pickle=False)
        except ValueError as exc:
            raise CloudFormatError(p, f"not a numeric .npy array ({str(exc).splitlines()[0]})") from None
    elif p.suffix in (".csv", ".txt"):
        text = [line for line in p.read_text(errors="replace").splitlines() if line.strip()]
        skip = 1 if text and any(c.isalpha() for c in text[0]) else 0
        if len(text) <= skip:
            raise CloudFormatError(p, "no keypoint in the file (a header line at most)")
        try:
            arr = np.loadtxt(text[skip:], delimiter="," if "," in text[skip] else None, ndmin=2)
        except ValueError as exc:
            raise CloudFormatError(p, f"keypoints must be numbers, x y z a line ({str(exc).splitlines()[0]})") from None
    else:
        from .io import read_cloud

        arr = read_cloud(p).xyz
    arr = np.asarray(arr)
    if arr.dtype.kind not in "iuf" or arr.ndim != 2 or arr.shape[1] < 3:
        raise CloudFormatError(p, f"keypoints must be rows of x y z; the file holds an array of shape {arr.shape}")
    return arr.astype(np.float32)[:, :3]


def render_cloud(cloud: PointCloud, output, *, color: str = "rgb", keypoints=None, title: str | None = None,
                 size: int = 480) -> Path:
    """Write a picture of ``cloud`` seen from its camera (z-buffered splats), keypoints as red rings:
    PNG, or JPEG, SVG or PDF by ``output``'s extension."""
    fmt = picture_format(output)
    cloud = as_cloud(cloud, "render_cloud")
    plt = pyplot()

    cloud = cloud.select(cloud.finite_mask()) if not cloud.dense else cloud
    if len(cloud) == 0:
        raise ValueError("render_cloud: the cloud has no valid points")
    axes = _axes(cloud.xyz)
    px, depth = project(cloud.xyz, axes)
    if cloud.pixels is not None:
        px = cloud.pixels.astype(float)
    lo, hi = px.min(axis=0) - 5, px.max(axis=0) + 5
    scale = size / max(hi - lo)
    w, h = (np.ceil((hi - lo) * scale)).astype(int) + 1
    ij = ((px - lo) * scale).astype(int)
    radius = max(1, int(np.ceil(scale / 2)))
    zbuf = np.full((h, w), np.inf)
    image = np.ones((h, w, 3))
    if color == "rgb" and cloud.has_color:
        values = cloud.rgb / 255.0
    else:
        d = (depth - depth.min()) / max(np.ptp(depth), 1e-9)
        values = plt.get_cmap("viridis")(1 - d)[:, :3]
    order = np.argsort(-depth)  # far first, near points overwrite
    for dy in range(-radius, radius + 1):
        for dx in range(-radius, radius + 1):
            x = np.clip(ij[order, 0] + dx, 0, w - 1)
            y = np.clip(ij[order, 1] + dy, 0, h - 1)
            closer = depth[order] <= zbuf[y, x]
            zbuf[y[closer], x[closer]] = depth[order][closer]
            image[y[closer], x[closer]] = values[order][closer]
    fig, ax = plt.subplots(figsize=(w / 100 + 0.2, h / 100 + 0.5), dpi=100)
    ax.imshow(image, interpolation="nearest")
    if keypoints is not None and len(keypoints):
        kpx, _ = project(np.asarray(keypoints, np.float32)[:, :3], axes)
        k = (kpx - lo) * scale
        ax.scatter(k[:, 0], k[:, 1], s=40, facecolors="none", edgecolors="red", linewidths=1.2)
    ax.set_title(f"{title or ''}  {len(cloud)} points" + (f", {len(keypoints)} keypoints" if keypoints is not None else ""),
                 fontsize=8)
    ax.axis("off")
    fig.tight_layout()
    atomic_write_bytes(output, figure_png(fig, format=fmt))
    return Path(output)


_BOX_PALETTE = [(230, 25, 75), (60, 180, 75), (255, 225, 25), (0, 130, 200), (245, 130, 48), (145, 30, 180),
                (70, 240, 240), (240, 50, 230), (210, 245, 60), (250, 190, 212)]


def draw_boxes(image: np.ndarray, boxes, *, thin=()) -> np.ndarray:
    """A copy of ``image`` (H, W, 3) uint8 with labelled boxes drawn on it.

    ``boxes``: (top, bottom, left, right, text, key) each, image rows and columns 1-based and
    inclusive, outlined 2 pixels wide in the colour of ``key`` (one colour a key, the same in every
    picture; grey for a key of None) under a tab holding ``text``; ``thin``: (top, bottom, left,
    right) boxes outlined 1 pixel wide in white (the ground truth of a scene).
    """
    from PIL import Image, ImageDraw

    im = Image.fromarray(np.array(image, dtype=np.uint8))
    draw = ImageDraw.Draw(im)
    for top, bottom, left, right in thin:
        draw.rectangle([left - 1, top - 1, right - 1, bottom - 1], outline=(255, 255, 255), width=1)
    for top, bottom, left, right, text, key in boxes:
        colour = (160, 160, 160) if key is None else _BOX_PALETTE[zlib.crc32(str(key).encode()) % len(_BOX_PALETTE)]
        draw.rectangle([left - 1, top - 1, right - 1, bottom - 1], outline=colour, width=2)
        ty = max(top - 12, 0)
        draw.rectangle([left - 1, ty, left - 1 + draw.textlength(text) + 4, ty + 11], fill=colour)
        draw.text((left + 1, ty), text, fill=(0, 0, 0))
    return np.asarray(im)
