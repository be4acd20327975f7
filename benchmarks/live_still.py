"""A still Kinect's recording played live: how many frames the scene step answers, and how fast.

Writes a ROS 2 recording of one real RGB-D Scenes frame (table_1_26, the slowest of the 5) as a
still camera delivers it: N PointCloud2 messages at HZ, organised 640 x 480, the depth's noise
drawn anew for each of 10 copies cycled (sigma 1.2 mm + 1.9 mm (z - 0.4 m)^2, Nguyen et al. 2012),
then replays it with ``dbn3d scene --live`` as it is, with ``--track --track-refresh 0`` and with
``--track`` (each object's keypoints detected once every 10 frames). CASCADE is passed as
``--cascade`` (default: the model's own). Needs ``rosbags``::

    python benchmarks/live_still.py [N [HZ [CASCADE]]]      # default 150 messages at 30 Hz (5 s)
"""
import contextlib
import io
import json
import sys
import tempfile
from pathlib import Path

import numpy as np

from dbn3d.cli import main as dbn3d_main
from dbn3d.io.rgbd import read_image
from dbn3d.scene import frame_from_rgbd

FRAME = Path(__file__).resolve().parents[1] / "tests/data/rgbd-scenes/table/table_1/table_1_26.png"
TOPIC = "/camera/depth_registered/points"


def organised_cloud2(frame) -> dict:
    """The frame as an organised PointXYZRGB PointCloud2 in the Washington axes (NaN where no depth)."""
    w, h = frame.size
    grid = np.full((h * w, 4), np.nan, np.float32)
    at = frame.cloud.pixels[:, 1] * w + frame.cloud.pixels[:, 0]
    grid[at, :3] = frame.cloud.xyz
    rgb = frame.cloud.rgb.astype(np.uint32)
    grid[at, 3] = ((rgb[:, 0] << 16) | (rgb[:, 1] << 8) | rgb[:, 2]).view(np.float32)
    fields = [{"name": n, "offset": 4 * i, "datatype": 7, "count": 1} for i, n in enumerate(("x", "y", "z", "rgb"))]
    return {"height": h, "width": w, "fields": fields, "is_bigendian": False, "point_step": 16, "row_step": 16 * w,
            "data": grid.tobytes(), "is_dense": False}


def write_recording(path: Path, n: int, hz: float) -> None:
    from rosbags.rosbag2 import Writer
    from rosbags.typesys import Stores, get_typestore

    depth = read_image(FRAME.with_name("table_1_26_depth.png"), "depth").astype(np.float64)
    colour = read_image(FRAME, "rgb")
    rng = np.random.default_rng(0)
    sigma_mm = 1000.0 * (0.0012 + 0.0019 * (depth / 1000.0 - 0.4) ** 2)
    copies = []
    for _ in range(10):
        noisy = np.where(depth > 0, np.rint(depth + sigma_mm * rng.standard_normal(depth.shape)), 0)
        copies.append(organised_cloud2(frame_from_rgbd(noisy.clip(0, 65535).astype(np.uint16), colour)))
    store = get_typestore(Stores.ROS2_HUMBLE)
    T = store.types
    kind = "sensor_msgs/msg/PointCloud2"
    with Writer(path, version=9) as writer:
        conn = writer.add_connection(TOPIC, kind, typestore=store)
        for i in range(n):
            d = dict(copies[i % len(copies)])
            t = 1_700_000_000 * 10**9 + int(i * 1e9 / hz)
            header = T["std_msgs/msg/Header"](stamp=T["builtin_interfaces/msg/Time"](sec=t // 10**9,
                                                                                    nanosec=t % 10**9),
                                              frame_id="camera_link")
            fields = [T["sensor_msgs/msg/PointField"](**f) for f in d.pop("fields")]
            msg = T[kind](header=header, fields=fields, **{**d, "data": np.frombuffer(d["data"], np.uint8)})
            writer.write(conn, t, store.serialize_cdr(msg, kind))


def replay(bag: Path, extra: list[str]) -> None:
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        dbn3d_main(["scene", str(bag), "--topic", TOPIC, "--live", *extra])
    answered = [r for r in map(json.loads, out.getvalue().splitlines()) if not r.get("dropped")][1:]
    steady = (f"after the first frame: latency p50 {np.median([r['latency_ms'] for r in answered]):.0f} ms, "
              f"scene step p50 {1000 * np.median([r['seconds']['total'] for r in answered]):.0f} ms, "
              f"one answer every {np.median(np.diff([r['received_ns'] for r in answered])) / 1e6:.0f} ms"
              if len(answered) > 1 else "")
    print(f"{' '.join(extra) or '(no tracking)'}: {err.getvalue().strip().splitlines()[-1]}; {steady}", flush=True)


def main(n: int, hz: float, cascade: str = "model") -> None:
    with tempfile.TemporaryDirectory() as tmp:
        bag = Path(tmp) / "still"
        write_recording(bag, n, hz)
        print(f"{n} messages of table_1_26 at {hz:g} Hz ({n / hz:.1f} s)", flush=True)
        for extra in ([], ["--track", "--track-refresh", "0"], ["--track"]):
            replay(bag, [*extra, "--cascade", cascade])


if __name__ == "__main__":
    main(int(sys.argv[1]) if len(sys.argv) > 1 else 150, float(sys.argv[2]) if len(sys.argv) > 2 else 30.0,
         sys.argv[3] if len(sys.argv) > 3 else "model")
