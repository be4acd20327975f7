"""ROS PointCloud2 messages and recordings (dbn3d.io.ros, dbn3d scene RECORDING).

The independent sources: the message layout PCL's ``pcl_conversions`` / ``openni_launch`` publish
for ``pcl::PointXYZRGB`` (x y z at bytes 0 4 8, the packed rgb float at 16 of a 32-byte point,
organised 640 x 480 with NaN where there is no depth), built here by hand from the real RGB-D
Scenes frame; and ``rosbags``' own message classes and serialisers for the recordings (ROS 2
sqlite3 and ROS 1 bag files), read back by dbn3d through the same library."""

from __future__ import annotations

import array
import json
import re
import sys
import types

import numpy as np
import pytest

from conftest import SCENES
from dbn3d.cli import main
from dbn3d.errors import CloudFormatError
from dbn3d.io import from_pointcloud2, to_pointcloud2
from dbn3d.io.rgbd import read_image
from dbn3d.io.ros import read_recording, up_of_frame
from dbn3d.pretrained_model import pretrained
from dbn3d.scene import frame_from_cloud, read_frame, recognize_scene

TABLE = SCENES / "table" / "table_1"
TOPIC = "/camera/depth_registered/points"


def _pcl_layout(frame, *, optical: bool):
    """The frame as a PointXYZRGB PointCloud2 (fields as SimpleNamespaces, data bytes): in the
    Washington axes, or in the camera's optical frame (x right, y down, z forward)."""
    w, h = frame.size
    grid = np.zeros(h * w, dtype={"names": ["x", "y", "z", "rgb"], "formats": ["<f4"] * 4,
                                  "offsets": [0, 4, 8, 16], "itemsize": 32})
    for axis in "xyz":
        grid[axis] = np.nan
    at = frame.cloud.pixels[:, 1] * w + frame.cloud.pixels[:, 0]
    x, y, z = frame.cloud.xyz.T
    grid["x"][at], grid["y"][at], grid["z"][at] = (x, -z, y) if optical else (x, y, z)
    rgb = frame.cloud.rgb.astype(np.uint32)
    grid["rgb"][at] = ((rgb[:, 0] << 16) | (rgb[:, 1] << 8) | rgb[:, 2]).view(np.float32)
    fields = [types.SimpleNamespace(name=n, offset=o, datatype=7, count=1)
              for n, o in (("x", 0), ("y", 4), ("z", 8), ("rgb", 16))]
    return types.SimpleNamespace(height=h, width=w, fields=fields, is_bigendian=False, point_step=32,
                                 row_step=32 * w, data=grid.tobytes(), is_dense=False)


@pytest.fixture(scope="module")
def frame_26():
    return read_frame(TABLE / "table_1_26.png")


def test_a_pcl_pointcloud2_of_a_real_frame_gives_its_points_and_its_scene(frame_26):
    msg = _pcl_layout(frame_26, optical=False)
    cloud = from_pointcloud2(msg)  # NaN points dropped, each kept point with its pixel
    assert len(cloud) == len(frame_26.cloud) and cloud.shape != (480, 640)
    assert np.array_equal(cloud.xyz, frame_26.cloud.xyz) and np.array_equal(cloud.rgb, frame_26.cloud.rgb)
    assert np.array_equal(cloud.pixels, frame_26.cloud.pixels)
    organised = from_pointcloud2(msg, keep_invalid=True)
    assert organised.shape == (480, 640) and len(organised) == 640 * 480
    # as rclpy hands it over: data an array.array of bytes, fields objects of their own
    rclpy_like = types.SimpleNamespace(**{**vars(msg), "data": array.array("B", msg.data)})
    assert np.array_equal(from_pointcloud2(rclpy_like).xyz, cloud.xyz)

    model = pretrained()
    expected = recognize_scene(frame_26, model)
    same = recognize_scene(frame_from_cloud(organised, up=(0, 0, 1)), model)
    assert [o.to_json() for o in same.objects] == [o.to_json() for o in expected.objects]
    # the camera's optical frame, as a ROS driver publishes it: the same objects where they are
    optical = frame_from_cloud(from_pointcloud2(_pcl_layout(frame_26, optical=True), keep_invalid=True),
                               up=up_of_frame("camera_rgb_optical_frame"))
    found = recognize_scene(optical, model)
    assert len(found.objects) == len(expected.objects) == 9
    for a, b in zip(found.objects, expected.objects, strict=True):
        x, y, z = a.centroid
        assert np.allclose((x, z, -y), b.centroid, atol=1e-6)
        assert (a.label, a.n_points, a.image_box) == (b.label, b.n_points, b.image_box)


def test_pointcloud2_layouts_drivers_use_and_bad_messages():
    # big-endian, a padding field, rgba as UINT32, a 3-count field, rows padded past width * point_step
    xyz = np.array([[0.1, 0.2, 0.5], [np.nan, 0, 0], [-0.3, 0.0, 1.5]], np.float32)
    point = np.dtype({"names": ["x", "y", "z", "rgba", "label", "hist"], "offsets": [0, 4, 8, 12, 16, 20],
                      "formats": [">f4", ">f4", ">f4", ">u4", ">u2", (">f4", (3,))], "itemsize": 36})
    table = np.zeros(3, point)
    table["x"], table["y"], table["z"] = xyz.T
    table["rgba"] = [0xFF102030, 0, 0x80FFFFFF]
    table["label"] = [7, 8, 9]
    table["hist"] = np.arange(9, dtype=np.float32).reshape(3, 3)
    row = table.tobytes() + b"\0" * 4  # row_step = 3 * 36 + 4
    fields = [{"name": n, "offset": o, "datatype": d, "count": c} for n, o, d, c in
              (("x", 0, 7, 1), ("y", 4, 7, 1), ("z", 8, 7, 1), ("rgba", 12, 6, 1), ("label", 16, 4, 1),
               ("hist", 20, 7, 3))]
    msg = {"height": 1, "width": 3, "fields": fields, "is_bigendian": True, "point_step": 36, "row_step": 112,
           "data": list(row), "is_dense": False}
    cloud = from_pointcloud2(msg)
    assert np.array_equal(cloud.xyz, xyz[[0, 2]])
    assert cloud.rgb.tolist() == [[0x10, 0x20, 0x30], [0xFF, 0xFF, 0xFF]]
    assert cloud.extra["label"].tolist() == [7, 9] and cloud.extra["hist"].tolist() == [[0, 1, 2], [6, 7, 8]]

    for change, problem in ((lambda m: m["fields"].pop(2), "no scalar 'z' field"),
                            (lambda m: m["fields"][3].update(datatype=9), "PointField datatype 9"),
                            (lambda m: m["fields"][5].update(offset=30), "'hist' (offset 30, 3 x 4 bytes) lies beyond"),
                            (lambda m: m.update(data=list(row)[:-5]), "data holds 107 bytes"),
                            (lambda m: m.update(row_step=100), "row_step 100 is less than"),
                            (lambda m: m.pop("point_step"), "it has no 'point_step'")):
        bad = {**msg, "fields": [dict(f) for f in fields]}
        change(bad)
        with pytest.raises(CloudFormatError, match=re.escape(problem)) as raised:
            from_pointcloud2(bad, name="/points")
        assert str(raised.value).startswith("/points: ")  # the topic or bag it came from


def test_to_pointcloud2_is_the_layout_rviz_reads_and_round_trips(frame_26):
    cloud = frame_26.cloud.select(np.arange(0, len(frame_26.cloud), 97))
    d = to_pointcloud2(cloud)
    assert [(f["name"], f["offset"], f["datatype"], f["count"]) for f in d["fields"]] == \
        [("x", 0, 7, 1), ("y", 4, 7, 1), ("z", 8, 7, 1), ("rgb", 12, 7, 1)]
    assert (d["height"], d["width"], d["point_step"], d["row_step"]) == (1, len(cloud), 16, 16 * len(cloud))
    back = from_pointcloud2(d)
    assert np.array_equal(back.xyz, cloud.xyz) and np.array_equal(back.rgb, cloud.rgb)
    pytest.importorskip("rosbags")  # the dict fills a real message, which serialises and reads back
    from rosbags.typesys import Stores, get_typestore

    store = get_typestore(Stores.ROS2_HUMBLE)
    T = store.types
    fields = [T["sensor_msgs/msg/PointField"](**f) for f in d.pop("fields")]
    msg = T["sensor_msgs/msg/PointCloud2"](header=T["std_msgs/msg/Header"](
        stamp=T["builtin_interfaces/msg/Time"](sec=0, nanosec=0), frame_id="map"), fields=fields,
        **{**d, "data": np.frombuffer(d["data"], np.uint8)})
    kind = "sensor_msgs/msg/PointCloud2"
    again = from_pointcloud2(store.deserialize_cdr(store.serialize_cdr(msg, kind), kind))
    assert np.array_equal(again.xyz, cloud.xyz) and np.array_equal(again.rgb, cloud.rgb)
    organised = from_pointcloud2(_pcl_layout(frame_26, optical=False), keep_invalid=True)
    d = to_pointcloud2(organised)
    assert (d["height"], d["width"], d["is_dense"]) == (480, 640, False)
    assert np.array_equal(from_pointcloud2(d, keep_invalid=True).xyz, organised.xyz, equal_nan=True)


def _write_recording(path, frames, *, ros1: bool, period_ns: int = 10**9):
    """A recording of the frames as PointCloud2 in the optical frame, beside a topic of another type."""
    rosbags = pytest.importorskip("rosbags")
    del rosbags
    from rosbags.typesys import Stores, get_typestore

    if ros1:
        from rosbags.rosbag1 import Writer

        store = get_typestore(Stores.ROS1_NOETIC)
        writer, serialize = Writer(path), store.serialize_ros1
    else:
        from rosbags.rosbag2 import Writer

        store = get_typestore(Stores.ROS2_HUMBLE)
        writer, serialize = Writer(path, version=9), store.serialize_cdr
    T = store.types
    PointCloud2, PointField, Header, Time = (T["sensor_msgs/msg/PointCloud2"], T["sensor_msgs/msg/PointField"],
                                             T["std_msgs/msg/Header"], T["builtin_interfaces/msg/Time"])
    String = T["std_msgs/msg/String"]
    with writer:
        clouds = writer.add_connection(TOPIC, PointCloud2.__msgtype__, typestore=store)
        notes = writer.add_connection("/notes", String.__msgtype__, typestore=store)
        for i, frame in enumerate(frames):
            m = _pcl_layout(frame, optical=True)
            t = 1700000000 * 10**9 + i * period_ns
            stamp = Time(sec=t // 10**9, nanosec=t % 10**9 + 5)
            header = Header(seq=i, stamp=stamp, frame_id="camera_rgb_optical_frame") if ros1 else \
                Header(stamp=stamp, frame_id="camera_rgb_optical_frame")
            msg = PointCloud2(header=header, height=m.height, width=m.width,
                              fields=[PointField(name=f.name, offset=f.offset, datatype=f.datatype, count=f.count)
                                      for f in m.fields],
                              is_bigendian=False, point_step=m.point_step, row_step=m.row_step,
                              data=np.frombuffer(m.data, np.uint8), is_dense=False)
            writer.write(clouds, t, serialize(msg, PointCloud2.__msgtype__))
            writer.write(notes, t, serialize(String(data="hello"), String.__msgtype__))


@pytest.mark.parametrize("ros1", [False, True], ids=["ros2-sqlite3", "ros1-bag"])
def test_dbn3d_scene_reads_a_recording_s_pointcloud2_topic(tmp_path, capsys, frame_26, ros1):
    frame_1 = read_frame(TABLE / "table_1_1.png")
    bag = tmp_path / ("table.bag" if ros1 else "table")
    _write_recording(bag, [frame_26, frame_1], ros1=ros1)
    stamps = [s for _, s, _, _ in read_recording(bag, TOPIC)]
    assert stamps == [1700000000 * 10**9 + 5, 1700000001 * 10**9 + 5]

    out = tmp_path / "out"
    assert main(["scene", str(bag), "--topic", TOPIC, "-o", str(out), "--json"]) == 0
    rows = json.loads(capsys.readouterr().out)
    model = pretrained()
    for row, frame in zip(rows, (frame_26, frame_1), strict=True):
        assert row["frame_id"] == "camera_rgb_optical_frame" and row["stamp_ns"] % 10**9 == 5
        expected = recognize_scene(frame, model)
        assert [o["label"] for o in row["objects"]] == [o.label for o in expected.objects]
        for o, e in zip(row["objects"], expected.objects, strict=True):
            x, y, z = o["centroid_m"]  # optical axes, by REP 103's up of an optical frame
            assert np.allclose((x, z, -y), e.centroid, atol=1e-4)
    assert sorted(p.name for p in out.iterdir()) == ["table_000000.json", "table_000000.png",
                                                     "table_000001.json", "table_000001.png"]
    assert main(["scene", str(bag), "--every", "2", "--json"]) == 0  # the one PointCloud2 topic
    assert len(json.loads(capsys.readouterr().out)) == 1

    assert main(["info", str(bag)]) == 0
    assert capsys.readouterr().out.splitlines()[1:] == [f"  {TOPIC}: 2 messages (PointCloud2)"]
    assert main(["scene", str(bag), "--topic", "/notes"]) == 2
    assert f"{bag}: no PointCloud2 or Image topic '/notes'; its PointCloud2 and Image topics are {TOPIC}" \
        in capsys.readouterr().err


def test_a_damaged_recording_or_a_missing_rosbags_is_one_line(tmp_path, capsys, monkeypatch):
    bag = tmp_path / "run.bag"
    bag.write_bytes(b"#ROSBAG V2.0\n not a bag")
    assert main(["scene", str(bag)]) == 2
    lines = capsys.readouterr().err.splitlines()  # rosbags' reason in brackets
    assert len(lines) == 1 and lines[0].startswith(f"dbn3d: error: {bag}: not a readable ROS recording (")
    monkeypatch.setitem(sys.modules, "rosbags.highlevel", None)  # as where rosbags is not installed
    for argv in (["scene", str(bag)], ["info", str(bag)]):
        assert main(argv) == 2
        assert "reading ROS recordings needs rosbags: pip install 'dbn3d[ros]'" in capsys.readouterr().err


DEPTH = "/camera/aligned_depth_to_color/image_raw"
COLOUR = "/camera/color/image_raw"


def _write_image_recording(path, names, *, info=True, colour_shift_ns=0):
    """A ROS 2 recording as realsense2_camera publishes aligned depth: 16UC1 depth in mm, bgr8
    colour (rows padded by 64 bytes), and the depth topic's camera_info (Kinect v1's K here)."""
    pytest.importorskip("rosbags")
    from rosbags.rosbag2 import Writer
    from rosbags.typesys import Stores, get_typestore

    store = get_typestore(Stores.ROS2_HUMBLE)
    T = store.types
    Image, Info, Header, Time = (T["sensor_msgs/msg/Image"], T["sensor_msgs/msg/CameraInfo"],
                                 T["std_msgs/msg/Header"], T["builtin_interfaces/msg/Time"])
    Roi = T["sensor_msgs/msg/RegionOfInterest"]

    def header(t):
        return Header(stamp=Time(sec=t // 10**9, nanosec=t % 10**9), frame_id="camera_color_optical_frame")

    with Writer(path, version=9) as writer:
        depth_c = writer.add_connection(DEPTH, Image.__msgtype__, typestore=store)
        colour_c = writer.add_connection(COLOUR, Image.__msgtype__, typestore=store)
        info_c = writer.add_connection(DEPTH.rsplit("/", 1)[0] + "/camera_info", Info.__msgtype__, typestore=store)
        for i, name in enumerate(names):
            t = (1700000000 + i) * 10**9
            depth = read_image(TABLE / f"{name}_depth.png", "depth")
            rgb = read_image(TABLE / f"{name}.png", "rgb")
            h, w = depth.shape
            bgr = np.zeros((h, w * 3 + 64), np.uint8)
            bgr[:, :w * 3] = rgb[:, :, ::-1].reshape(h, -1)
            if info and i == 0:
                k = np.array([570.3, 0, 320.0, 0, 570.3, 240.0, 0, 0, 1], np.float64)
                writer.write(info_c, t, store.serialize_cdr(Info(
                    header=header(t), height=h, width=w, distortion_model="plumb_bob", d=np.zeros(5), k=k,
                    r=np.eye(3).reshape(-1), p=np.zeros(12), binning_x=0, binning_y=0,
                    roi=Roi(x_offset=0, y_offset=0, height=0, width=0, do_rectify=False)), Info.__msgtype__))
            writer.write(colour_c, t + colour_shift_ns, store.serialize_cdr(Image(
                header=header(t + colour_shift_ns), height=h, width=w, encoding="bgr8", is_bigendian=0,
                step=w * 3 + 64, data=bgr.reshape(-1)), Image.__msgtype__))
            writer.write(depth_c, t, store.serialize_cdr(Image(
                header=header(t), height=h, width=w, encoding="16UC1", is_bigendian=0, step=w * 2,
                data=depth.reshape(-1).view(np.uint8)), Image.__msgtype__))


def test_dbn3d_scene_reads_a_recording_s_depth_and_colour_images(tmp_path, capsys, frame_26):
    bag = tmp_path / "realsense"
    _write_image_recording(bag, ["table_1_26", "table_1_1"])
    argv = ["scene", str(bag), "--topic", DEPTH, "--colour-topic", COLOUR, "--json"]
    assert main(argv) == 0
    rows = json.loads(capsys.readouterr().out)
    model = pretrained()
    for row, frame in zip(rows, (frame_26, read_frame(TABLE / "table_1_1.png")), strict=True):
        # the PNG pair's pixels through the same pinhole model, in the image's optical frame: its objects
        assert row["frame_id"] == "camera_color_optical_frame"
        expected = recognize_scene(frame, model).objects
        assert [(o["label"], o["n_points"], o["box_2d"]) for o in row["objects"]] == \
            [(e.label, e.n_points, e.to_json()["box_2d"]) for e in expected]
        for o, e in zip(row["objects"], expected, strict=True):
            x, y, z = o["centroid_m"]
            assert np.allclose((x, z, -y), e.centroid, atol=1e-4)  # 4 decimals in the JSON
            assert abs(o["confidence"] - e.confidence) < 0.05  # SIFT's voxel grid lies along other axes

    no_info = tmp_path / "no-info"
    _write_image_recording(no_info, ["table_1_26"], info=False)
    assert main(argv[:1] + [str(no_info)] + argv[2:]) == 2
    assert "no camera_info beside the depth topic (or --info-topic): give the depth camera's intrinsics" \
        in capsys.readouterr().err
    assert main(argv[:1] + [str(no_info)] + argv[2:] + ["--intrinsics", "570.3,570.3,320,240"]) == 0
    assert json.loads(capsys.readouterr().out)[0]["objects"] == rows[0]["objects"]

    late = tmp_path / "late"  # colour 50 ms after its depth image: no pair within 20 ms
    _write_image_recording(late, ["table_1_26", "table_1_1"], colour_shift_ns=50_000_000)
    assert main(argv[:1] + [str(late)] + argv[2:]) == 2
    captured = capsys.readouterr()
    assert captured.err.count(f"no colour image on {COLOUR} within 0.02 s of it") == 2
    assert main(["scene", str(late), "--topic", COLOUR]) == 2  # the colour topic is no depth
    assert "image encoding 'bgr8' is not depth" in capsys.readouterr().err
    assert main(["info", str(late)]) == 0
    assert capsys.readouterr().out.splitlines()[1:] == [
        f"  {DEPTH.rsplit('/', 1)[0]}/camera_info: 1 message (CameraInfo)", f"  {DEPTH}: 2 messages (Image)",
        f"  {COLOUR}: 2 messages (Image)"]
    assert main(["scene", str(TABLE / "table_1_26.png"), "--topic", DEPTH]) == 2
    assert "--topic: for ROS recordings (a .bag file or a ROS 2 bag folder); no input is one" in \
        capsys.readouterr().err


@pytest.mark.parametrize("ros1", [False, True], ids=["ros2-sqlite3", "ros1-bag"])
def test_scene_live_answers_or_drops_every_frame_of_a_recording_at_its_own_rate(tmp_path, capsys, frame_26, ros1):
    """Six frames 50 ms apart (20 frames/s), each taking far longer to process: the live replay never
    falls behind the camera; every frame is answered or reported dropped, in order, with latencies."""
    bag = tmp_path / ("live.bag" if ros1 else "live")
    _write_recording(bag, [frame_26] * 6, ros1=ros1, period_ns=50_000_000)
    assert main(["scene", str(bag), "--topic", TOPIC, "--live", "--track"]) == 0
    captured = capsys.readouterr()
    lines = [json.loads(line) for line in captured.out.splitlines()]
    assert [r["received_ns"] for r in lines] == [1700000000 * 10**9 + i * 50_000_000 for i in range(6)]
    kept = [i for i, r in enumerate(lines) if not r.get("dropped")]
    assert kept[0] == 0 and kept[-1] == 5 and len(kept) < 6  # the first, and the last: the newest
    answered = [lines[i] for i in kept]
    assert all(r["latency_ms"] > 0 and r["objects"] and r["stamp_ns"] == r["received_ns"] + 5 for r in answered)
    assert len({o["track"]["id"] for r in answered for o in r["objects"]}) == len(answered[0]["objects"])
    summary = captured.err.strip().splitlines()[-1]
    assert summary.startswith(f"live: {len(answered)} frames answered, {6 - len(answered)} dropped; latency p50 ")
    assert "p95" in summary and "frames/s" in summary
