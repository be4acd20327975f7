"""``dbn3d predict``: label, confidence and top 3 of clouds, and the inputs a model and a folder stand for."""

from __future__ import annotations

import sys
from pathlib import Path

from .._files import require_readable_folder, walk_folders
from ..errors import Dbn3dError
from ._common import (
    _direction,
    _is_feature_store,
    _named,
    _threshold,
    _trust_flag,
    _warnings_named,
    add_threads_option,
)


def _model_and_inputs(args, inputs: str):
    """MODEL may be a model folder, the word ``pretrained``, or left out: then the first argument is
    already an input and the shipped model is used (``dbn3d predict FILE``)."""
    from ..io.ros import is_recording
    from ..pipeline import Recognizer
    from ..pretrained_model import pretrained

    items = [item for item in (args.model, *getattr(args, inputs)) if item is not None]
    if not items:
        what = ("recognise: give a FRAME (an image pair, a PCD/PLY, a folder or a ROS recording)" if inputs == "frames"
                else "predict: give a FILE (a PCD, PLY, Washington view or a folder of them)")
        raise ValueError(f"nothing to {what}, after a MODEL or alone for the shipped model")
    first = Path(items[0])
    for item in items:
        require_readable_folder(item)
    models_later = [p for p in items[1:] if (Path(p) / "recognizer.json").exists()]
    if models_later and not (first / "recognizer.json").exists():  # dbn3d predict FILE MODEL
        raise ValueError(f"{models_later[0]}: a model given after the {inputs}; the model comes first: "
                         f"dbn3d {'scene' if inputs == 'frames' else 'predict'} MODEL {inputs.upper()[:-1]}...")
    if items[0] == "pretrained":
        return pretrained(), _expand_inputs(items[1:], inputs)
    if inputs == "frames" and is_recording(first):  # dbn3d scene RECORDING --topic T: the shipped model
        return pretrained(), _expand_inputs(items, inputs)
    if first.is_dir() and not (first / "recognizer.json").exists() and not _is_feature_store(first) \
            and _folder_inputs(first, inputs):  # dbn3d predict FOLDER: the folder's clouds, the shipped model
        return pretrained(), _expand_inputs(items, inputs)
    if (first / "recognizer.json").exists() or first.is_dir() or first.suffix.lower() not in (".pcd", ".ply", ".png", ".txt"):
        if len(items) < 2:
            if first.is_dir() and not (first / "recognizer.json").exists() and not _is_feature_store(first):
                raise ValueError(f"{first}: neither a model folder (no recognizer.json) nor a folder of "
                                 f"{'frames' if inputs == 'frames' else 'clouds'}")
            if first.is_file():  # one file of a kind dbn3d does not read: the reader's error names it
                return pretrained(), _expand_inputs(items, inputs)
            raise ValueError(f"{items[0]}: give the {inputs} after the model (or leave the model out for the "
                             "shipped one)")
        if not (first / "recognizer.json").exists() and _is_feature_store(first):
            raise ValueError(f"{first}: a feature store, not a model; train one from it first "
                             f"(dbn3d train {first} -o MODEL --task category)")
        return Recognizer.load(first, trust_unverified=args.trust_unverified), _expand_inputs(items[1:], inputs)
    return pretrained(), _expand_inputs(items, inputs)


def _natural(path: Path):
    """Sort key: ``table_1_2`` before ``table_1_10``."""
    import re

    return [(0, int(t), "") if t.isdigit() else (1, 0, t) for t in re.split(r"(\d+)", str(path))]


def _folder_inputs(folder: Path, inputs: str) -> list[str]:
    """What ``dbn3d predict`` (``inputs="files"``) or ``dbn3d scene`` (``"frames"``) reads of a folder,
    in natural order: for predict one file per Washington view under it (its PCD, else its crop, else
    its full frame) and every other ``.pcd`` / ``.ply``; for scene every image frame (``X.png`` beside
    ``X_depth.png``) and every ``.pcd`` / ``.ply``."""
    from ..datasets.washington import scan

    files = [sub / name for sub, names in walk_folders(folder) for name in names]
    clouds = [p for p in files if p.suffix.lower() in (".pcd", ".ply") and p.is_file()]
    if inputs == "frames":
        frames = [p for p in files if p.suffix.lower() == ".png" and not p.stem.endswith("_depth")
                  and p.with_name(p.stem + "_depth.png").is_file()]
        return [str(p) for p in sorted(frames + clouds, key=_natural)]
    taken = {f for v in scan(folder, releases="all") for f in v.paths.values()}
    files = [v.paths.get("pcd") or v.paths["depth"] for v in scan(folder)]
    return [str(p) for p in sorted(files + [p for p in clouds if p not in taken], key=_natural)]


def _expand_inputs(items, inputs: str) -> list[str]:
    """``items`` with every folder replaced by its inputs (:func:`_folder_inputs`); a folder with none
    is an error naming it."""
    from ..io.ros import is_recording

    out = []
    for item in items:
        p = Path(item)
        if p.is_dir() and not (inputs == "frames" and is_recording(p)):  # a ROS 2 bag is one input
            found = _folder_inputs(p, inputs)
            if not found:
                what = "image frames (X.png + X_depth.png), PCD or PLY files" if inputs == "frames" else \
                    "PCD, PLY or Washington views"
                raise ValueError(f"{p}: a folder without {what}")
            out.extend(found)
        else:
            out.append(item)
    return out


def _predict_file(model, path, up=None) -> dict:
    """One file's ``dbn3d predict`` entry: label, confidence, top 3 and timings, or its error."""
    import time

    from ..io import read_cloud
    from ..orientation import camera_up, turn_up
    from ..prediction import predictions

    t0 = time.perf_counter()
    try:
        cloud = read_cloud(path)
        cloud = turn_up(cloud, up if up is not None else camera_up(cloud)[0])
    except (Dbn3dError, ValueError) as exc:
        return {"file": path, "error": str(exc).splitlines()[0]}
    t_read = time.perf_counter() - t0
    try:  # one file's problem (no colour for CSHOT, ...) is that file's result, not the batch's
        desc = model.describe(cloud)
        t = time.perf_counter()
        whole = None if desc.global_descriptor is None else desc.global_descriptor[None]
        proba = model.proba_from_descriptors([desc.descriptors], whole)[0]
        t_classify = time.perf_counter() - t
    except (Dbn3dError, ValueError) as exc:
        return {"file": path, "error": str(exc).splitlines()[0]}
    # the stages, and the file's total from reading to its label (the first file's stages also carry the
    # one-time loading of the numba kernels and the network)
    seconds = {"read": t_read, **{k: v for k, v in desc.seconds.items() if k != "total"}, "classifier": t_classify}
    seconds["total"] = time.perf_counter() - t0
    entry = {"file": path, "points": desc.n_points, "keypoints": desc.n_keypoints, "descriptors":
             len(desc.descriptors), "seconds": seconds}
    entry.update(predictions(model, proba[None], [desc])[0].to_json())  # unknown below the model's threshold
    return entry


def cmd_predict(args) -> int:
    import json

    model, args.files = _model_and_inputs(args, "files")
    model.unknown_threshold_ = model.rejection_threshold(args.min_confidence)  # the option overrides the model's
    results = []
    from tqdm.auto import tqdm

    # a folder of a whole dataset is hours of work: a bar on stderr once a run takes over 2 s
    for path in tqdm(args.files, desc="predicting", unit="file", file=sys.stderr, delay=2, leave=False,
                     disable=len(args.files) < 2):
        notes = []
        with _warnings_named(path, notes):
            entry = _predict_file(model, path, args.up)
        if notes:
            entry["warnings"] = notes
        results.append(entry)
    failed = sum("error" in r for r in results)
    for r in results:
        if "error" in r:
            r["error"] = _named(r["file"], r["error"])
            print(f"dbn3d: error: {r['error']}", file=sys.stderr)
    if args.json:
        print(json.dumps(results, indent=1))
    else:
        print(f"{'file':<40} {'label':<16} {'conf':>6}  top-3")
        for r in results:
            if "error" in r:  # the reason is on stderr, once
                print(f"{Path(r['file']).name:<40} {'error':<16}")
                continue
            conf = "" if r["confidence"] is None else f"{r['confidence']:.3f}"
            top3 = ", ".join(f"{c} {p:.2f}" for c, p in r["top3"]) or f"({r.get('reason', '')})"
            print(f"{Path(r['file']).name:<40} {r['label']:<16} {conf:>6}  {top3}")
            if r["top3"] and r.get("reason"):  # why a view with a confidence is unknown
                print(f"{'':<40} {'':<16} {'':>6}  ({r['reason']})")
    return 2 if failed else 0


def add_commands(sub) -> None:
    """Add ``predict`` to the subparsers ``sub``."""
    p = sub.add_parser("predict", help="label, confidence and top-3 of clouds (PCD, PLY, Washington crops)",
                       description="MODEL: a model folder, or 'pretrained' / left out for the shipped 14-category "
                       "model (trained on generated data only; see docs/shipped-model.md). FILE: a PCD, PLY or "
                       "Washington view file, or a folder: its PCD/PLY files and Washington views, one file a view. "
                       "Clouds are read in their own axes; a model whose whole view reads the camera's up (the "
                       "shipped one: shape-upright) takes +z for it, as in the Washington views: give --up for "
                       "clouds in other axes (0,-1,0 for a camera's optical frame).")
    p.add_argument("model", nargs="?", metavar="MODEL", help="a model folder (dbn3d train), or pretrained / absent: the shipped model")
    p.add_argument("files", nargs="*", metavar="FILE", help="object clouds (PCD, PLY, Washington crops) or folders of them")
    p.add_argument("--json", action="store_true", help="JSON output with per-stage times")
    p.add_argument("--min-confidence", type=_threshold, default=None, metavar="T|auto",
                   help="answer 'unknown' when the highest posterior is below T; auto: the threshold calibrated "
                        "on held-out training views (5%% of them rejected) (default: the model's own, dbn3d "
                        "train --unknown-threshold; the shipped model's is its calibrated one)")
    p.add_argument("--up", type=_direction, default=None, metavar="X,Y,Z",
                   help="the camera's up in the files' axes: the clouds are turned so that it is +z before they "
                        "are described (0,-1,0: a camera's optical frame, as ROS and PCL save it; default: read from "
                        "the rows of a cloud whose points carry their pixels, an organised PCD or a Washington view, "
                        "else from where its points lie: ahead along +z, an optical frame; along -z, OpenGL's, y up; "
                        "along +y or +x, z up)")
    _trust_flag(p)
    add_threads_option(p)
    p.set_defaults(func=cmd_predict)
