"""The Washington RGB-D Object Dataset (Lai, Bo, Ren and Fox, ICRA 2011) on disk: the views of a
dataset tree and the protocols' trials (one view's files and reading them: :mod:`dbn3d.io.washington`).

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
from itertools import pairwise
from pathlib import Path

from .._files import walk_folders
from ..errors import CloudFormatError
from ..io.washington import KINDS, View, classify_file, load_view, parse_view_name, view_from_path
from . import CATEGORIES

__all__ = ["View", "KINDS", "RELEASE_PREFERENCE", "scan", "pick_views", "load_view", "read_trials", "parse_view_name",
           "view_from_path", "CATEGORIES"]

# the release read when a view is in several: the dataset's own segmented cloud, then the crop
RELEASE_PREFERENCE = ("pcd", "crop", "full")

def scan(root: str | os.PathLike, *, every: int = 1, kinds: tuple[str, ...] = RELEASE_PREFERENCE,
         releases: str = "best") -> list[View]:
    """Find every view under ``root`` in any of the three releases.

    Parameters
    ----------
    root : str or path-like
        A dataset folder (or a single instance folder, or a flat folder of PCDs).
    every : int, default=1
        Keep frames 1, 1 + every, 1 + 2*every, ...: ``every=5`` is the standard protocols'
        subsampling.
    kinds : tuple of {"crop", "full", "pcd"}, default=("pcd", "crop", "full")
        The releases to read, in order of preference.
    releases : {"best", "all"}, default="best"
        ``"best"``: one View per view name, of the first release in ``kinds`` order that holds
        it, so that a dataset with both the crops and the PCDs of a view (as ``dbn3d generate``
        writes them) gives each view once, as ``dbn3d extract`` takes it. ``"all"``: one View per
        release present.

    Returns
    -------
    list of View
        Sorted by category, instance, video, frame, kind. A crop or full-frame view is
        listed only when its depth image is present.
    """
    if releases not in ("best", "all"):
        raise ValueError(f"scan: releases must be 'best' or 'all', got {releases!r}")
    unknown = sorted(set(kinds) - set(KINDS))
    if unknown:
        raise ValueError(f"scan: unknown release {unknown[0]!r} (known: {', '.join(KINDS)})")
    root = Path(root)
    if not root.is_dir():
        raise CloudFormatError(root, "dataset root is not a folder" if root.exists() else "no such folder")
    if every < 1:
        raise ValueError(f"scan: every must be >= 1, got {every}")
    # files grouped by (folder, view name, release); a "_loc.txt" belongs to the crop or
    # full-frame view beside it, so it is attached once the folder has been read
    found: dict[tuple[Path, str, str], dict[str, Path]] = defaultdict(dict)
    locs: dict[tuple[Path, str], Path] = {}
    for folder, filenames in walk_folders(root):
        for fn in filenames:
            hit = classify_file(fn)
            if hit is None:
                continue
            stem, kind, role = hit
            if role == "loc":
                locs[(folder, stem)] = folder / fn
            elif kind in kinds:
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
    return sorted(views) if releases == "all" else pick_views(views, kinds)


def pick_views(views: list[View], kinds: tuple[str, ...] = RELEASE_PREFERENCE) -> list[View]:
    """One view per name: the first release in ``kinds`` order that holds it (views of other
    releases are dropped), sorted."""
    best: dict[str, View] = {}
    rank = {k: i for i, k in enumerate(kinds)}
    for v in views:
        if v.kind not in rank:
            continue
        if v.name not in best or rank[v.kind] < rank[best[v.name].kind]:
            best[v.name] = v
    return sorted(best.values())


def read_trials(path: str | os.PathLike) -> list[dict[str, str]]:
    """Read the category-recognition trials: the dataset's ``testinstance_ids.txt`` (one file, each
    trial under a title line such as ``******Trial 1******``) or a folder of ``trial_1.txt`` ...
    ``trial_10.txt`` (one held-out instance a line).

    Returns
    -------
    list of dict
        One dict per trial, in trial order, mapping each category to its held-out instance
        (``{"apple": "apple_3", ...}``).
    """
    path = Path(path)
    if path.is_file():
        return _read_trials_file(path)
    if not path.exists():
        raise CloudFormatError(path, "no such file or folder (give testinstance_ids.txt or a folder of trial_*.txt)")
    files = sorted(path.glob("trial_*.txt"), key=lambda p: int(re.sub(r"\D", "", p.stem) or 0))
    if not files:
        raise CloudFormatError(path, "no trial_*.txt files (give testinstance_ids.txt or a folder of trial_*.txt)")
    return [_trial(f, f.read_text(encoding="ascii", errors="replace").splitlines()) for f in files]


def _trial(path: Path, lines, first_line: int = 1) -> dict[str, str]:
    """{category: held-out instance} from ``lines`` of instance names (blank lines skipped)."""
    trial = {}
    for line_no, line in enumerate(lines, first_line):
        name = line.strip()
        if not name:
            continue
        m = re.fullmatch(r"([a-z][a-z_]*?)_(\d+)", name)
        if not m:
            raise CloudFormatError(path, f"line {line_no}: expected '<category>_<instance>', got {name[:40]!r}")
        trial[m[1]] = name
    return trial


_TRIAL_TITLE = re.compile(r"\*{3,}\s*([^*]*?)\s*\*{3,}")


def _read_trials_file(path: Path) -> list[dict[str, str]]:
    """The trials of one ``testinstance_ids.txt``: a title line of asterisks around ``Trial N``
    starts each trial; the instance names follow it."""
    lines = path.read_text(encoding="ascii", errors="replace").splitlines()
    starts = [(i, m[1]) for i, line in enumerate(lines) if (m := _TRIAL_TITLE.fullmatch(line.strip()))]
    if not starts:
        raise CloudFormatError(path, "no trial title line (such as '******Trial 1******') in the file")
    if any(line.strip() for line in lines[:starts[0][0]]):
        raise CloudFormatError(path, f"line 1: expected a trial title such as '******Trial 1******', got "
                                     f"{lines[0].strip()[:40]!r}")
    trials = []
    for (start, title), (end, _) in pairwise([*starts, (len(lines), "")]):
        trial = _trial(path, lines[start + 1:end], start + 2)
        if not trial:
            raise CloudFormatError(path, f"trial {title!r} names no instance")
        trials.append(trial)
    return trials
