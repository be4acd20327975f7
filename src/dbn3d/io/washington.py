"""The files of one Washington RGB-D Object Dataset view (Lai, Bo, Ren and Fox, ICRA 2011), read as a cloud.

A view's name is ``<category>_<instance>_<video>_<frame>``; its files, by release:

* cropped (``rgbd-dataset``): ``<name>_crop.png``, ``_depthcrop.png`` (mm), ``_maskcrop.png``,
  ``_loc.txt`` (1-based ``col,row`` of the crop in the 640x480 frame);
* full frame (``rgbd-dataset_full``): ``<name>.png``, ``_depth.png``, ``_mask.png``;
* segmented point clouds (``rgbd-dataset_pcd_ascii``): ``<name>.pcd``, fields ``x y z rgb imX imY``.

This module owns that file format; :mod:`dbn3d.datasets.washington` finds the views of a
dataset tree, its protocols' trials, and re-exports these names.
"""

from __future__ import annotations

import os
import re
from dataclasses import dataclass, field
from pathlib import Path

from ..cloud import PointCloud
from ..errors import CloudFormatError
from .pcd import read_pcd
from .rgbd import rgbd_to_cloud

__all__ = ["View", "KINDS", "SUFFIXES", "parse_view_name", "classify_file", "view_from_path", "load_view"]

_NAME = re.compile(r"^(?P<category>[a-z][a-z_]*?)_(?P<instance>\d+)_(?P<video>\d+)_(?P<frame>\d+)$")
SUFFIXES = {
    "crop": {"rgb": "_crop.png", "depth": "_depthcrop.png", "mask": "_maskcrop.png", "loc": "_loc.txt"},
    "full": {"rgb": ".png", "depth": "_depth.png", "mask": "_mask.png", "loc": "_loc.txt"},
    "pcd": {"pcd": ".pcd"},
}
KINDS = tuple(SUFFIXES)


@dataclass(frozen=True, order=True)
class View:
    """One view (frame) of one object instance.

    Attributes
    ----------
    category : str
        e.g. ``"cell_phone"``.
    instance : str
        e.g. ``"cell_phone_1"``.
    video : int
        1, 2 or 4.
    frame : int
        1-based frame number in the video.
    kind : {"crop", "full", "pcd"}
        Which release the files belong to.
    paths : dict of str to Path
        The view's files by role (``rgb``, ``depth``, ``mask``, ``loc`` or ``pcd``).
    """

    category: str
    instance: str
    video: int
    frame: int
    kind: str
    paths: dict = field(default_factory=dict, compare=False, hash=False)

    @property
    def name(self) -> str:
        """``<instance>_<video>_<frame>``, the dataset's own name for the view."""
        return f"{self.instance}_{self.video}_{self.frame}"

    @property
    def view_id(self) -> str:
        """A unique id: the name plus the release kind."""
        return f"{self.name}:{self.kind}"


def parse_view_name(name: str) -> tuple[str, str, int, int]:
    """Split ``cell_phone_1_2_33`` into (``"cell_phone"``, ``"cell_phone_1"``, 2, 33).

    Raises
    ------
    ValueError
        If the name is not of the form ``<category>_<instance>_<video>_<frame>``.
    """
    m = _NAME.match(name)
    if not m:
        raise ValueError(f"not a Washington view name: {name!r}")
    cat = m["category"]
    return cat, f"{cat}_{int(m['instance'])}", int(m["video"]), int(m["frame"])


def classify_file(filename: str) -> tuple[str, str, str] | None:
    """(view name, kind, role) of a file name (``"bowl_1_1_1_depthcrop.png"`` -> ``("bowl_1_1_1", "crop",
    "depth")``), or None if it is no view file."""
    # longest suffixes first: "_depthcrop.png" before "_crop.png" before ".png"
    candidates = []
    for kind, roles in SUFFIXES.items():
        for role, suffix in roles.items():
            if filename.endswith(suffix):
                candidates.append((len(suffix), kind, role, filename[: -len(suffix)]))
    for _, kind, role, stem in sorted(candidates, reverse=True):
        if _NAME.match(stem):
            return stem, kind, role
    return None


def view_from_path(path: str | os.PathLike) -> View:
    """The view that a single file (any of its images, its loc or its PCD) belongs to."""
    p = Path(path)
    hit = classify_file(p.name)
    if hit is None:
        raise CloudFormatError(p, f"a {p.suffix or 'file without extension'} file dbn3d reads only as one of a Washington view's "
                                  "files (<category>_<instance>_<video>_<frame>_crop.png, _depthcrop.png, _loc.txt ...); "
                                  "clouds are .pcd or .ply")
    stem, kind, _ = hit
    if kind == "full" and (p.parent / f"{stem}_depthcrop.png").exists():
        kind = "crop"
    roles = {role: p.parent / f"{stem}{suffix}" for role, suffix in SUFFIXES[kind].items()}
    roles = {r: q for r, q in roles.items() if q.exists()}
    if kind == "full":
        roles.pop("loc", None)
    if kind != "pcd" and "depth" not in roles:
        raise CloudFormatError(p, f"view {stem} has no depth image beside it")
    category, instance, video, frame = parse_view_name(stem)
    return View(category, instance, video, frame, kind, roles)


def load_view(view: View) -> PointCloud:
    """Read a view as the object's point cloud in the PCD release's axes.

    Crops and full frames are back-projected (mask applied, zero depth dropped) with
    f = 570.3 px and centre (320, 240): y forward, x right, z up, metres, with colour and
    frame pixel coordinates. PCD views are read as they are.

    Raises
    ------
    CloudFormatError
        If a file is missing or malformed.
    """
    if view.kind == "pcd":
        return read_pcd(view.paths["pcd"])
    if "mask" not in view.paths:
        import warnings

        from ..errors import Dbn3dWarning

        warnings.warn(f"{view.paths['depth']}: no object mask beside it; the whole {view.kind} is read, "
                      "background included", Dbn3dWarning, stacklevel=2)
    return rgbd_to_cloud(view.paths.get("rgb"), view.paths["depth"], view.paths.get("mask"),
                         view.paths.get("loc"))
