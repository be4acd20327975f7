"""Does a frame that does not say its camera's up lose labels?

The 5 RGB-D Scenes frames of ``tests/data/rgbd-scenes`` through ``dbn3d.recognize_scene`` five
ways: as read (the Washington axes, up +z), turned to a camera's optical axes (x right, y down,
z forward: a PCD saved from ROS or PCL) with their up given, turned so without it (the up is
then read from the image's rows, ``dbn3d.orientation.image_up``), the same without their pixels (an
unorganised cloud) with and without their up (then read from where the points lie,
``dbn3d.orientation.axes_up``). Per way: the labelled objects found and named right, the clutter
detections called ``unknown``, and where the up was read, each frame's angle to the image's up
((0, -1, 0) in the optical axes).

Usage::

    python benchmarks/scene_up.py [MODEL]       # default: the shipped model
"""

from __future__ import annotations

import sys

import numpy as np
from transfer import SCENES

import dbn3d
from dbn3d import PointCloud
from dbn3d.datasets.scenes import scan_scenes
from dbn3d.detection import match_detections
from dbn3d.scene import frame_from_cloud, read_frame, recognize_scene

OPTICAL_FROM_WASHINGTON = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])
WAYS = ("as read (up +z)", "optical axes, up given", "optical axes, up not given",
        "optical axes, unorganised, up given", "optical axes, unorganised, up not given")


def _frames(frame):
    c = frame.cloud
    optical = PointCloud((c.xyz.astype(np.float64) @ OPTICAL_FROM_WASHINGTON.T).astype(np.float32), rgb=c.rgb,
                         pixels=c.pixels)
    unorganised = PointCloud(optical.xyz, rgb=c.rgb)
    return (frame, frame_from_cloud(optical, up=(0, -1, 0), size=frame.size, name=frame.path),
            frame_from_cloud(optical, size=frame.size, name=frame.path),
            frame_from_cloud(unorganised, up=(0, -1, 0), name=frame.path), frame_from_cloud(unorganised, name=frame.path))


def _match(frame, objects, record):
    """The dataset box each object matches (-1: none), by its image box, or for an unorganised
    frame's objects by the box of their points' pixels in the frame they came from."""
    boxes = [o.image_box for o in objects]
    if frame.size is None:
        pixels = read_frame(record.rgb).cloud.pixels
        boxes = [(int(p[:, 1].min()) + 1, int(p[:, 1].max()) + 1, int(p[:, 0].min()) + 1, int(p[:, 0].max()) + 1)
                 for p in (pixels[o.indices] for o in objects)]
    return match_detections(boxes, [o.n_points for o in objects], [b.as_tuple() for b in record.boxes], iou=0.5)


def main(model_path: str = "pretrained") -> None:
    model = dbn3d.pretrained() if model_path == "pretrained" else dbn3d.Recognizer.load(model_path)
    counts = {w: [0, 0, 0, 0] for w in WAYS}
    angles = {w: [] for w in (WAYS[2], WAYS[4])}
    for record in scan_scenes(SCENES):
        for way, frame in zip(WAYS, _frames(read_frame(record.rgb)), strict=True):
            result = recognize_scene(frame, model)
            objects = result.objects
            match = _match(frame, objects, record)
            c = counts[way]
            for o, j in zip(objects, match, strict=True):
                if j < 0:
                    c[2], c[3] = c[2] + 1, c[3] + (o.label == "unknown")
                else:
                    c[0], c[1] = c[0] + 1, c[1] + (o.label == record.boxes[j].category)
            if way in angles and result.up is not None:
                angles[way].append(float(np.degrees(np.arccos(np.clip(result.up @ [0.0, -1.0, 0.0], -1, 1)))))
    print("| frames given | known objects right | clutter `unknown` |\n|---|---|---|")
    for way, (n, right, n_clutter, unknown) in counts.items():
        print(f"| {way} | {right} of {n} | {unknown} of {n_clutter} |")
    for way, a in angles.items():
        print(f"\n{way}: the up it read lies {', '.join(f'{x:.1f}' for x in a)} degrees from the image's.")


if __name__ == "__main__":
    main(*sys.argv[1:2])
