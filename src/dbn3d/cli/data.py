"""``dbn3d info``, ``convert``, ``generate``, ``show`` and ``extract``: files, datasets and feature stores."""

from __future__ import annotations

from collections import Counter, defaultdict
from pathlib import Path

from .._files import require_readable_folder
from ..errors import Dbn3dError
from ._common import (
    _count,
    _is_feature_store,
    _is_unfinished_store,
    _non_negative,
    _positive_float,
    add_threads_option,
)


def _file_summary(path: Path) -> list[str]:
    from ..io import read_cloud
    from ..io.pcd import read_pcd_header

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
        import numpy as np

        from ..orientation import UP_SOURCES, camera_up

        up, source = camera_up(cloud)
        lines.append(f"  up:       ({', '.join(f'{v:+.3f}' for v in np.round(up, 3) + 0.0)}), read from {UP_SOURCES[source]} "
                     "(predict and scene turn it to +z; --up overrides)" if up is not None else
                     "  up:       not shown by the cloud (predict and scene take +z; --up X,Y,Z gives it)")
    return lines


def _dataset_summary(root: Path, every: int) -> list[str]:
    from ..datasets.washington import scan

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


def _store_summary(path: Path) -> list[str]:
    from ..store import FeatureStore

    store = FeatureStore(path)
    f = store.features
    labels = store.labels("category")
    return [f"{path}: dbn3d feature store of {len(store)} views ({len(set(labels))} categories) from {store.meta.get('root')}",
            f"  features: {f['descriptor'].upper()} at {f['keypoints']} keypoints, support {f['support_radius']} m, "
            f"normals {f['normal_radius']} m; whole-view: {f.get('global_descriptor') or 'none'}",
            f"  rows:     {store.meta.get('n_rows')} descriptors, {store.meta.get('n_failed', 0)} views failed, "
            f"state {store.meta.get('state')}"]


def _model_summary(path: Path) -> list[str]:
    from ..pipeline import Recognizer

    model = Recognizer.load(path, trust_unverified=True)  # inspected, not used: a missing checksum is a warning
    classes = [str(c) for c in model.classes_]
    return [f"{path}: dbn3d model, {len(classes)} classes: {', '.join(classes[:12])}{' ...' if len(classes) > 12 else ''}",
            f"  features: {model.descriptor.upper()} at {model.keypoints} keypoints, support {model.support_radius} m; "
            f"fusion {model.fusion} (weight {model.fusion_weight_:.2f}), whole-view {model.global_descriptor}"
            + (f" ({model.global_part_} part)" if getattr(model, "global_part_", None) else "")
            + (f"; keypoints read the {model.local_part_} part" if getattr(model, "local_part_", None) else ""),
            f"  trained:  {model.n_descriptors_fit_} descriptors",
            f"  answers:  {_open_set(model)}; in scenes {_cascade_text(model)}"]


def _open_set(model) -> str:
    t = model.unknown_threshold_
    closed = "every view a class" if t is None else f"unknown below {t:.3f}"
    margin = getattr(model, "size_margin_", None)
    if t is not None and margin is not None:
        closed += f" or {margin:.2f}x smaller than every training view of its class"
    aspect = getattr(model, "aspect_margin_", None)
    if t is not None and aspect is not None:
        closed += f" or {aspect:.2f}x longer or rounder"
    return closed + (f" (posteriors at temperature {model.temperature_:.2f})" if model.temperature_ != 1.0 else "")


def _cascade_text(model) -> str:
    c = model.cascade
    if model.fusion != "fused" or c is None:
        return "every object's keypoints consulted" if model.fusion != "global" else "every object by its whole view"
    if c == 0:
        return "every object by its whole view (cascade 0)"
    return f"the keypoints of the objects whose whole-view confidence is below {c:g} (cascade)"


def cmd_info(args) -> int:
    from ..io.ros import (
        CAMERA_INFO_TYPES,
        IMAGE_TYPES,
        POINTCLOUD2_TYPES,
        is_recording,
        recording_topics,
    )

    for raw in args.paths:
        path = Path(raw)
        if raw == "pretrained" and not path.exists():  # the shipped model, as predict and scene name it
            from ..pretrained_model import pretrained_path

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


def cmd_convert(args) -> int:
    from ..io import read_cloud, write_cloud

    cloud = read_cloud(args.input, keep_invalid=args.keep_invalid)
    write_cloud(args.output, cloud, data=args.data)
    print(f"wrote {args.output}: {len(cloud)} points ({' '.join(cloud.fields())})")
    return 0


def cmd_generate(args) -> int:
    from ..datasets.synthetic import generate
    from ..datasets.synthetic.scenes import check_scene_args

    if args.scenes:
        check_scene_args(args.scenes, args.scene_frames)  # before hours of object views
    record = generate(args.out, categories=args.categories, instances=args.instances, frames=args.frames,
                      seed=args.seed, style=args.style, workers=args.workers, overwrite=args.overwrite,
                      progress=not args.quiet, distance=args.distance, elevation=args.elevation)
    n = len(record["categories"]) * record["instances"] * len(record["videos"]) * record["frames"]
    print(f"{args.out}: {n} views ({len(record['categories'])} categories x {record['instances']} instances x "
          f"{len(record['videos'])} videos x {record['frames']} frames), style {record['style']}, seed "
          f"{record['seed']}; overview in {Path(args.out) / 'overview.png'}")
    if args.scenes:
        from ..datasets.synthetic.scenes import generate_scenes

        out = Path(args.out) / "scenes"
        generate_scenes(out, scenes=args.scenes, frames=args.scene_frames, instances=args.instances,
                        categories=args.categories, seed=args.seed, style=args.style, progress=not args.quiet)
        print(f"{out}: {args.scenes} tabletop scenes x {args.scene_frames} frames in the RGB-D Scenes layout "
              f"(dbn3d evaluate-scenes MODEL {out} -o REPORT)")
    return 0


def cmd_show(args) -> int:
    from ..io import read_cloud
    from ..render import load_keypoints, picture_format, render_cloud

    picture_format(args.output)  # the output's error names the output, before any reading
    cloud = read_cloud(args.path)
    keypoints = load_keypoints(args.keypoints) if args.keypoints else None
    try:
        render_cloud(cloud, args.output, color=args.color, keypoints=keypoints, title=Path(args.path).name)
    except ValueError as exc:
        raise ValueError(f"{args.path}: {str(exc).split(': ', 1)[-1]}") from None
    print(f"wrote {args.output}")
    return 0


def _keypoint_params(args):
    """The keypoint settings given on the command line (FeatureParams fills in the defaults)."""
    if args.keypoints == "sift":
        return {"min_scale": args.sift_min_scale} if args.sift_min_scale else {}
    return {"leaf": args.leaf} if args.leaf else {}


def cmd_extract(args) -> int:
    from ..description import DEFAULT_SUPPORT_RADIUS
    from ..store import extract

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


def add_commands(sub) -> None:
    """Add ``info``, ``convert``, ``generate``, ``show``, ``extract`` to the subparsers ``sub``."""
    from ..datasets import CATEGORIES, HOUSEHOLD_CATEGORIES, PRODUCE_CATEGORIES, SCENE_CATEGORIES
    from ..description import DEFAULT_NORMAL_RADIUS, KEYPOINT_DETECTORS
    from ..features import GLOBAL_DESCRIPTORS, LOCAL_DESCRIPTORS
    from ..store import STORE_DTYPES

    p = sub.add_parser("info", help="describe clouds (PCD, PLY, Washington views) or a dataset folder",
                       description="Points, fields, bounds, colour and invalid points of each cloud; "
                                   "for a dataset folder, a table of categories x instances x views.")
    p.add_argument("paths", nargs="+", metavar="PATH", help="clouds, dataset folders, feature stores, model folders or ROS recordings")
    p.add_argument("--every", type=_count, default=1, help="for a dataset: keep every N-th frame (default 1)")
    p.set_defaults(func=cmd_info)

    p = sub.add_parser("convert", help="convert between PCD variants and PLY, or a Washington view to PCD",
                       description="Read IN (.pcd, .ply, or any file of a Washington crop / full-frame view) "
                                   "and write OUT (.pcd or .ply), atomically.")
    p.add_argument("input", metavar="IN", help="a PCD, PLY or Washington crop (NAME_crop.png with its depth and loc)")
    p.add_argument("output", metavar="OUT", help="the .pcd or .ply to write (atomically)")
    p.add_argument("--data", choices=("binary", "ascii", "binary_compressed"), default="binary",
                   help="PCD data encoding (PLY: binary or ascii); default binary")
    p.add_argument("--keep-invalid", action="store_true", help="keep non-finite points (organised clouds)")
    p.set_defaults(func=cmd_convert)

    p = sub.add_parser("generate", help="generate a synthetic Washington-style RGB-D dataset",
                       description="Render textured object families on a turntable through a Kinect-v1 sensor "
                                   "model and write the cropped and PCD releases of the Washington dataset.")
    p.add_argument("out", metavar="OUT", help="the dataset folder to write (rgbd-dataset/ layout)")
    p.add_argument("--categories", nargs="+", default=list(CATEGORIES), metavar="CATEGORY",
                   help="default: the paper's 10 categories; the generator also draws "
                        f"{', '.join(SCENE_CATEGORIES)} (the RGB-D Scenes tables' other objects), "
                        f"{', '.join(HOUSEHOLD_CATEGORIES)} and {', '.join(PRODUCE_CATEGORIES)}")
    p.add_argument("--instances", type=_count, default=3, help="instances per category (default 3)")
    p.add_argument("--distance", nargs=2, type=float, default=None, metavar=("LOW", "HIGH"),
                   help="camera distance in metres, one drawn for each video of an instance (default: the "
                        "style's turntable distance, 0.72-0.82 m)")
    p.add_argument("--elevation", nargs=2, type=float, default=None, metavar=("LOW", "HIGH"),
                   help="camera elevation above the turntable in degrees, each video of an instance from its own "
                        "third of the range, video 1 the lowest (default: the Washington videos' 30, 45, 60)")
    p.add_argument("--frames", type=_count, default=24, help="frames per video, spread over 360 degrees (default 24)")
    p.add_argument("--seed", type=int, default=0, help="random seed of shapes, colours and sensor noise (default: 0)")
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
    p.add_argument("path", metavar="PATH", help="a cloud or crop set to draw")
    p.add_argument("-o", "--output", required=True, metavar="PICTURE.png", help="the PNG to write")
    p.add_argument("--color", choices=["rgb", "depth"], default="rgb", help="colour the points by their RGB or their depth (default: rgb)")
    p.add_argument("--keypoints", metavar="FILE", help="keypoints to overlay: .npy, .csv/.txt (x y z ...) or .pcd")
    p.set_defaults(func=cmd_show)

    p = sub.add_parser("extract", help="keypoints + descriptors of every view of a dataset into a feature store",
                       description="Resumable: finished views are kept; a run started again skips them.")
    p.add_argument("root", metavar="ROOT", help="a dataset folder (Washington layout, or a flat folder of PCDs)")
    p.add_argument("-o", "--output", required=True, metavar="STORE", help="the feature store folder to write (an unfinished one resumes)")
    p.add_argument("--descriptor", choices=list(LOCAL_DESCRIPTORS), default="cshot",
                   help="keypoint descriptor: " + "; ".join(f"{d.name}: {d.summary} ({d.length})"
                                                           for d in LOCAL_DESCRIPTORS.values()))
    p.add_argument("--global-descriptor", choices=[*GLOBAL_DESCRIPTORS, "none"], default="colour-shape",
                   help="whole-view descriptor stored per view (default colour-shape; shape for colourless clouds)")
    p.add_argument("--keypoints", choices=list(KEYPOINT_DETECTORS), default="sift",
                   help="; ".join(f"{d.name}: {d.summary}" for d in KEYPOINT_DETECTORS.values()))
    p.add_argument("--support-radius", type=_positive_float, default=None,
                   help="descriptor radius, metres (default: the Recognizer's, 0.05)")
    p.add_argument("--normal-radius", type=_positive_float, default=DEFAULT_NORMAL_RADIUS,
                   help=f"metres (default {DEFAULT_NORMAL_RADIUS:g})")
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
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    add_threads_option(p)
    p.set_defaults(func=cmd_extract)
