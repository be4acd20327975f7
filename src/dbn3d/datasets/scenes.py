"""The Washington RGB-D Scenes dataset (v1) on disk: frames and their ground-truth boxes.

Layout (Lai, Bo, Ren, Fox, "Detection-based object labeling in 3D scenes", ICRA 2012)::

    <root>/<group>/<scene>.mat                 labels of every frame of the scene
    <root>/<group>/<scene>/<scene>_<f>.png     colour, 640x480 RGB8
    <root>/<group>/<scene>/<scene>_<f>_depth.png  depth, uint16 millimetres, 0 = no reading

``<scene>.mat`` holds one variable ``bboxes``: a 1xF cell array, entry ``f - 1`` for frame ``f``,
each a struct array (1xK; empty for a frame without objects) with fields ``category`` (str),
``instance`` (int), ``top``, ``bottom``, ``left``, ``right`` (image rows and columns, 1-based and
inclusive, the MATLAB convention: frame 26 of ``table_1`` has its bowl on rows 303-414).
:func:`write_scene_labels` writes the same layout (``dbn3d generate --scenes`` uses it).
"""

from __future__ import annotations

import os
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import SceneFormatError

__all__ = ["SceneBox", "SceneFrameRecord", "SceneFormatError", "read_scene_labels", "write_scene_labels",
           "scan_scenes", "FIELDS"]

FIELDS = ("category", "instance", "top", "bottom", "left", "right")


@dataclass(frozen=True)
class SceneBox:
    """One labelled object: category, instance and its image box (1-based, inclusive)."""

    category: str
    instance: int
    top: int
    bottom: int
    left: int
    right: int

    def as_tuple(self) -> tuple[int, int, int, int]:
        return self.top, self.bottom, self.left, self.right


@dataclass(frozen=True)
class SceneFrameRecord:
    """A frame on disk: scene name, frame number (1-based), its colour image and its boxes."""

    scene: str
    frame: int
    rgb: Path
    depth: Path
    boxes: tuple[SceneBox, ...]

    @property
    def name(self) -> str:
        return f"{self.scene}_{self.frame}"


def _scalar(value, path, where):
    arr = np.asarray(value).ravel()
    if arr.size != 1:
        raise SceneFormatError(path, f"{where}: expected one value, got {arr.size}")
    return arr[0]


def read_scene_labels(path: str | os.PathLike) -> dict[int, tuple[SceneBox, ...]]:
    """Boxes of every frame of one scene: ``{frame number (1-based): (SceneBox, ...)}``.

    Raises
    ------
    SceneFormatError
        If the file is not a MATLAB file, has no ``bboxes`` cell array, or an entry lacks a
        field or holds an impossible box (naming the file and the frame).
    """
    from scipy.io import loadmat
    from scipy.io.matlab import MatReadError

    p = Path(path)
    try:
        data = loadmat(p, squeeze_me=False, struct_as_record=True)
    except FileNotFoundError:
        raise SceneFormatError(p, "file not found") from None
    except (MatReadError, ValueError, TypeError, OSError, KeyError, IndexError) as exc:
        raise SceneFormatError(p, f"not a readable MATLAB file: {exc}") from None
    if "bboxes" not in data:
        names = ", ".join(k for k in data if not k.startswith("__")) or "none"
        raise SceneFormatError(p, f"no 'bboxes' variable (an RGB-D Scenes label file has one; found {names})")
    cells = np.asarray(data["bboxes"])
    if cells.dtype != object or cells.ndim != 2 or 1 not in cells.shape:
        raise SceneFormatError(p, f"'bboxes' must be a 1xF cell array, got {cells.dtype} of shape {cells.shape}")
    out = {}
    for f, entry in enumerate(cells.ravel(), start=1):
        entry = np.asarray(entry)
        if entry.size == 0:
            out[f] = ()
            continue
        names = entry.dtype.names
        if names is None or any(k not in names for k in FIELDS):
            have = ", ".join(names) if names else f"a {entry.dtype} array"
            raise SceneFormatError(p, f"frame {f}: expected a struct with fields {', '.join(FIELDS)}, got {have}")
        boxes = []
        for rec in entry.ravel():
            where = f"frame {f}"
            try:
                category = str(_scalar(rec["category"], p, where))
                values = [int(_scalar(rec[k], p, where)) for k in FIELDS[1:]]
            except (TypeError, ValueError) as exc:
                raise SceneFormatError(p, f"{where}: a field is not a number: {exc}") from None
            instance, top, bottom, left, right = values
            if not (1 <= top <= bottom and 1 <= left <= right):
                raise SceneFormatError(p, f"{where}: impossible box top={top} bottom={bottom} left={left} right={right}")
            boxes.append(SceneBox(category, instance, top, bottom, left, right))
        out[f] = tuple(boxes)
    return out


def write_scene_labels(path: str | os.PathLike, frames: dict[int, list[SceneBox]], n_frames: int) -> None:
    """Write ``<scene>.mat`` in the RGB-D Scenes layout (atomically)."""
    import io

    from scipy.io import savemat

    from .._atomic import atomic_write_bytes

    dtype = [(k, object) for k in FIELDS]
    cells = np.empty((1, n_frames), dtype=object)
    for f in range(1, n_frames + 1):
        boxes = frames.get(f, [])
        if not boxes:
            cells[0, f - 1] = np.zeros((1, 0))
            continue
        rec = np.empty((1, len(boxes)), dtype=dtype)
        for k, b in enumerate(boxes):
            rec[0, k] = (b.category, np.uint16(b.instance), np.uint16(b.top), np.uint16(b.bottom),
                         np.uint16(b.left), np.uint16(b.right))
        cells[0, f - 1] = rec
    buf = io.BytesIO()
    savemat(buf, {"bboxes": cells}, do_compression=True)
    data = bytearray(buf.getvalue())
    # the 116-byte descriptive header holds a creation time: a fixed text keeps files reproducible
    data[:116] = b"MATLAB 5.0 MAT-file, written by dbn3d (RGB-D Scenes v1 labels)".ljust(116)
    atomic_write_bytes(path, bytes(data))


_FRAME = re.compile(r"^(?P<scene>.+)_(?P<frame>\d+)\.png$")


def scan_scenes(root: str | os.PathLike) -> list[SceneFrameRecord]:
    """Every labelled frame with images under ``root`` (a dataset, a group folder or one ``.mat``).

    A frame counts when its colour image, its depth image and its labels exist (the labels may
    cover more frames than the folder holds images for). Ordered by scene, then frame.

    Raises
    ------
    SceneFormatError
        If ``root`` does not exist, or holds no labelled frame.
    """
    root = Path(root)
    if not root.exists():
        raise SceneFormatError(root, "no such file or folder")
    mats = [root] if root.is_file() else sorted(root.rglob("*.mat"))
    records = []
    for mat in mats:
        folder = mat.with_suffix("")
        if not folder.is_dir():
            continue
        labels = read_scene_labels(mat)
        scene = mat.stem
        for png in sorted(folder.glob(f"{scene}_*.png")):
            m = _FRAME.match(png.name)
            if m is None or m["scene"] != scene:
                continue
            f = int(m["frame"])
            depth = png.with_name(f"{scene}_{f}_depth.png")
            if f in labels and depth.exists():
                records.append(SceneFrameRecord(scene, f, png, depth, labels[f]))
    if not records:
        raise SceneFormatError(root, "no labelled RGB-D Scenes frame found (expected <scene>.mat beside a "
                               "<scene>/ folder of <scene>_<f>.png and <scene>_<f>_depth.png)")
    records.sort(key=lambda r: (r.scene, r.frame))
    return records
