"""``dbn3d scene`` and ``evaluate-scenes``: every object on a table in RGB-D frames and recordings."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from ..errors import Dbn3dError
from ..tracking import GATE, KEYPOINT_REFRESH
from ._common import (
    _cascade,
    _count,
    _direction,
    _finite_numbers,
    _fraction,
    _named,
    _non_negative,
    _output_folder,
    _positive_float,
    _threshold,
    _trust_flag,
    _warnings_named,
    add_threads_option,
)
from .recognition import _model_and_inputs


def _scene_params(args):
    from ..scene import SceneParams

    return SceneParams(min_confidence=args.min_confidence, cascade=args.cascade, stride=args.stride,
                       max_object_distance=args.max_distance, min_on_table=args.min_on_table)


def _intrinsics(text: str):
    values = _finite_numbers(text, 4)
    if values is None or values[0] <= 0 or values[1] <= 0:
        raise argparse.ArgumentTypeError(f"expected intrinsics fx,fy,cx,cy in pixels (fx, fy > 0), got {text!r}")
    return values


def cmd_scene(args) -> int:
    import json

    from PIL import Image

    from .._atomic import atomic_write_bytes, atomic_write_text
    from ..io.ros import is_recording
    from ..orientation import UP_SOURCES
    from ..pipeline import Recognizer
    from ..scene import annotate, read_frame, recognize_scene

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
        from ..tracking import Tracker

        tracker = Tracker(gate=args.track_gate, keypoint_refresh=args.track_refresh)
    from tqdm.auto import tqdm

    def frames():
        """(frame, stem of its output files, extra JSON) of every input, or (None, name, error)."""
        from ..scene import recording_frames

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
        from ..io.ros import frame_count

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

        from ..live import LatencyStats, paced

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
                result = recognize_scene(frame, model, instance_model=instance_model, params=params, tracker=tracker)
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
            up = r.get("camera_up")
            read = UP_SOURCES.get(up["from"]) if up else None
            read_up = f"; the camera's up read from {read}, ({', '.join(f'{v:+.2f}' for v in up['direction'])})" if read else ""
            print(f"{Path(r['frame']).name}: {len(r['objects'])} objects, {1000 * r['seconds']['total']:.0f} ms{read_up}")
            for o in r["objects"]:
                box = o.get("box_2d")
                where = f"rows {box['top']}-{box['bottom']} cols {box['left']}-{box['right']}" if box else ""
                c = o["centroid_m"]
                t = o.get("track")
                track = f"  #{t['id']} {t['label']} {t['confidence']:.2f} over {t['frames']} frames" if t else ""
                print(f"  {o['label']:<14} {o['confidence']:.2f}  {o['n_points']:>6} pts  "
                      f"at ({c[0]:+.3f}, {c[1]:+.3f}, {c[2]:+.3f}) m  {where}{track}")
                if o.get("reason"):  # why it is unknown (the same words as dbn3d predict's)
                    print(f"      ({o['reason']})")
        if out is not None and written:
            print(f"written: {len(written)} of {len(results)} frames to {out}/<frame>.json and <frame>.png")
        elif out is not None:
            print(f"nothing written to {out}: every frame failed", file=sys.stderr)
    return 2 if failed else 0


def cmd_evaluate_scenes(args) -> int:
    import shlex

    from ..datasets.scenes import scan_scenes
    from ..detection import evaluate_scenes, write_scene_report
    from ..pipeline import Recognizer
    from ..pretrained_model import pretrained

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


def _frame_step_options(p) -> None:
    """``--cascade``, ``--stride``, ``--max-distance`` and ``--min-on-table``: how much of each frame the scene
    step looks at."""
    from ..fusion import CASCADE_CONFIDENCE
    from ..scene import SceneParams

    p.add_argument("--cascade", type=_cascade, default="model", metavar="C|off|model",
                   help="a fused model answers an object whose whole-view posterior reaches C without detecting "
                        "its keypoints (most of an object's cost); 0: every object by its whole view; off: every "
                        "object's keypoints are consulted; model (default): the model's own, "
                        f"{CASCADE_CONFIDENCE:g} unless it was made with another (the shipped model's: 0)")
    p.add_argument("--stride", type=_stride, default=SceneParams.stride, metavar="N",
                   help="segment an image frame on every N-th pixel of each row and column, then give each "
                        "object every point of its pixels (1: segment every pixel; default %(default)s)")
    p.add_argument("--max-distance", type=_positive_float, default=SceneParams.max_object_distance, metavar="M",
                   help="clusters whose centre is farther than M metres from the camera are beyond the working "
                        "range of object views and are not objects (listed under not_objects; default %(default)s)")
    p.add_argument("--min-on-table", type=_fraction(zero=True, auto=False), default=SceneParams.min_on_table,
                   metavar="F", help="clusters of which less than this fraction lies over the table's visible outline "
                                     "stand beyond its edge (a window sill, a wall) and are not objects (listed under "
                                     "not_objects; 0: keep them; default %(default)s)")


def _stride(text: str) -> int:
    from ..scene.types import MAX_STRIDE

    try:
        value = int(text)
    except ValueError:
        value = 0
    if not 1 <= value <= MAX_STRIDE:
        raise argparse.ArgumentTypeError(f"expected a whole number of pixels from 1 to {MAX_STRIDE}, got {text!r}")
    return value


def add_commands(sub) -> None:
    """Add ``scene``, ``evaluate-scenes`` to the subparsers ``sub``."""
    p = sub.add_parser("scene", help="find, label and locate every object on a table in RGB-D frames",
                       description="Support plane, objects on it, each labelled by MODEL: label, confidence, "
                       "top-3, 3D centroid and box (metres), image box. FRAME: X.png (+ X_depth.png), or a PCD/PLY, "
                       "or a folder of them, or a ROS recording (a ROS 1 .bag or a ROS 2 bag folder) whose "
                       "PointCloud2 messages, or depth and colour images, on --topic are the frames.")
    p.add_argument("model", nargs="?", metavar="MODEL", help="a category model (dbn3d train --task category); "
                   "'pretrained' or left out: the shipped one")
    p.add_argument("frames", nargs="*", metavar="FRAME", help="RGB-D frames (NAME.png + NAME_depth.png), organised PCDs, ROS recordings, or folders of them")
    p.add_argument("-o", "--output", default=None, metavar="OUT", help="write <frame>.json and an annotated <frame>.png")
    p.add_argument("--instance-model", default=None, metavar="MODEL", help="also name each object's instance")
    p.add_argument("--min-confidence", type=_threshold, default=None, metavar="T|auto",
                   help="below this highest posterior an object is 'unknown'; auto: the model's calibrated "
                        "threshold (default: the model's own, as dbn3d predict; the shipped model's is its "
                        "calibrated one)")
    _frame_step_options(p)
    p.add_argument("--up", type=_direction, default=None, metavar="X,Y,Z",
                   help="the camera's up in a cloud file's axes (image frames: 0,0,1, the Washington axes; a cloud "
                        "file without it: read from its image rows, else from where its points lie, as dbn3d predict)")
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
    p.add_argument("--track-gate", type=_positive_float, default=GATE, metavar="M",
                   help=f"with --track: the largest move of an object between frames (default {GATE:g} m)")
    p.add_argument("--track-refresh", type=_non_negative, default=KEYPOINT_REFRESH, metavar="N",
                   help="with --track: an object found again reuses the local descriptors of its last keypoint "
                        f"pass for N frames (default {KEYPOINT_REFRESH}; 0: every frame describes its unsure "
                        "objects anew)")
    p.add_argument("--json", action="store_true", help="print each frame's result as JSON")
    _trust_flag(p)
    add_threads_option(p)
    p.set_defaults(func=cmd_scene)

    p = sub.add_parser("evaluate-scenes", help="detection precision, recall and AP on labelled RGB-D Scenes frames",
                       description="Run the scene step on every labelled frame under SCENES (an RGB-D Scenes v1 "
                       "folder: <scene>.mat beside <scene>/) and score it at IoU >= 0.5.")
    p.add_argument("model", metavar="MODEL", help="a category model folder, or pretrained: the shipped model")
    p.add_argument("scenes", metavar="SCENES", help="an RGB-D Scenes folder (frames and their labels)")
    p.add_argument("-o", "--output", required=True, metavar="REPORT", help="the report folder (scenes.md, scenes.json, figures/)")
    p.add_argument("--min-confidence", type=_threshold, default=None, metavar="T|auto",
                   help="as dbn3d scene (default: the model's own threshold)")
    _frame_step_options(p)
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    _trust_flag(p)
    add_threads_option(p)
    p.set_defaults(func=cmd_evaluate_scenes)
