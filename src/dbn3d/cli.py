"""The ``dbn3d`` command line: a thin shell over the library.

Every command parses its arguments and calls public functions; errors a user can cause
(bad files, bad arguments) print one line ``dbn3d: error: ...`` and exit with code 2.
"""

from __future__ import annotations

import argparse
import sys
from collections import Counter, defaultdict
from contextlib import contextmanager
from pathlib import Path

import numpy as np

from . import __version__
from ._atomic import FolderLock
from ._files import require_readable_folder, walk_folders
from .errors import Dbn3dError, Dbn3dWarning, OutputLockedError

EXIT_USAGE = 2


# ------------------------------------------------------------------- argument types
def _positive_float(text: str) -> float:
    """A finite number > 0 (radii, leaves, scales in metres)."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
    if not (np.isfinite(value) and value > 0):
        raise argparse.ArgumentTypeError(f"must be a finite number > 0, got {text}")
    return value


def _at_least(minimum: int):
    """An argparse type: an integer >= ``minimum``."""
    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r} is not an integer") from None
        if value < minimum:
            raise argparse.ArgumentTypeError(f"must be >= {minimum}, got {text}")
        return value
    return parse


_count = _at_least(1)  # views, workers, layer sizes, budgets
_non_negative = _at_least(0)  # pre-training epochs, scenes


# ----------------------------------------------------------------------------- info
# folders that _output_folder created in this run, the deepest last: main() removes those still empty when the
# command fails, so that a failed train / evaluate / scene leaves nothing behind
_CREATED_FOLDERS: list[Path] = []


def _output_folder(path) -> Path:
    """Create an output folder now and prove it writable, so that a long job (training, an
    evaluation) never fails at its very end on a read-only or missing place."""
    import os

    p = Path(path)
    if p.exists() and not p.is_dir():
        raise Dbn3dError(f"{p}: exists and is not a folder")
    new = [q for q in (p, *p.parents) if not q.exists()][::-1]
    p.mkdir(parents=True, exist_ok=True)
    _CREATED_FOLDERS.extend(new)
    probe = p / f".dbn3d-write-test-{os.getpid()}"
    try:
        probe.write_bytes(b"")
    finally:
        probe.unlink(missing_ok=True)
    return p


def _file_summary(path: Path) -> list[str]:
    from .io import read_cloud
    from .io.pcd import read_pcd_header

    suffix = path.suffix.lower()
    fmt = {".pcd": "PCD", ".ply": "PLY"}.get(suffix, "Washington RGB-D images")
    if suffix == ".pcd":
        header = read_pcd_header(path)
        fmt = "PCD (no header: Washington layout)" if header is None else (
            f"PCD {'v' + header.version if header.version else '(no VERSION line)'} DATA {header.data}, "
            f"{header.width}x{header.height}"
        )
    cloud_all = read_cloud(path, keep_invalid=True)
    n_invalid = int((~cloud_all.finite_mask()).sum())
    cloud = cloud_all.select(cloud_all.finite_mask()) if n_invalid else cloud_all
    lo, hi = cloud.bounds()
    lines = [
        f"{path}",
        f"  format:   {fmt}",
        f"  points:   {len(cloud)}" + (f" ({n_invalid} invalid dropped)" if n_invalid else " (no invalid points)"),
        f"  fields:   {' '.join(cloud.fields())}",
        f"  colour:   {'yes' if cloud.has_color else 'no'}",
    ]
    if len(cloud):
        ext = hi - lo
        lines.append(
            "  bounds:   min (" + ", ".join(f"{v:.4f}" for v in lo) + ")  max ("
            + ", ".join(f"{v:.4f}" for v in hi) + ")  extent (" + ", ".join(f"{v:.4f}" for v in ext) + ") m"
        )
    return lines


def _dataset_summary(root: Path, every: int) -> list[str]:
    from .datasets.washington import scan

    views = scan(root, every=every, releases="all")
    if not views:
        return [f"{root}: no Washington views found"]
    table: dict[str, dict[str, Counter]] = defaultdict(lambda: defaultdict(Counter))
    for v in views:
        table[v.category][v.instance][v.kind] += 1
    kinds = sorted({v.kind for v in views})
    names = Counter(v.name for v in views)
    head = f"{'category':<14} {'instances':>9} " + " ".join(f"{k + ' files':>11}" for k in kinds)
    several = sum(n > 1 for n in names.values())
    releases = f" ({several} of them in more than one release, each read once)" if several else ""
    lines = [f"{root}: {len(names)} views{releases}, {len(table)} categories", head, "-" * len(head)]
    for cat in sorted(table):
        inst = table[cat]
        counts = [sum(c[k] for c in inst.values()) for k in kinds]
        lines.append(f"{cat:<14} {len(inst):>9} " + " ".join(f"{n:>11}" for n in counts))
    return lines


def _is_feature_store(path: Path) -> bool:
    """Whether ``path`` looks like a feature store folder (written by ``dbn3d extract``)."""
    return (path / "meta.json").exists() and (path / "views.csv").exists()


def _is_unfinished_store(path: Path) -> bool:
    """Whether ``path`` is a feature store whose first extraction has not finished (no views.csv yet)."""
    meta = path / "meta.json"
    return meta.is_file() and '"dbn3d-feature-store"' in meta.read_text(errors="replace")


def _store_summary(path: Path) -> list[str]:
    from .store import FeatureStore

    store = FeatureStore(path)
    f = store.features
    labels = store.labels("category")
    return [f"{path}: dbn3d feature store of {len(store)} views ({len(set(labels))} categories) from {store.meta.get('root')}",
            f"  features: {f['descriptor'].upper()} at {f['keypoints']} keypoints, support {f['support_radius']} m, "
            f"normals {f['normal_radius']} m; whole-view: {f.get('global_descriptor') or 'none'}",
            f"  rows:     {store.meta.get('n_rows')} descriptors, {store.meta.get('n_failed', 0)} views failed, "
            f"state {store.meta.get('state')}"]


def _model_summary(path: Path) -> list[str]:
    from .pipeline import Recognizer

    model = Recognizer.load(path, trust_unverified=True)  # inspected, not used: a missing checksum is a warning
    classes = [str(c) for c in model.classes_]
    return [f"{path}: dbn3d model, {len(classes)} classes: {', '.join(classes[:12])}{' ...' if len(classes) > 12 else ''}",
            f"  features: {model.descriptor.upper()} at {model.keypoints} keypoints, support {model.support_radius} m; "
            f"fusion {model.fusion} (weight {model.fusion_weight_:.2f}), whole-view {model.global_descriptor}"
            + (f" ({model.global_part_} part)" if getattr(model, "global_part_", None) else "")
            + (f"; keypoints read the {model.local_part_} part" if getattr(model, "local_part_", None) else ""),
            f"  trained:  {model.n_descriptors_fit_} descriptors"]


def cmd_info(args) -> int:
    from .io.ros import (
        CAMERA_INFO_TYPES,
        IMAGE_TYPES,
        POINTCLOUD2_TYPES,
        is_recording,
        recording_topics,
    )

    for raw in args.paths:
        path = Path(raw)
        if raw == "pretrained" and not path.exists():  # the shipped model, as predict and scene name it
            from .pretrained_model import pretrained_path

            path = pretrained_path()
        if not path.exists():
            raise FileNotFoundError(2, "no such file or folder", str(path))
        require_readable_folder(path)
        if (path / "recognizer.json").exists():
            lines = _model_summary(path)
        elif is_recording(path):
            readable = POINTCLOUD2_TYPES + IMAGE_TYPES + CAMERA_INFO_TYPES
            topics = {t: v for t, v in recording_topics(path).items() if v[0] in readable}
            lines = [f"{path}: ROS recording, {len(topics)} topic{'s' if len(topics) != 1 else ''} dbn3d scene "
                     "reads (--topic: a PointCloud2 or depth Image one; --colour-topic, --info-topic)"]
            lines += [f"  {t}: {n} message{'s' if n != 1 else ''} ({kind.rsplit('/', 1)[-1]})"
                      for t, (kind, n) in sorted(topics.items())]
        elif _is_feature_store(path):
            lines = _store_summary(path)
        elif _is_unfinished_store(path):
            lines = [f"{path}: an unfinished dbn3d feature store (its extraction stopped or is running); "
                     "dbn3d extract into it again finishes it"]
        elif path.is_dir():
            lines = _dataset_summary(path, args.every)
        else:
            lines = _file_summary(path)
        print("\n".join(lines))
    return 0


# -------------------------------------------------------------------------- convert
def cmd_convert(args) -> int:
    from .io import read_cloud, write_cloud

    cloud = read_cloud(args.input, keep_invalid=args.keep_invalid)
    write_cloud(args.output, cloud, data=args.data)
    print(f"wrote {args.output}: {len(cloud)} points ({' '.join(cloud.fields())})")
    return 0


# ------------------------------------------------------------------------- generate
def cmd_generate(args) -> int:
    from .datasets.synthetic import generate
    from .datasets.synthetic.scenes import check_scene_args

    if args.scenes:
        check_scene_args(args.scenes, args.scene_frames)  # before hours of object views
    record = generate(args.out, categories=args.categories, instances=args.instances, frames=args.frames,
                      seed=args.seed, style=args.style, workers=args.workers, overwrite=args.overwrite,
                      progress=not args.quiet)
    n = len(record["categories"]) * record["instances"] * len(record["videos"]) * record["frames"]
    print(f"{args.out}: {n} views ({len(record['categories'])} categories x {record['instances']} instances x "
          f"{len(record['videos'])} videos x {record['frames']} frames), style {record['style']}, seed "
          f"{record['seed']}; overview in {Path(args.out) / 'overview.png'}")
    if args.scenes:
        from .datasets.synthetic.scenes import generate_scenes

        out = Path(args.out) / "scenes"
        generate_scenes(out, scenes=args.scenes, frames=args.scene_frames, instances=args.instances,
                        categories=args.categories, seed=args.seed, style=args.style, progress=not args.quiet)
        print(f"{out}: {args.scenes} tabletop scenes x {args.scene_frames} frames in the RGB-D Scenes layout "
              f"(dbn3d evaluate-scenes MODEL {out} -o REPORT)")
    return 0


# ----------------------------------------------------------------------------- show
def cmd_show(args) -> int:
    from .io import read_cloud
    from .render import load_keypoints, picture_format, render_cloud

    picture_format(args.output)  # the output's error names the output, before any reading
    cloud = read_cloud(args.path)
    keypoints = load_keypoints(args.keypoints) if args.keypoints else None
    try:
        render_cloud(cloud, args.output, color=args.color, keypoints=keypoints, title=Path(args.path).name)
    except ValueError as exc:
        raise ValueError(f"{args.path}: {str(exc).split(': ', 1)[-1]}") from None
    print(f"wrote {args.output}")
    return 0


# -------------------------------------------------------------------------- extract
def _keypoint_params(args):
    """The keypoint settings given on the command line (FeatureParams fills in the defaults)."""
    if args.keypoints == "sift":
        return {"min_scale": args.sift_min_scale} if args.sift_min_scale else {}
    return {"leaf": args.leaf} if args.leaf else {}


def cmd_extract(args) -> int:
    from .pipeline import DEFAULT_SUPPORT_RADIUS
    from .store import extract

    store = extract(args.root, args.output, descriptor=args.descriptor, keypoints=args.keypoints,
                    support_radius=args.support_radius if args.support_radius is not None else DEFAULT_SUPPORT_RADIUS,
                    normal_radius=args.normal_radius,
                    keypoint_params=_keypoint_params(args), voxel_leaf=args.voxel_leaf, every=args.every, workers=args.workers,
                    scheduler=args.scheduler, dtype=args.dtype, strict=args.strict, progress=not args.quiet,
                    limit=args.limit, global_descriptor=None if args.global_descriptor == "none" else args.global_descriptor)
    rows = store.descriptors.shape[0]
    empty = [v for v in store.views if v.count == 0]
    rate = f"{store.n_extracted / store.extraction_seconds:.2f} views/s" if store.n_extracted else "nothing new"
    print(f"{args.output}: {len(store)} views, {rows} descriptors ({store.features['descriptor']}), "
          f"{len(empty)} view{'' if len(empty) == 1 else 's'} without descriptor; {rate}")
    if empty:  # which, and what they hold (dbn3d predict on one says why in words)
        shown = ", ".join(f"{v.name} ({v.points} points, {v.keypoints} keypoints)" for v in empty[:5])
        print(f"  without descriptor: {shown}{f' and {len(empty) - 5} more' if len(empty) > 5 else ''}")
    failures = store.failures()
    if failures:
        print(f"{len(failures)} view(s) that could not be read or described:")
        for f in failures:
            print(f"  {f['view']}: {f['reason']}")
    if not len(store):
        from collections import Counter

        (reason, n), = Counter(f["reason"] for f in failures).most_common(1) or [("no view described", 0)]
        raise Dbn3dError(f"{args.output}: none of the {len(failures)} views could be described ({n} of them: "
                         f"{reason})")
    if rows == 0:  # a store nothing can be trained on: say why, as an error
        no_kp = sum(v.keypoints == 0 for v in store.views)
        why = [f"{no_kp} had no keypoint"] if no_kp else []
        if len(store) - no_kp:
            why.append(f"{len(store) - no_kp} had keypoints with no neighbour within the support radius "
                       f"({store.features['support_radius']:g} m)")
        raise Dbn3dError(f"{args.output}: none of the {len(store)} views gave a descriptor ({'; '.join(why)}); "
                         "check the dataset and the radii (metres)")
    return 0


# ---------------------------------------------------------------------------- train
def _classifier_from_args(args):
    from .learn import DBNClassifier
    from .learn.models import MODELS, make_model

    if args.model is not None:
        if MODELS[args.model].family != "dbn":
            if args.hidden or args.epochs is not None or args.pretrain_epochs is not None:
                raise ValueError(f"--hidden, --epochs and --pretrain-epochs set a DBN; --model {args.model} is not one")
            return make_model(args.model, seed=args.seed)
        model = make_model(args.model, seed=args.seed)
        overrides = {"verbose": 0 if args.quiet else 1}
        if args.hidden:
            overrides["hidden_layer_sizes"] = tuple(args.hidden)
        if args.epochs is not None:
            overrides["epochs"] = args.epochs
        if args.pretrain_epochs is not None:
            overrides["pretrain_epochs"] = args.pretrain_epochs
        return model.set_params(**overrides)
    preset = getattr(DBNClassifier, args.preset)
    overrides = {"verbose": 0 if args.quiet else 1, "random_state": args.seed}
    if args.hidden:
        overrides["hidden_layer_sizes"] = tuple(args.hidden)
    if args.epochs is not None:
        overrides["epochs"] = args.epochs
    if args.pretrain_epochs is not None and args.preset != "nolearn":
        overrides["pretrain_epochs"] = args.pretrain_epochs
    return preset(**overrides)


def _local_part_from_args(args):
    """``--local-part``; left out: :func:`dbn3d.evaluate.default_local_part` of the model (the rule of
    ``dbn3d evaluate``, so that a trained model is the one its evaluation measured)."""
    from .evaluate import default_local_part

    part = args.local_part or default_local_part(args.model or f"dbn-{args.preset}")
    return None if part == "whole" else part


def _fraction(*, zero: bool, auto: bool):
    """An argparse type: a number in [0, 1) (``zero``) or (0, 1), or also "auto" (``auto``)."""
    what = ("'auto' or " if auto else "") + f"a number in {'[' if zero else '('}0, 1)"

    def parse(text: str):
        if auto and text == "auto":
            return "auto"
        try:
            value = float(text)
        except ValueError:
            value = -1.0
        if not (0 <= value < 1 if zero else 0 < value < 1):
            raise argparse.ArgumentTypeError(f"must be {what}, got {text!r}")
        return value

    return parse


_threshold = _fraction(zero=True, auto=True)  # --unknown-threshold
_floor = _fraction(zero=False, auto=False)  # --proba-floor
_smoothing = _fraction(zero=True, auto=False)  # --global-smoothing
_SMOOTHING_HELP = ("mixes {whose} whole-view posterior with the uniform one at weight S before the product, so a "
                   "confidently wrong whole view cannot veto the keypoints (default: the Recognizer's "
                   "global_smoothing; 0: the plain product)")


def _given(**settings) -> dict:
    """The settings given on the command line (None: left to the Recognizer's default)."""
    return {k: v for k, v in settings.items() if v is not None}


def cmd_train(args) -> int:
    from .store import FeatureStore

    store = FeatureStore(args.store)
    store.verify()  # a model must not say it was trained on rows the store no longer holds
    _check_part_flag(store, "local", args.local_part)
    _check_part_flag(store, "global", args.global_part)
    _output_folder(args.output)
    from ._atomic import FolderLock
    from .errors import OutputLockedError

    # held while it trains: a second train into the folder is refused now, not after its training
    with FolderLock(args.output, error=OutputLockedError, doing="another dbn3d run is writing a model into this folder"):
        return _train_into(args, store)


def _train_into(args, store) -> int:
    from ._validation import check_training_classes
    from .pipeline import Recognizer
    from .protocols import Split, check_split, make_splits, task_groups, task_of, validation_groups

    f = store.features
    labels = store.labels(args.task)
    fusion = args.fusion or ("fused" if store.global_descriptors is not None else "local")
    if fusion != "local" and store.global_descriptors is None:
        raise ValueError(f"{args.store}: --fusion {fusion} needs global descriptors; this store has none "
                         "(extract it again with dbn3d >= 0.2)")
    if args.split == "all":
        train, test = np.arange(len(store)), np.array([], dtype=int)
        groups = task_groups(args.task, store.views, train)
    else:
        if args.task == "instance" and task_of(args.split) == "category":
            raise ValueError(f"--split {args.split} tests on instances left out of training, which an instance "
                             "model cannot name; use --task category")
        split = make_splits(args.split, store.views, seed=args.seed)[0]
        # test classes no training view has would make the test accuracy it reports a false one
        check_split(Split(split.train, split.test, args.task, split.name), store.views, where=args.store,
                    need_test=False)
        train, test = split.train, split.test
        groups = validation_groups(args.split, store.views, train)
    check_training_classes(labels[train], task=args.task, where=args.store if args.split == "all" else
                           f"{args.store} (the training part of --split {args.split})")
    recognizer = Recognizer.from_store(store, aggregate=args.aggregate if f["aggregate"] != "global" else "global",
                                       classifier=_classifier_from_args(args),
                                       max_descriptors_per_view=args.max_descriptors_per_view,
                                       max_descriptors=args.max_descriptors, random_state=args.seed, fusion=fusion,
                                       unknown_threshold=args.unknown_threshold,
                                       calibration=None if args.calibration == "none" else args.calibration,
                                       **_given(proba_floor=args.proba_floor, global_smoothing=args.global_smoothing),
                                       local_part=_local_part_from_args(args),
                                       global_part=None if args.global_part == "whole" else args.global_part)
    recognizer.fit_descriptors(store.per_view(train), labels[train], groups=groups, progress=not args.quiet,
                               global_descriptors=store.globals(train) if fusion != "local" else None)
    recognizer.save(args.output)
    line = f"{args.output}: {len(recognizer.classes_)} classes ({args.task}), trained on {len(train)} views " \
           f"({recognizer.n_descriptors_fit_} descriptors, {recognizer.n_unknown_fit_} views without any)"
    if len(test):
        predicted = recognizer.labels_from_proba(recognizer.proba_from_descriptors(
            store.per_view(test), store.globals(test) if fusion != "local" else None))
        line += f"; {args.split} test accuracy {np.mean(predicted == labels[test]):.4f} on {len(test)} views"
    print(line)
    return 0


def _check_part_flag(store, kind: str, part) -> None:
    """``--local-part`` / ``--global-part PART`` names a part of the store's keypoint / whole-view
    descriptor: refused as the flag's error, before any work (the Recognizer's own check speaks
    of its parameter)."""
    if part in (None, "auto", "whole"):
        return
    from .features import GLOBAL_DESCRIPTORS, LOCAL_DESCRIPTORS

    name = store.features["descriptor"] if kind == "local" else store.features.get("global_descriptor")
    table = LOCAL_DESCRIPTORS if kind == "local" else GLOBAL_DESCRIPTORS
    parts = list(table[name].part_columns()) if name in table else []
    if part not in parts:
        what = f"its parts are {', '.join(parts)}" if parts else "it has no parts: use whole or auto"
        raise ValueError(f"{store.folder}: --{kind}-part {part}: the store's "
                         f"{'keypoint' if kind == 'local' else 'whole-view'} descriptor is {name}; {what}")


def _part_names(kind: str) -> list[str]:
    """Every part of a registered keypoint (``"local"``) or whole-view descriptor."""
    from .features import GLOBAL_DESCRIPTORS, LOCAL_DESCRIPTORS

    table = LOCAL_DESCRIPTORS if kind == "local" else GLOBAL_DESCRIPTORS
    return list(dict.fromkeys(p for d in table.values() for p in d.part_columns()))


# -------------------------------------------------------------------------- predict
def _model_and_inputs(args, inputs: str):
    """MODEL may be a model folder, the word ``pretrained``, or left out: then the first argument is
    already an input and the shipped model is used (``dbn3d predict FILE``)."""
    from .io.ros import is_recording
    from .pipeline import Recognizer
    from .pretrained_model import pretrained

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
    from .datasets.washington import scan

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
    from .io.ros import is_recording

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


def _predict_file(model, path) -> dict:
    """One file's ``dbn3d predict`` entry: label, confidence, top 3 and timings, or its error."""
    import time

    from .io import read_cloud

    t0 = time.perf_counter()
    try:
        cloud = read_cloud(path)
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
    entry = {"file": path, "points": desc.n_points, "keypoints": desc.n_keypoints, "descriptors":
             len(desc.descriptors), "seconds": {"read": t_read, **desc.seconds, "classifier": t_classify}}
    if np.isnan(proba).any():  # no evidence: say why
        reason = desc.reason or "no evidence"
        if desc.n_keypoints and desc.global_descriptor is not None:  # fused: the whole view had none either
            reason += "; nor a whole-view descriptor"
        entry.update({"label": "unknown", "confidence": None, "top3": [], "reason": reason})
    else:
        order = np.argsort(-proba)[:3]  # the label is the model's (unknown below its threshold, if it has one)
        entry.update({"label": str(model.labels_from_proba(proba[None])[0]), "confidence": float(proba[order[0]]),
                      "top3": [[str(model.classes_[i]), float(proba[i])] for i in order]})
    return entry


def _named(path, message: str) -> str:
    """``message`` about one input, with the input's path in front unless it already names it."""
    return message if str(path) in message else f"{path}: {message}"


@contextmanager
def _warnings_named(path, notes: list):
    """dbn3d's warnings about one input, printed as ``dbn3d: warning: FILE: message`` (not Python's
    ``module.py:181: Dbn3dWarning`` and a source line, which name neither the input nor the fix) and
    kept in ``notes`` for the JSON output; any other warning shows as it would have."""
    import warnings

    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", Dbn3dWarning)
        try:
            yield
        finally:
            for w in caught:
                if not issubclass(w.category, Dbn3dWarning):
                    warnings.showwarning(w.message, w.category, w.filename, w.lineno)
                    continue
                msg = _named(path, str(w.message))
                notes.append(msg)
                print(f"dbn3d: warning: {msg}", file=sys.stderr)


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
            entry = _predict_file(model, path)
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
    return 2 if failed else 0


# ---------------------------------------------------------------------------- scenes
def _scene_params(args):
    from .scene import SceneParams

    return SceneParams(min_confidence=args.min_confidence)


def _finite_numbers(text: str, n: int) -> list[float] | None:
    """``n`` finite numbers separated by commas or spaces, or None."""
    try:
        values = [float(v) for v in text.replace(",", " ").split()]
    except ValueError:
        return None
    return values if len(values) == n and all(np.isfinite(values)) else None


def _direction(text: str):
    values = _finite_numbers(text, 3)
    if values is None or not any(values):
        raise argparse.ArgumentTypeError(f"expected a direction x,y,z, got {text!r}")
    return values


def _intrinsics(text: str):
    values = _finite_numbers(text, 4)
    if values is None or values[0] <= 0 or values[1] <= 0:
        raise argparse.ArgumentTypeError(f"expected intrinsics fx,fy,cx,cy in pixels (fx, fy > 0), got {text!r}")
    return values


def cmd_scene(args) -> int:
    import json

    from PIL import Image

    from ._atomic import atomic_write_bytes, atomic_write_text
    from .io.ros import is_recording
    from .pipeline import Recognizer
    from .scene import annotate, read_frame, recognize_scene

    params = _scene_params(args)
    out = _output_folder(args.output) if args.output else None
    model, args.frames = _model_and_inputs(args, "frames")
    flags = [f for f, v in (("--topic", args.topic), ("--colour-topic", args.colour_topic),
                            ("--info-topic", args.info_topic), ("--every", args.every != 1)) if v]
    if args.live:
        flags.append("--live")
    if flags and not any(is_recording(p) for p in args.frames):
        raise ValueError(f"{' and '.join(flags)}: for ROS recordings (a .bag file or a ROS 2 bag folder); "
                         "no input is one")
    instance_model = (Recognizer.load(args.instance_model, trust_unverified=args.trust_unverified)
                      if args.instance_model else None)
    results, failed = [], 0
    tracker = None
    if args.track:
        from .tracking import Tracker

        tracker = Tracker(gate=args.track_gate)
    from tqdm.auto import tqdm

    def frames():
        """(frame, stem of its output files, extra JSON) of every input, or (None, name, error)."""
        from .scene import recording_frames

        for path in args.frames:
            if not is_recording(path):
                try:
                    frame = read_frame(path, up=args.up,
                                       intrinsics=args.intrinsics if str(path).lower().endswith(".png") else None)
                except (Dbn3dError, ValueError) as exc:
                    yield None, str(path), exc
                    continue
                yield frame, Path(frame.path).stem, {}
                continue
            messages = recording_frames(path, args.topic, colour_topic=args.colour_topic, info_topic=args.info_topic,
                                        every=args.every, up=args.up, intrinsics=args.intrinsics, skip_errors=True,
                                        lazy=args.live)
            try:
                if args.live:  # each message read only if it is not dropped
                    for index, received, frame_of in messages:
                        yield frame_of, f"{Path(path).stem}_{index:06d}", {
                            "stamp_ns": received, "name": f"{path}:{args.topic or ''}#{index}"}
                    continue
                for index, stamp, frame_id, frame in messages:
                    stem = f"{Path(path).stem}_{index:06d}"
                    if isinstance(frame, Exception):  # this message makes no frame; the others are read
                        yield None, stem, frame
                    else:
                        yield frame, stem, {"stamp_ns": stamp, "frame_id": frame_id}
            except (Dbn3dError, ValueError) as exc:  # the recording itself: no such topic, damaged
                yield None, str(path), exc

    def n_frames(path) -> int | None:  # a recording's frames, for the bar's ETA (None: it tells its own error)
        if not is_recording(path):
            return 1
        from .io.ros import frame_count

        try:
            return frame_count(path, args.topic, every=args.every)
        except (Dbn3dError, ValueError):
            return None

    counts = [n_frames(p) for p in args.frames]
    bar = tqdm(desc="scenes", unit="frame", file=sys.stderr, delay=2, leave=False,
               total=None if None in counts else sum(counts),
               disable=args.live or sum(c or 2 for c in counts) < 2)
    written = set()  # output stems of this run: two inputs of one name (a/x.png, b/x.png) get x and x_2

    def unique(stem: str) -> str:
        name, k = stem, 1
        while name in written:
            k += 1
            name = f"{stem}_{k}"
        written.add(name)
        return name

    items = frames()
    stats = None
    if args.live:  # at the recording's own rate: what it cannot keep up with is dropped (a queue of one)
        import time

        from .live import LatencyStats, paced

        stats = LatencyStats()
        items = paced(items, lambda it: it[2].get("stamp_ns") if it[0] is not None else None)
    for item in items:
        if stats is not None:
            (frame, stem, extra), due, dropped = item
            if callable(frame):  # a live message: read now, or never when dropped
                name, received = extra["name"], extra["stamp_ns"]
                if dropped:
                    stats.dropped += 1
                    print(json.dumps({"frame": name, "received_ns": received, "dropped": True}), flush=True)
                    continue
                stamp, frame_id, frame = frame()
                extra = {"stamp_ns": stamp, "frame_id": frame_id, "received_ns": received}
                if isinstance(frame, Exception):
                    frame, extra = None, frame
        else:
            frame, stem, extra = item
        bar.update()
        notes = []
        try:
            if frame is None:
                raise extra
            with _warnings_named(frame.path, notes):
                result = recognize_scene(frame, model, instance_model=instance_model, params=params)
            if tracker is not None:
                tracker.follow(result, model, params.min_confidence)
        except (Dbn3dError, ValueError) as exc:
            failed += 1
            msg = _named(stem if frame is None else frame.path, str(exc).splitlines()[0])
            print(f"dbn3d: error: {msg}", file=sys.stderr)
            results.append({"frame": stem if frame is None else frame.path, "error": msg})
            continue
        entry = {**result.to_json(), **extra}
        if notes:
            entry["warnings"] = notes
        if stats is not None:  # one JSON line a frame, as it is answered
            entry["latency_ms"] = round(1000 * stats.add(due, time.monotonic()), 1)
            print(json.dumps(entry), flush=True)
        results.append(entry)
        if out is not None:
            stem = unique(stem)
            atomic_write_text(out / f"{stem}.json", json.dumps(entry, indent=1) + "\n")
            if frame.size is not None:
                import io

                buf = io.BytesIO()
                Image.fromarray(annotate(frame, result)).save(buf, format="PNG")
                atomic_write_bytes(out / f"{stem}.png", buf.getvalue())
    bar.close()
    if stats is not None:
        s = stats.summary()
        print(f"live: {s['answered']} frames answered, {s['dropped']} dropped; latency p50 {s['latency_ms_p50']} ms, "
              f"p95 {s['latency_ms_p95']} ms; {s['frames_per_s']} frames/s", file=sys.stderr)
    elif args.json:
        print(json.dumps(results, indent=1))
    else:
        for r in results:
            if "error" in r:
                continue
            print(f"{Path(r['frame']).name}: {len(r['objects'])} objects, {1000 * r['seconds']['total']:.0f} ms")
            for o in r["objects"]:
                box = o.get("box_2d")
                where = f"rows {box['top']}-{box['bottom']} cols {box['left']}-{box['right']}" if box else ""
                c = o["centroid_m"]
                t = o.get("track")
                track = f"  #{t['id']} {t['label']} {t['confidence']:.2f} over {t['frames']} frames" if t else ""
                print(f"  {o['label']:<14} {o['confidence']:.2f}  {o['n_points']:>6} pts  "
                      f"at ({c[0]:+.3f}, {c[1]:+.3f}, {c[2]:+.3f}) m  {where}{track}")
        if out is not None and written:
            print(f"written: {len(written)} of {len(results)} frames to {out}/<frame>.json and <frame>.png")
        elif out is not None:
            print(f"nothing written to {out}: every frame failed", file=sys.stderr)
    return 2 if failed else 0


def cmd_evaluate_scenes(args) -> int:
    import shlex

    from .datasets.scenes import scan_scenes
    from .detection import evaluate_scenes, write_scene_report
    from .pipeline import Recognizer
    from .pretrained_model import pretrained

    records = scan_scenes(args.scenes)
    model = pretrained() if args.model == "pretrained" else Recognizer.load(args.model,
                                                                             trust_unverified=args.trust_unverified)
    _output_folder(args.output)
    evaluation = evaluate_scenes(records, model, params=_scene_params(args), progress=not args.quiet,
                                 source=str(args.scenes))
    report = write_scene_report(evaluation, args.output,
                                command="dbn3d " + " ".join(shlex.quote(a) for a in sys.argv[1:]))
    s = evaluation.summary()
    print(f"{s['frames']} frames: recall {s['recall']:.3f}, precision {s['precision']:.3f}, AP {s['ap']:.3f} "
          f"(class-agnostic, IoU >= 0.5); label accuracy on found objects of known categories "
          f"{s['label_accuracy']:.3f}; right answers (own label, or unknown for an untaught category) "
          f"{s['right_answers']:.3f}; clutter called unknown {s['clutter_rejected']:.3f}; "
          f"{1000 * s['seconds_per_frame']:.0f} ms a frame")
    print(f"report: {report} (and scenes.json, figures/scenes_worst.png)")
    return 0


# ----------------------------------------------------------------------------- demo
def cmd_demo(args) -> int:
    from .demo import run_demo

    return run_demo(out=_output_folder(args.out), size=args.size, workers=args.workers, seed=args.seed)


# ------------------------------------------------------------------------- evaluate
def cmd_evaluate(args) -> int:
    import shlex

    from .evaluate import (
        MODELS,
        RunCache,
        check_protocol,
        descriptor_label,
        evaluate_cross,
        evaluate_protocol,
        make_planned_runs,
        n_splits,
        write_report,
    )
    from .store import FeatureStore

    store = FeatureStore(args.store)
    _check_part_flag(store, "local", args.local_part)
    from .learn.models import DEFAULT_MODEL

    # "default": the Recognizer's default classifier, by the registry's name for it
    models = list(dict.fromkeys(DEFAULT_MODEL if m == "default" else m for m in (args.models or list(MODELS))))
    trials = None
    if args.trials:
        from .datasets.washington import read_trials

        trials = read_trials(args.trials)
    if "cross-style" in args.protocol and not args.test_store:
        raise ValueError("--protocol cross-style needs --test-store STORE")
    test_store = FeatureStore(args.test_store) if args.test_store else None
    for opened in (store, test_store):  # before any fit: the kept runs are keyed by what the stores say they hold
        if opened is not None:
            opened.verify()
    for fusion in args.fusion:  # a fusion the store cannot feed fails now too
        descriptor_label(store, fusion)
    for protocol in args.protocol:  # every protocol the store cannot hold fails now, not after the others' fits
        check_protocol(store, protocol, seed=args.seed, trials=trials, n_trials=args.n_trials, test_store=test_store)
    _output_folder(args.output)
    # one evaluation a report folder: two would prune each other's kept runs and overwrite the report
    with FolderLock(args.output, error=OutputLockedError, doing="another dbn3d evaluate is writing this report"):
        from tqdm.auto import tqdm

        fusions = args.fusion
        n_models = sum(1 if fu == "global" else len(models) for fu in fusions)
        total = n_models * sum(n_splits(store, p, seed=args.seed, trials=trials, n_trials=args.n_trials)
                               for p in args.protocol)
        # every finished run is kept in OUT/runs: an evaluation stopped part-way resumes where it stopped
        cache = RunCache(Path(args.output) / "runs", reuse=not args.fresh)
        runs = [(p, fu, m) for p in args.protocol for fu in fusions for m in (models if fu != "global" else [None])]

        def evaluate(protocol, fusion, model, bar):
            common = dict(seed=args.seed, max_descriptors_per_view=args.max_descriptors_per_view,
                          max_descriptors=args.max_descriptors, progress=bar, fusion=fusion, proba_floor=args.proba_floor,
                          local_part=args.local_part, global_smoothing=args.global_smoothing, cache=cache)
            if protocol == "cross-style":
                return evaluate_cross(store, test_store, model, **common)
            return evaluate_protocol(store, protocol, model, trials=trials, n_trials=args.n_trials, **common)

        cache.plan()  # which runs are kept already (said now, not at the end), and which are to make
        for protocol, fusion, model in runs:
            evaluate(protocol, fusion, model, None)
        reused, left = cache.reused, len(cache.planned)
        if reused:
            print(f"resuming: {reused} of {reused + left} runs are kept in {cache.folder}", file=sys.stderr)
        parallel = args.workers > 1 or args.scheduler is not None
        if parallel:  # the runs the cache lacks, made on Dask workers and filed; the loop below then finds them all
            bar = tqdm(total=left, unit="run", desc=f"runs on {args.scheduler or f'{args.workers} workers'}",
                       file=sys.stderr, disable=args.quiet, dynamic_ncols=True)
            make_planned_runs(cache, workers=args.workers, scheduler=args.scheduler, progress=bar)
            bar.close()
        cache.planned = None
        # no bar when every run is kept (it showed "0run" while the report was written)
        bar = tqdm(total=total, unit="run", file=sys.stderr, disable=args.quiet or parallel or not left, dynamic_ncols=True)
        results = []
        for protocol, fusion, model in runs:
            results.append(evaluate(protocol, fusion, model, bar))
            s = results[-1].summary()
            bar.write(f"{protocol:<16} {s['descriptor']:<20} {s['model']:<20} {100 * s['accuracy']:.1f}%"
                      + (f" ± {100 * s['std']:.1f}" if s["std"] is not None else ""), file=sys.stdout)
        bar.close()
        cache.reused = reused  # the loop found them again (and the runs made on workers): count those of the start
        report = write_report(results, args.output, command="dbn3d " + " ".join(shlex.quote(a) for a in sys.argv[1:]),
                              parameters=vars(args) | {"func": None})
        cache.prune()  # runs of other dbn3d code or store contents; those of other models or settings stay
        print(f"report: {report}" + (f" ({cache.reused} of {len(cache.used)} runs reused from {cache.folder})"
                                     if cache.reused else ""))
        return 0


# ---------------------------------------------------------------------------- bench
def cmd_bench(args) -> int:
    from .bench import BENCHMARKS

    if args.which != "all" and args.which not in BENCHMARKS:
        raise ValueError(f"unknown benchmark {args.which!r}; choose from all, {', '.join(BENCHMARKS)}")
    names = list(BENCHMARKS) if args.which == "all" else [args.which]
    for name in names:
        kwargs = {"data": Path(args.data)}
        if args.repeats:
            kwargs["repeats"] = args.repeats
        print(BENCHMARKS[name](**kwargs))
        print()
    return 0


# ---------------------------------------------------------------------------- parser
def _trust_flag(p) -> None:
    """``--trust-unverified`` of the commands that load a model (Recognizer.load's trust_unverified)."""
    p.add_argument("--trust-unverified", action="store_true",
                   help="load a model whose recognizer.json carries no checksums (with a warning); only for models "
                        "from a source you trust")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="dbn3d",
        description="3D object recognition from RGB-D point clouds (SIFT + SHOT/CSHOT + DBN).",
    )
    parser.add_argument("--version", action="version", version=f"dbn3d {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True

    p = sub.add_parser("info", help="describe clouds (PCD, PLY, Washington views) or a dataset folder",
                       description="Points, fields, bounds, colour and invalid points of each cloud; "
                                   "for a dataset folder, a table of categories x instances x views.")
    p.add_argument("paths", nargs="+", metavar="PATH")
    p.add_argument("--every", type=_count, default=1, help="for a dataset: keep every N-th frame (default 1)")
    p.set_defaults(func=cmd_info)

    p = sub.add_parser("convert", help="convert between PCD variants and PLY, or a Washington view to PCD",
                       description="Read IN (.pcd, .ply, or any file of a Washington crop / full-frame view) "
                                   "and write OUT (.pcd or .ply), atomically.")
    p.add_argument("input", metavar="IN")
    p.add_argument("output", metavar="OUT")
    p.add_argument("--data", choices=("binary", "ascii", "binary_compressed"), default="binary",
                   help="PCD data encoding (PLY: binary or ascii); default binary")
    p.add_argument("--keep-invalid", action="store_true", help="keep non-finite points (organised clouds)")
    p.set_defaults(func=cmd_convert)

    from .datasets import CATEGORIES, SCENE_CATEGORIES
    from .features import GLOBAL_DESCRIPTORS, LOCAL_DESCRIPTORS
    from .learn.models import DEFAULT_MODEL, MODELS
    from .store import STORE_DTYPES

    p = sub.add_parser("generate", help="generate a synthetic Washington-style RGB-D dataset",
                       description="Render textured object families on a turntable through a Kinect-v1 sensor "
                                   "model and write the cropped and PCD releases of the Washington dataset.")
    p.add_argument("out", metavar="OUT")
    p.add_argument("--categories", nargs="+", default=list(CATEGORIES), metavar="CATEGORY",
                   help="default: the paper's 10 categories; the generator also draws "
                        f"{', '.join(SCENE_CATEGORIES)} (the RGB-D Scenes tables' other objects)")
    p.add_argument("--instances", type=_count, default=3, help="instances per category (default 3)")
    p.add_argument("--frames", type=_count, default=24, help="frames per video, spread over 360 degrees (default 24)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--style", default="washington",  # checked by the generator, which owns the styles
                   help="washington (the calibrated sensor), shifted (noisier, warmer: another capture), "
                        "randomized (domain randomisation: sensor, light, colours and sizes drawn per view and "
                        "instance)")
    p.add_argument("--workers", type=_count, default=None, help="processes (default: 2 or the CPU count)")
    p.add_argument("--overwrite", action="store_true", help="replace a dataset with other parameters")
    p.add_argument("--scenes", type=_non_negative, default=0,
                   help="also render this many tabletop scenes of the same objects into OUT/scenes (RGB-D Scenes layout)")
    p.add_argument("--scene-frames", type=_count, default=5, help="frames per scene (default 5)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=cmd_generate)

    p = sub.add_parser("show", help="render a cloud or a Washington view as a PNG picture",
                       description="Render a cloud from its camera (by its pixel coordinates, or projected with "
                                   "the Kinect intrinsics), coloured by RGB or depth, optionally with keypoints.")
    p.add_argument("path", metavar="PATH")
    p.add_argument("-o", "--output", required=True, metavar="PICTURE.png")
    p.add_argument("--color", choices=["rgb", "depth"], default="rgb")
    p.add_argument("--keypoints", metavar="FILE", help="keypoints to overlay: .npy, .csv/.txt (x y z ...) or .pcd")
    p.set_defaults(func=cmd_show)

    p = sub.add_parser("extract", help="keypoints + descriptors of every view of a dataset into a feature store",
                       description="Resumable: finished views are kept; a run started again skips them.")
    p.add_argument("root", metavar="ROOT")
    p.add_argument("-o", "--output", required=True, metavar="STORE")
    p.add_argument("--descriptor", choices=list(LOCAL_DESCRIPTORS), default="cshot",
                   help="keypoint descriptor: " + "; ".join(f"{d.name}: {d.summary} ({d.length})"
                                                           for d in LOCAL_DESCRIPTORS.values()))
    p.add_argument("--global-descriptor", choices=[*GLOBAL_DESCRIPTORS, "none"], default="colour-shape",
                   help="whole-view descriptor stored per view (default colour-shape; shape for colourless clouds)")
    p.add_argument("--keypoints", choices=["sift", "uniform", "voxel"], default="sift")
    p.add_argument("--support-radius", type=_positive_float, default=None,
                   help="descriptor radius, metres (default: the Recognizer's, 0.05)")
    p.add_argument("--normal-radius", type=_positive_float, default=0.01, help="metres (default 0.01)")
    p.add_argument("--sift-min-scale", type=_positive_float, default=None, help="metres (default 0.003)")
    p.add_argument("--leaf", type=_positive_float, default=0.01, help="uniform / voxel keypoint leaf, metres")
    p.add_argument("--every", type=_count, default=1, help="keep frames 1, 1+N, ... (the protocols use 5)")
    p.add_argument("--workers", type=_count, default=1, help="local processes (a Dask LocalCluster when > 1)")
    p.add_argument("--scheduler", default=None, metavar="ADDRESS", help="a Dask scheduler, e.g. tcp://host:8786")
    p.add_argument("--dtype", choices=STORE_DTYPES, default="float32",
                   help="of the stored descriptors (float16: half the size; default float32)")
    p.add_argument("--half", dest="dtype", action="store_const", const="float16", help="the same as --dtype float16")
    p.add_argument("--voxel-leaf", type=_positive_float, default=None, metavar="METRES",
                   help="voxel-grid every cloud first (PCL's VoxelGrid leaf; default: no downsampling)")
    p.add_argument("--strict", action="store_true", help="stop at the first view that cannot be read or described")
    p.add_argument("--limit", type=_count, default=None, help="only the first N views (for trials)")
    p.add_argument("--quiet", action="store_true")
    p.set_defaults(func=cmd_extract)

    p = sub.add_parser("train", help="train a Recognizer from a feature store",
                       description="No re-extraction: the descriptors come from the store.")
    p.add_argument("store", metavar="STORE")
    p.add_argument("-o", "--output", required=True, metavar="MODEL")
    p.add_argument("--task", choices=["instance", "category"], default="category")
    p.add_argument("--split", default="all", help="all, or a protocol whose train part is used: paper-instance, "
                   "paper-category, lai-instance, lai-acf, lai-category (its test accuracy is printed)")
    p.add_argument("--model", choices=list(MODELS), default=None,
                   help="any registered model (default: the DBN of --preset); e.g. rbf-svm, random-forest. "
                   "Saved without pickle: DBNs as safetensors, the others with skops")
    p.add_argument("--preset", choices=["regularized", "paper", "nolearn"], default="regularized",
                   help="DBN preset (default regularized: the Recognizer's default; paper and nolearn reproduce "
                        "the paper's Table 1 and nolearn's DBN)")
    p.add_argument("--hidden", type=_count, nargs="+", default=None, help="hidden layer sizes (default 600 600)")
    p.add_argument("--epochs", type=_count, default=None, help="fine-tuning epochs (>= 1: without any, the "
                   "output layer is its random initial weights)")
    p.add_argument("--pretrain-epochs", type=_non_negative, default=None)
    p.add_argument("--aggregate", choices=["mean_log_proba", "vote"], default="mean_log_proba")
    p.add_argument("--proba-floor", type=_floor, default=None, metavar="P",
                   help="mean_log_proba floors each keypoint's posterior at P (default: the Recognizer's, 1e-12, "
                        "the plain product); 1e-4: no keypoint can veto a class, better with --fusion local")
    p.add_argument("--global-smoothing", type=_smoothing, default=None, metavar="S",
                   help=_SMOOTHING_HELP.format(whose="a fused model's"))
    p.add_argument("--fusion", choices=["local", "global", "fused"], default=None,
                   help="what decides a view (default: fused when the store has global descriptors, else local)")
    p.add_argument("--local-part", choices=["auto", "whole", *_part_names("local")], default=None,
                   help="the columns of the keypoint descriptor the classifier reads: whole, one part (CSHOT: shot, "
                        "its shape values), or auto: chosen with the fusion weight on held-out training views "
                        "(default: auto for the default model, whole for any other, as dbn3d evaluate)")
    p.add_argument("--global-part", choices=["auto", "whole", *_part_names("global")], default="auto",
                   help="the columns of the whole-view descriptor its classifier reads: whole, one part (colour-shape: "
                        "colour, shape), or auto: chosen with the fusion weight on held-out training views")
    p.add_argument("--unknown-threshold", type=_threshold, default=None, metavar="T|auto",
                   help="open set: answer 'unknown' below this highest posterior; auto = chosen on held-out "
                        "training views so that 5%% of the known views are rejected (default: always a class)")
    p.add_argument("--calibration", choices=("none", "temperature"), default="none",
                   help="temperature: scale the posteriors by a temperature fitted on held-out training views, "
                        "so that the printed confidence follows the accuracy (default none)")
    p.add_argument("--max-descriptors-per-view", type=_count, default=None)
    p.add_argument("--max-descriptors", type=_count, default=None,
                   help="training budget: at most ceil(N / training views) descriptors of each view")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--quiet", action="store_true")
    p.set_defaults(func=cmd_train)

    p = sub.add_parser("predict", help="label, confidence and top-3 of clouds (PCD, PLY, Washington crops)",
                       description="MODEL: a model folder, or 'pretrained' / left out for the shipped 10-category "
                       "model (trained on generated data only; see docs/shipped-model.md). FILE: a PCD, PLY or "
                       "Washington view file, or a folder: its PCD/PLY files and Washington views, one file a view.")
    p.add_argument("model", nargs="?", metavar="MODEL")
    p.add_argument("files", nargs="*", metavar="FILE")
    p.add_argument("--json", action="store_true", help="JSON output with per-stage times")
    p.add_argument("--min-confidence", type=_threshold, default=None, metavar="T|auto",
                   help="answer 'unknown' when the highest posterior is below T; auto: the threshold calibrated "
                        "on held-out training views (5%% of them rejected) (default: the model's own, dbn3d "
                        "train --unknown-threshold; the shipped model's is its calibrated one)")
    _trust_flag(p)
    p.set_defaults(func=cmd_predict)

    p = sub.add_parser("scene", help="find, label and locate every object on a table in RGB-D frames",
                       description="Support plane, objects on it, each labelled by MODEL: label, confidence, "
                       "top-3, 3D centroid and box (metres), image box. FRAME: X.png (+ X_depth.png), or a PCD/PLY, "
                       "or a folder of them, or a ROS recording (a ROS 1 .bag or a ROS 2 bag folder) whose "
                       "PointCloud2 messages, or depth and colour images, on --topic are the frames.")
    p.add_argument("model", nargs="?", metavar="MODEL", help="a category model (dbn3d train --task category); "
                   "'pretrained' or left out: the shipped one")
    p.add_argument("frames", nargs="*", metavar="FRAME")
    p.add_argument("-o", "--output", default=None, metavar="OUT", help="write <frame>.json and an annotated <frame>.png")
    p.add_argument("--instance-model", default=None, metavar="MODEL", help="also name each object's instance")
    p.add_argument("--min-confidence", type=_threshold, default=None, metavar="T|auto",
                   help="below this highest posterior an object is 'unknown'; auto: the model's calibrated "
                        "threshold (default: the model's own, as dbn3d predict; the shipped model's is its "
                        "calibrated one)")
    p.add_argument("--up", type=_direction, default=None, metavar="X,Y,Z",
                   help="the camera's up in a cloud file's axes (image frames: 0,0,1, the Washington axes)")
    p.add_argument("--intrinsics", type=_intrinsics, default=None, metavar="FX,FY,CX,CY",
                   help="the depth camera's intrinsics in pixels for image frames (default: Kinect v1's, "
                        "570.3,570.3,320,240 at 640x480, the Washington and RGB-D Scenes camera); depth PNGs are "
                        "16-bit millimetres")
    p.add_argument("--topic", default=None, metavar="TOPIC",
                   help="a recording's PointCloud2 topic (e.g. /camera/depth_registered/points; may be left out "
                        "when it has one: the camera's up then follows REP 103 from each message's frame_id, "
                        "*_optical_frame: 0,-1,0, other frames: 0,0,1, unless --up is given) or depth Image topic "
                        "(e.g. /camera/aligned_depth_to_color/image_raw, 16UC1 mm or 32FC1 m; with --colour-topic)")
    p.add_argument("--colour-topic", default=None, metavar="TOPIC",
                   help="with a depth Image --topic: the colour Image topic registered to it (each depth image "
                        "takes the colour image nearest in time, within 20 ms)")
    p.add_argument("--info-topic", default=None, metavar="TOPIC",
                   help="with a depth Image --topic: its CameraInfo (default: camera_info beside it)")
    p.add_argument("--every", type=_count, default=1, metavar="N",
                   help="a recording's every N-th message (default 1: all)")
    p.add_argument("--live", action="store_true",
                   help="a recording at its own rate, as a camera delivers it: frames it cannot keep up with are "
                        "dropped (a queue of one); one JSON line a frame (answered, with its latency, or dropped), "
                        "then latency p50 / p95 and frames/s")
    p.add_argument("--track", action="store_true",
                   help="the frames are one still camera's, in order: each object keeps an id and its label "
                        "gathers the evidence of every frame it was seen in (dbn3d.tracking)")
    p.add_argument("--track-gate", type=_positive_float, default=0.05, metavar="M",
                   help="with --track: the largest move of an object between frames (default 0.05 m)")
    p.add_argument("--json", action="store_true")
    _trust_flag(p)
    p.set_defaults(func=cmd_scene)

    p = sub.add_parser("evaluate-scenes", help="detection precision, recall and AP on labelled RGB-D Scenes frames",
                       description="Run the scene step on every labelled frame under SCENES (an RGB-D Scenes v1 "
                       "folder: <scene>.mat beside <scene>/) and score it at IoU >= 0.5.")
    p.add_argument("model", metavar="MODEL")
    p.add_argument("scenes", metavar="SCENES")
    p.add_argument("-o", "--output", required=True, metavar="REPORT")
    p.add_argument("--min-confidence", type=_threshold, default=None, metavar="T|auto",
                   help="as dbn3d scene (default: the model's own threshold)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    _trust_flag(p)
    p.set_defaults(func=cmd_evaluate_scenes)

    p = sub.add_parser("bench", help="benchmarks side by side with PCL (pclref), as ratios",
                       description="Time dbn3d and PCL (shared/tools/pclref, if built) on the same data in one run.")
    p.add_argument("which", nargs="?", default="all", help="all, or one of dbn3d.bench.BENCHMARKS (io, sift, shot, "
                   "dbn, predict, global, fpfh, scene, normals)")
    p.add_argument("--data", default=str(Path(__file__).resolve().parents[2] / "tests" / "data"),
                   help="folder with pcl/ and pclref/ test data (default: the source checkout's tests/data)")
    p.add_argument("--repeats", type=int, default=0, help="runs per measurement (median); default per benchmark")
    p.set_defaults(func=cmd_bench)

    p = sub.add_parser("evaluate", help="protocols x models on a feature store, with a report",
                       description="Train and test each model under each protocol on stored features.")
    p.add_argument("store", metavar="STORE")
    p.add_argument("--protocol", nargs="+", required=True,
                   choices=["paper-instance", "paper-category", "lai-instance", "lai-acf", "lai-category", "cross-style"])
    p.add_argument("-o", "--output", required=True, metavar="REPORT")
    p.add_argument("--models", nargs="+", choices=["default", *MODELS], default=None, metavar="MODEL",
                   help=f"'default' (the Recognizer's default classifier, {DEFAULT_MODEL}) or registered models "
                        f"(default: every model: {', '.join(MODELS)})")
    p.add_argument("--test-store", default=None, help="for cross-style: the store to test on")
    p.add_argument("--trials", default=None, help="the official lai-category trials: the dataset's "
                   "testinstance_ids.txt, or a folder of trial_*.txt")
    p.add_argument("--n-trials", type=_count, default=3, help="seeded trials when --trials is not given")
    p.add_argument("--max-descriptors-per-view", type=_count, default=None,
                   help="descriptors of each training view (default: all, or as --max-descriptors allows)")
    p.add_argument("--max-descriptors", type=_count, default=5000,
                   help="training budget: at most ceil(N / training views) descriptors of each view (default 5000)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--fusion", nargs="+", choices=["local", "global", "fused"], default=["local"],
                   help="features deciding a view: local descriptors (default), the whole-view descriptor, or both")
    p.add_argument("--proba-floor", type=_floor, default=None, metavar="P",
                   help="every model's keypoint posteriors floored at P before the mean log-posterior (default: the "
                        "Recognizer's, 1e-12)")
    p.add_argument("--global-smoothing", type=_smoothing, default=None, metavar="S",
                   help=_SMOOTHING_HELP.format(whose="every fused model's"))
    p.add_argument("--local-part", choices=["auto", "whole", *_part_names("local")], default=None,
                   help="the columns of the keypoint descriptor every model reads: whole, one part (CSHOT: shot), or "
                        "auto: chosen on held-out training views (default: auto for the default model, whole for "
                        "the others)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.add_argument("--fresh", action="store_true", help="make every run again (the runs kept in OUT/runs of an "
                   "earlier, stopped evaluation are replaced, not reused)")
    p.add_argument("--workers", type=_count, default=1,
                   help="local processes making the runs side by side (a Dask LocalCluster when > 1; one torch "
                        "thread each)")
    p.add_argument("--scheduler", default=None, metavar="ADDRESS",
                   help="make the runs on a Dask scheduler's workers, e.g. tcp://host:8786 (the stores on a shared "
                        "file system)")
    p.set_defaults(func=cmd_evaluate)

    p = sub.add_parser("demo", help="run the main job on the embedded default data and print a report")
    p.add_argument("--out", default="demo-out", help="output folder (default demo-out)")
    size = p.add_mutually_exclusive_group()
    size.add_argument("--quick", dest="size", action="store_const", const="quick", default="standard",
                      help="a smoke run: a small dataset and small models (about 1 minute)")
    size.add_argument("--full", dest="size", action="store_const", const="full",
                      help="every model on SHOT, CSHOT and FPFH at full size (about 35 minutes; default: every stage "
                           "on a dataset sized to finish in about 4 minutes)")
    p.add_argument("--workers", type=_count, default=2)
    p.add_argument("--seed", type=int, default=0)
    p.set_defaults(func=cmd_demo)
    return parser


def main(argv: list[str] | None = None) -> int:
    import warnings

    if (sys.argv[1:] if argv is None else list(argv)) == ["--version"]:
        print(f"dbn3d {__version__}")  # before the parser, whose choices import the registries (about 1 s)
        return 0
    parser = build_parser()
    args = parser.parse_args(argv)
    _CREATED_FOLDERS.clear()
    finished = False
    # degenerate inputs (a flat patch, identical points) make numpy warn about 0/0 on the way to a
    # handled NaN; the command line reports results and errors, not numpy's arithmetic
    try:
        with warnings.catch_warnings(), np.errstate(divide="ignore", invalid="ignore", over="ignore"):
            warnings.filterwarnings("ignore", category=RuntimeWarning, module=r"numpy(\.|$)")
            warnings.showwarning = _one_line_warning(warnings.showwarning)
            code = int(args.func(args) or 0)
        finished = True
        return code
    except (Dbn3dError, ValueError) as exc:
        msg = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        print(f"dbn3d: error: {msg}", file=sys.stderr)
        return EXIT_USAGE
    except OSError as exc:  # a missing file, a full disk, a read-only output, a parent that is a file, ...
        where = exc.filename or ""
        what = exc.strerror or (str(exc).splitlines()[0] if str(exc) else type(exc).__name__)
        print(f"dbn3d: error: {where}{': ' if where else ''}{what}", file=sys.stderr)
        return EXIT_USAGE
    except KeyboardInterrupt:
        print("dbn3d: interrupted", file=sys.stderr)
        return 130
    finally:
        if not finished:
            _remove_empty_created_folders()


def _one_line_warning(show):
    """``warnings.showwarning`` for the command line: a dbn3d warning (which names its input) as one
    ``dbn3d: warning: ...`` line, written around any progress bar; any other through ``show``."""

    def showwarning(message, category, filename, lineno, file=None, line=None):
        if not issubclass(category, Dbn3dWarning):
            return show(message, category, filename, lineno, file, line)
        from tqdm.auto import tqdm

        tqdm.write(f"dbn3d: warning: {str(message).splitlines()[0]}", file=sys.stderr)

    return showwarning


def _remove_empty_created_folders() -> None:
    """Remove the output folders this run created and left empty (a command that failed)."""
    for folder in reversed(_CREATED_FOLDERS):
        try:
            folder.rmdir()  # only an empty folder: anything written stays
        except OSError:
            pass
    _CREATED_FOLDERS.clear()


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
