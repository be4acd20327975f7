"""The Washington RGB-D Object Dataset (Lai, Bo, Ren and Fox, ICRA 2011) on disk.

Three releases are understood, under a root laid out as ``<category>/<category>_<instance>/``
(or a flat folder of PCD files):

* cropped (``rgbd-dataset``): ``<name>_crop.png``, ``_depthcrop.png`` (mm), ``_maskcrop.png``,
  ``_loc.txt`` (1-based ``col,row`` of the crop in the 640x480 frame);
* full frame (``rgbd-dataset_full``): ``<name>.png``, ``_depth.png``, ``_mask.png``;
* segmented point clouds (``rgbd-dataset_pcd_ascii``): ``<name>.pcd``, fields ``x y z rgb imX imY``.

A view's name is ``<category>_<instance>_<video>_<frame>`` (1-based instance and frame;
videos 1, 2 and 4, video 2 being the 45 degree elevation).
"""

from __future__ import annotations

import os
import re
from collections import defaultdict
from dataclasses import dataclass, field
from pathlib import Path

from ..cloud import PointCloud
from ..errors import CloudFormatError
from ..io.pcd import read_pcd
from ..io.rgbd import rgbd_to_cloud
from . import CATEGORIES

__all__ = ["View", "scan", "load_view", "read_trials", "parse_view_name", "view_from_path", "CATEGORIES"]

#: The ten categories of the paper.

_NAME = re.compile(r"^(?P<category>[a-z][a-z_]*?)_(?P<instance>\d+)_(?P<video>\d+)_(?P<frame>\d+)$")
_SUFFIXES = {
    "crop": {"rgb": "_crop.png", "depth": "_depthcrop.png", "mask": "_maskcrop.png", "loc": "_loc.txt"},
    "full": {"rgb": ".png", "depth": "_depth.png", "mask": "_mask.png", "loc": "_loc.txt"},
    "pcd": {"pcd": ".pcd"},
}
KINDS = tuple(_SUFFIXES)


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


def _classify(filename: str) -> tuple[str, str, str] | None:
    """(view name, kind, role) of a file name, or None if it is no view file."""
    # longest suffixes first: "_depthcrop.png" before "_crop.png" before ".png"
    candidates = []
    for kind, roles in _SUFFIXES.items():
        for role, suffix in roles.items():
            if filename.endswith(suffix):
                candidates.append((len(suffix), kind, role, filename[: -len(suffix)]))
    for _, kind, role, stem in sorted(candidates, reverse=True):
        if _NAME.match(stem):
            return stem, kind, role
    return None


def scan(root: str | os.PathLike, *, every: int = 1, kinds: tuple[str, ...] | None = None) -> list[View]:
    """Find every view under ``root`` in any of the three releases.

    Parameters
    ----------
    root : str or path-like
        A dataset folder (or a single instance folder, or a flat folder of PCDs).
    every : int, default=1
        Keep frames 1, 1 + every, 1 + 2*every, ...: ``every=5`` is the standard protocols'
        subsampling.
    kinds : tuple of {"crop", "full", "pcd"}, optional
        Restrict to these releases.

    Returns
    -------
    list of View
        Sorted by category, instance, video, frame, kind. A crop or full-frame view is
        listed only when its depth image is present.
    """
    root = Path(root)
    if not root.is_dir():
        raise CloudFormatError(root, "dataset root is not a folder")
    if every < 1:
        raise ValueError(f"scan: every must be >= 1, got {every}")
    # files grouped by (folder, view name, release); a "_loc.txt" belongs to the crop or
    # full-frame view beside it, so it is attached once the folder has been read
    found: dict[tuple[Path, str, str], dict[str, Path]] = defaultdict(dict)
    locs: dict[tuple[Path, str], Path] = {}
    seen = set()  # (device, inode) of every folder walked: links are followed, cycles are not
    for dirpath, dirnames, filenames in os.walk(root, followlinks=True):
        st = os.stat(dirpath)
        if (st.st_dev, st.st_ino) in seen:
            dirnames[:] = []
            continue
        seen.add((st.st_dev, st.st_ino))
        folder = Path(dirpath)
        for fn in filenames:
            hit = _classify(fn)
            if hit is None:
                continue
            stem, kind, role = hit
            if role == "loc":
                locs[(folder, stem)] = folder / fn
            elif kinds is None or kind in kinds:
                found[(folder, stem, kind)][role] = folder / fn
    views = []
    for (folder, stem, kind), roles in found.items():
        if kind != "pcd" and "depth" not in roles:
            continue
        if kind == "crop" and (folder, stem) in locs:
            roles["loc"] = locs[(folder, stem)]
        category, instance, video, frame = parse_view_name(stem)
        if (frame - 1) % every:
            continue
        views.append(View(category, instance, video, frame, kind, dict(roles)))
    return sorted(views)


def view_from_path(path: str | os.PathLike) -> View:
    """The view that a single file (any of its images, its loc or its PCD) belongs to."""
    p = Path(path)
    hit = _classify(p.name)
    if hit is None:
        raise CloudFormatError(p, "not a Washington view file (<category>_<instance>_<video>_<frame>...)")
    stem, kind, _ = hit
    if kind == "full" and (p.parent / f"{stem}_depthcrop.png").exists():
        kind = "crop"
    roles = {role: p.parent / f"{stem}{suffix}" for role, suffix in _SUFFIXES[kind].items()}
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


def read_trials(folder: str | os.PathLike) -> list[dict[str, str]]:
    """Read the category-recognition trials (``trial_1.txt`` ... ``trial_10.txt``).

    Returns
    -------
    list of dict
        One dict per trial, in trial order, mapping each category to its held-out instance
        (``{"apple": "apple_3", ...}``).
    """
    folder = Path(folder)
    files = sorted(folder.glob("trial_*.txt"), key=lambda p: int(re.sub(r"\D", "", p.stem) or 0))
    if not files:
        raise CloudFormatError(folder, "no trial_*.txt files")
    trials = []
    for path in files:
        trial = {}
        for line_no, line in enumerate(path.read_text(encoding="ascii", errors="replace").splitlines(), 1):
            name = line.strip()
            if not name:
                continue
            m = re.fullmatch(r"([a-z][a-z_]*?)_(\d+)", name)
            if not m:
                raise CloudFormatError(path, f"line {line_no}: expected '<category>_<instance>', got {name[:40]!r}")
            trial[m[1]] = name
        trials.append(trial)
    return trials
