"""Tracking on a still camera: is the tracked label more often right than one frame's?

Each of the 5 real RGB-D Scenes table_1 frames becomes a still camera's sequence of K frames, its
depth with the Kinect's noise drawn anew each time (sigma(z) = 1.2 mm + 1.9 mm (z - 0.4 m)^2,
Nguyen et al. 2012); the shipped model labels every frame and a dbn3d.tracking.Tracker follows
the objects, lending each object it holds the local descriptors of its last keypoint pass for
REFRESH frames (dbn3d.tracking; 0: every frame's unsure objects described anew). Counted over the
objects matched to the dataset's boxes (IoU >= 0.5), with the scene step's mean time a frame.
CASCADE is the scene step's --cascade (default: the model's own, 0 for the shipped model, which
then detects no keypoints to lend; 0.95 consults those of the objects its whole view is unsure of)::

    python benchmarks/track_still.py [K [REFRESH [CASCADE]]]      # default K = 5, REFRESH = 10
"""
import sys
import time
import warnings

import numpy as np

import dbn3d
from dbn3d.datasets.scenes import scan_scenes
from dbn3d.detection import iou_matrix
from dbn3d.io.rgbd import read_image
from dbn3d.scene import SceneParams, frame_from_rgbd, recognize_scene
from dbn3d.tracking import Tracker


def main(k: int, refresh: int, cascade="model") -> None:
    warnings.simplefilter("ignore")
    model = dbn3d.pretrained()
    rng = np.random.default_rng(0)
    records = scan_scenes("tests/data/rgbd-scenes")
    recognize_scene(frame_from_rgbd(read_image(records[0].depth, "depth"), read_image(records[0].rgb, "rgb")),
                    model)  # compile and warm up: the times are the frames'
    single = tracked = n = 0
    one_box, seconds, described, reused = [], [], 0, 0
    for rec in records:
        depth = read_image(rec.depth, "depth").astype(np.float64)
        colour = read_image(rec.rgb, "rgb")
        boxes = [b.as_tuple() for b in rec.boxes]
        tracker, per_track = Tracker(keypoint_refresh=refresh), {}
        sigma_mm = 1000.0 * (0.0012 + 0.0019 * (depth / 1000.0 - 0.4) ** 2)
        for i in range(k):
            noisy = np.where(depth > 0, np.rint(depth + sigma_mm * rng.standard_normal(depth.shape)), 0)
            frame = frame_from_rgbd(noisy.clip(0, 65535).astype(np.uint16), colour, name=f"{rec.name}~{i}")
            t = time.perf_counter()
            result = recognize_scene(frame, model, tracker=tracker, params=SceneParams(cascade=cascade))
            seconds.append(time.perf_counter() - t)
            described += sum(o.keypoints and not o.keypoints_reused for o in result.objects)
            reused += sum(o.keypoints_reused for o in result.objects)
            for o in result.objects if boxes else []:
                iou = iou_matrix([o.image_box], boxes)[0]
                j = int(np.argmax(iou))
                if iou[j] >= 0.5:
                    per_track.setdefault(o.track["id"], []).append((rec.boxes[j].category, o.label,
                                                                     o.track["label"], j))
        for seen in per_track.values():
            n += len(seen)
            single += sum(lab == truth for truth, lab, _, _ in seen)
            tracked += sum(tlab == truth for truth, _, tlab, _ in seen)
            one_box.append(len({j for *_, j in seen}) == 1)
        print(f"{rec.name}: {len(per_track)} tracks on labelled objects", flush=True)
    print(f"K={k}: {n} object-frames; single-frame label right {single} ({single / n:.3f}); tracked label right "
          f"{tracked} ({tracked / n:.3f}); tracks that stayed on one object {sum(one_box)} of {len(one_box)}")
    print(f"refresh {refresh}: {1000 * np.mean(seconds):.0f} ms a frame (median {1000 * np.median(seconds):.0f}); "
          f"keypoint passes {described}, reused {reused}")


if __name__ == "__main__":
    main(int(sys.argv[1]) if len(sys.argv) > 1 else 5, int(sys.argv[2]) if len(sys.argv) > 2 else 10,
         float(sys.argv[3]) if len(sys.argv) > 3 and sys.argv[3] != "model" else "model")
