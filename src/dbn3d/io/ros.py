"""ROS ``sensor_msgs/PointCloud2`` in and out, and ROS recordings, without ROS.

A robot's driver publishes its clouds as PointCloud2 messages (``openni_launch``,
``realsense2_camera``, ``azure_kinect_ros_driver``, PCL's ``toROSMsg``); a node converts one with
:func:`from_pointcloud2` and publishes objects back with :func:`to_pointcloud2`. Neither imports
ROS: a message is read through its fields (``height``, ``width``, ``fields`` with ``name``,
``offset``, ``datatype``, ``count``, ``is_bigendian``, ``point_step``, ``row_step``, ``data``,
``is_dense``), so a ``rospy`` or ``rclpy`` message, a ``rosbags`` message or a ``dict`` of the
same keys all work.

The field names are PCL's (``x y z rgb rgba intensity normal_x ...``, as in a PCD file) and are
mapped to a :class:`PointCloud` by the PCD reader's own rules; the layout is the message
definition's (sensor_msgs/msg/PointField.msg: datatypes INT8 = 1 ... FLOAT64 = 8; each point
``point_step`` bytes, each row ``row_step`` bytes, fields at their ``offset``, padding anywhere).

Recordings (a ROS 1 ``.bag``, a ROS 2 bag folder) are read with ``rosbags`` (``pip install
'dbn3d[ros]'``, imported only when a recording is opened): :func:`read_recording` gives the frames
of a PointCloud2 topic, or of a depth ``Image`` topic with its colour topic and ``CameraInfo``
(:func:`image_from_msg`, :func:`camera_intrinsics`); :func:`dbn3d.scene.recording_frames` makes
scene frames of them.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path

import numpy as np

from ..cloud import PointCloud, as_cloud
from ..errors import CloudFormatError, MissingDependencyError
from .pcd import PcdHeader, _columns_to_cloud, _unique_names

__all__ = ["from_pointcloud2", "to_pointcloud2", "POINTFIELD_DATATYPES", "read_recording", "pointcloud2_topics",
           "recording_topics", "frame_count", "is_recording", "up_of_frame", "image_from_msg", "camera_intrinsics"]

#: PointField datatype constants -> (numpy type code, PCD TYPE letter)
POINTFIELD_DATATYPES = {1: ("i1", "I"), 2: ("u1", "U"), 3: ("i2", "I"), 4: ("u2", "U"),
                        5: ("i4", "I"), 6: ("u4", "U"), 7: ("f4", "F"), 8: ("f8", "F")}
_FLOAT32 = 7


def _bytes(raw) -> np.ndarray:
    """A message's ``data`` as uint8: bytes, bytearray, memoryview, array.array, an ndarray or a list."""
    return np.asarray(raw, dtype=np.uint8) if isinstance(raw, list | tuple) else np.frombuffer(raw, dtype=np.uint8)


def _get(msg, key, where):
    try:
        return msg[key] if isinstance(msg, Mapping) else getattr(msg, key)
    except (KeyError, AttributeError):
        raise CloudFormatError(where, f"not a PointCloud2 message: it has no {key!r}") from None


def _count(value, key, where, minimum=0) -> int:
    try:
        number = int(value)
    except (TypeError, ValueError):
        raise CloudFormatError(where, f"{key} must be an integer, got {value!r}") from None
    if number != value or number < minimum:
        raise CloudFormatError(where, f"{key} must be an integer >= {minimum}, got {value!r}")
    return number


def from_pointcloud2(msg, *, keep_invalid: bool = False, name: str = "<PointCloud2>") -> PointCloud:
    """A cloud from a ``sensor_msgs/PointCloud2`` message (or a mapping of its fields).

    Parameters
    ----------
    msg : PointCloud2 message or mapping
        ``data`` may be ``bytes``, ``bytearray``, ``memoryview``, ``array.array('B')`` (rclpy),
        a uint8 ndarray or a list of ints.
    keep_invalid : bool, default=False
        Keep points with a NaN or infinite coordinate, so that an organised cloud (``height >
        1``) keeps its ``shape``; by default they are dropped and each kept point keeps its pixel
        (column, row) in ``pixels``, as :func:`dbn3d.io.read_pcd` does.
    name : str
        Named in errors (a topic, a bag file).

    Returns
    -------
    PointCloud
        Points in the message's frame and unit (metres in ROS); colour from a packed ``rgb``
        (FLOAT32 or UINT32, 0x00RRGGBB) or ``rgba`` field, or from ``r g b``; normals,
        curvature and intensity when present; any other field in ``extra``.

    Raises
    ------
    CloudFormatError
        A message without x, y, z, an unknown datatype, a field outside ``point_step``, or
        ``data`` shorter than ``height * row_step``.
    """
    height = _count(_get(msg, "height", name), "height", name)
    width = _count(_get(msg, "width", name), "width", name)
    point_step = _count(_get(msg, "point_step", name), "point_step", name)
    row_step = _count(_get(msg, "row_step", name), "row_step", name)
    big = bool(_get(msg, "is_bigendian", name))
    data = _bytes(_get(msg, "data", name))
    names, formats, offsets, sizes, types, counts = [], [], [], [], [], []
    for f in _get(msg, "fields", name):
        field_name = str(_get(f, "name", name))
        datatype = _get(f, "datatype", name)
        if datatype not in POINTFIELD_DATATYPES:
            raise CloudFormatError(name, f"field {field_name!r} has PointField datatype {datatype!r}; "
                                         "known: 1-8 (INT8 ... FLOAT64)")
        code, letter = POINTFIELD_DATATYPES[datatype]
        count = _count(_get(f, "count", name), f"field {field_name!r} count", name, minimum=1)
        offset = _count(_get(f, "offset", name), f"field {field_name!r} offset", name)
        size = np.dtype(code).itemsize
        if offset + size * count > point_step:
            raise CloudFormatError(name, f"field {field_name!r} (offset {offset}, {count} x {size} bytes) lies "
                                         f"beyond point_step {point_step}")
        names.append(field_name)
        typed = (">" if big else "<") + code
        formats.append((typed, (count,)) if count > 1 else typed)
        offsets.append(offset)
        sizes.append(size)
        types.append(letter)
        counts.append(count)
    if width and height and row_step < width * point_step:
        raise CloudFormatError(name, f"row_step {row_step} is less than width {width} x point_step {point_step}")
    if data.size < height * row_step:
        raise CloudFormatError(name, f"data holds {data.size} bytes; height {height} x row_step {row_step} "
                                     f"needs {height * row_step}")
    keys = _unique_names(names)
    dtype = np.dtype({"names": keys, "formats": formats, "offsets": offsets, "itemsize": point_step})
    rows = data[:height * row_step].reshape(height, row_step)[:, :width * point_step]
    table = np.ascontiguousarray(rows).reshape(-1).view(dtype) if width and height else np.zeros(0, dtype)
    columns = {}
    for key in keys:
        column = table[key]
        if column.dtype.byteorder == ">":  # bits kept: a packed rgb read as float must not be converted
            column = column.byteswap().view(column.dtype.newbyteorder("<"))
        columns[key] = column
    header = PcdHeader(fields=keys, sizes=sizes, types=types, counts=counts, width=width, height=height,
                       points=width * height, data="binary")
    return _columns_to_cloud(columns, header, name, keep_invalid)


def to_pointcloud2(cloud) -> dict:
    """The fields of a ``sensor_msgs/PointCloud2`` message holding ``cloud``.

    Returns
    -------
    dict
        ``height``, ``width`` (the cloud's ``shape`` when organised, else 1 x N), ``fields`` (a list
        of dicts ``name, offset, datatype, count``), ``is_bigendian`` (False), ``point_step``,
        ``row_step``, ``data`` (bytes) and ``is_dense``: FLOAT32 ``x y z``, then ``rgb`` packed
        0x00RRGGBB in a FLOAT32 (PCL's and RViz's convention), ``intensity``, ``normal_x y z`` and
        ``curvature`` when the cloud has them. Fill a message with it::

            d = to_pointcloud2(cloud)
            msg = PointCloud2(header=header, fields=[PointField(**f) for f in d.pop("fields")], **d)
    """
    cloud = as_cloud(cloud, "to_pointcloud2")
    n = len(cloud)
    columns = [("x", cloud.xyz[:, 0]), ("y", cloud.xyz[:, 1]), ("z", cloud.xyz[:, 2])]
    if cloud.has_color:
        rgb = cloud.rgb.astype(np.uint32)
        columns.append(("rgb", ((rgb[:, 0] << 16) | (rgb[:, 1] << 8) | rgb[:, 2]).view(np.float32)))
    if cloud.intensity is not None:
        columns.append(("intensity", cloud.intensity))
    if cloud.normals is not None:
        columns += [(f"normal_{a}", cloud.normals[:, i]) for i, a in enumerate("xyz")]
    if cloud.curvature is not None:
        columns.append(("curvature", cloud.curvature))
    table = np.empty(n, dtype=[(key, "<f4") for key, _ in columns])
    for key, values in columns:
        table[key] = values
    height, width = (int(cloud.shape[0]), int(cloud.shape[1])) if cloud.is_organized else (1, n)
    step = table.dtype.itemsize
    fields = [{"name": key, "offset": 4 * i, "datatype": _FLOAT32, "count": 1}
              for i, (key, _) in enumerate(columns)]
    return {"height": height, "width": width, "fields": fields, "is_bigendian": False, "point_step": step,
            "row_step": step * width, "data": table.tobytes(), "is_dense": bool(np.isfinite(cloud.xyz).all())}


# ------------------------------------------------------------------------ recordings
POINTCLOUD2_TYPES = ("sensor_msgs/msg/PointCloud2", "sensor_msgs/PointCloud2")
IMAGE_TYPES = ("sensor_msgs/msg/Image", "sensor_msgs/Image")
CAMERA_INFO_TYPES = ("sensor_msgs/msg/CameraInfo", "sensor_msgs/CameraInfo")
#: Image encodings read as depth: (numpy type, values a metre)
DEPTH_ENCODINGS = {"16UC1": ("u2", 1000.0), "mono16": ("u2", 1000.0), "32FC1": ("f4", 1.0)}
#: Image encodings read as colour: (channels, order of R, G, B)
COLOUR_ENCODINGS = {"rgb8": (3, (0, 1, 2)), "bgr8": (3, (2, 1, 0)), "rgba8": (4, (0, 1, 2)),
                    "bgra8": (4, (2, 1, 0)), "mono8": (1, (0, 0, 0))}


def is_recording(path) -> bool:
    """Whether ``path`` is a ROS recording: a ROS 1 ``.bag`` file or a ROS 2 bag folder (its
    ``metadata.yaml`` beside the ``.db3`` / ``.mcap`` files)."""
    p = Path(path)
    return (p.suffix.lower() == ".bag" and p.is_file()) or (p.is_dir() and (p / "metadata.yaml").is_file())


def _reader(path):
    try:
        from rosbags.highlevel import AnyReader
        from rosbags.typesys import Stores, get_typestore
    except ImportError:
        raise MissingDependencyError("reading ROS recordings needs rosbags: pip install 'dbn3d[ros]'") from None
    return AnyReader([path], default_typestore=get_typestore(Stores.ROS2_HUMBLE))


def recording_topics(path) -> dict[str, tuple[str, int]]:
    """Every topic of a ROS recording: its message type and count."""
    try:
        with _reader(Path(path)) as reader:
            topics: dict[str, tuple[str, int]] = {}
            for c in reader.connections:
                kind, n = topics.get(c.topic, (c.msgtype, 0))
                topics[c.topic] = (kind, n + int(c.msgcount))
            return topics
    except MissingDependencyError:
        raise
    except Exception as exc:  # rosbags' own errors (a damaged bag, an unknown version) name no file
        raise CloudFormatError(path, f"not a readable ROS recording ({exc})") from None


def pointcloud2_topics(path) -> dict[str, int]:
    """The PointCloud2 topics of a ROS recording and their message counts."""
    return {t: n for t, (kind, n) in recording_topics(path).items() if kind in POINTCLOUD2_TYPES}


def _frame_topics(topics) -> str:
    names = sorted(t for t, (kind, _) in topics.items() if kind in POINTCLOUD2_TYPES + IMAGE_TYPES)
    return ", ".join(names) or "none"


def _frame_topic(path, topics, topic):
    """The topic whose messages are the frames: ``topic``, or the one PointCloud2 topic there is."""
    if topic is None:
        clouds = [t for t, (kind, _) in topics.items() if kind in POINTCLOUD2_TYPES]
        if len(clouds) != 1:
            raise CloudFormatError(path, f"give the topic (--topic): its PointCloud2 and Image topics are "
                                         f"{_frame_topics(topics)}")
        topic = clouds[0]
    if topics.get(topic, ("",))[0] not in POINTCLOUD2_TYPES + IMAGE_TYPES:
        raise CloudFormatError(path, f"no PointCloud2 or Image topic {topic!r}; its PointCloud2 and Image topics "
                                     f"are {_frame_topics(topics)}")
    return topic


def frame_count(path, topic: str | None = None, *, every: int = 1) -> int:
    """How many frames :func:`read_recording` gives for these arguments (from the recording's index)."""
    topics = recording_topics(path)
    return -(-topics[_frame_topic(path, topics, topic)][1] // int(every))


def _stamp(msg, timestamp) -> int:
    stamp = int(msg.header.stamp.sec) * 1_000_000_000 + int(msg.header.stamp.nanosec)
    return stamp or int(timestamp)


def _messages(reader, path, topic, kind_name):
    """(index, receive time, message) of one topic, deserialised; a corrupt message names itself."""
    connections = [c for c in reader.connections if c.topic == topic]
    for index, (connection, timestamp, raw) in enumerate(reader.messages(connections=connections)):
        try:
            msg = reader.deserialize(raw, connection.msgtype)
        except Exception as exc:  # a truncated or corrupt message
            raise CloudFormatError(f"{path}:{topic}#{index}", f"not a readable {kind_name} message ({exc})") from None
        yield index, timestamp, msg


def image_from_msg(msg, *, name: str = "<Image>") -> np.ndarray:
    """The array of a ``sensor_msgs/Image``: (H, W) uint16 or float32 for a depth encoding
    (:data:`DEPTH_ENCODINGS`), (H, W, 3) uint8 RGB for a colour one (:data:`COLOUR_ENCODINGS`;
    ``mono8`` repeated in the three channels). Rows may be padded (``step``)."""
    encoding = str(_get(msg, "encoding", name))
    height = _count(_get(msg, "height", name), "height", name)
    width = _count(_get(msg, "width", name), "width", name)
    step = _count(_get(msg, "step", name), "step", name)
    data = _bytes(_get(msg, "data", name))
    if encoding in DEPTH_ENCODINGS:
        code, channels = DEPTH_ENCODINGS[encoding][0], 1
        dtype = np.dtype((">" if _get(msg, "is_bigendian", name) else "<") + code)
    elif encoding in COLOUR_ENCODINGS:
        dtype, channels = np.dtype(np.uint8), COLOUR_ENCODINGS[encoding][0]
    else:
        raise CloudFormatError(name, f"image encoding {encoding!r}; dbn3d reads depth as "
                                     f"{', '.join(DEPTH_ENCODINGS)} and colour as {', '.join(COLOUR_ENCODINGS)}")
    row = width * channels * dtype.itemsize
    if step < row or data.size < height * step:
        raise CloudFormatError(name, f"a {width}x{height} {encoding} image needs step >= {row} and "
                                     f"{height} x step bytes; it has step {step} and {data.size} bytes")
    rows = np.ascontiguousarray(data[:height * step].reshape(height, step)[:, :row])
    image = rows.view(dtype).reshape(height, width, channels).astype(dtype.newbyteorder("="))
    if encoding in DEPTH_ENCODINGS:
        return image[:, :, 0]
    return np.ascontiguousarray(image[:, :, list(COLOUR_ENCODINGS[encoding][1])])


def camera_intrinsics(msg, *, name: str = "<CameraInfo>") -> tuple[float, float, float, float]:
    """(fx, fy, cx, cy) of a ``sensor_msgs/CameraInfo`` (its ``k``, ROS 1's ``K``)."""
    k = None
    for key in ("k", "K"):
        try:
            k = _get(msg, key, name)
            break
        except CloudFormatError:
            continue
    k = np.asarray(k if k is not None else [], dtype=np.float64).reshape(-1)
    if k.size != 9 or not np.isfinite(k).all() or k[0] <= 0 or k[4] <= 0:
        raise CloudFormatError(name, f"camera_info has no usable K (fx, fy > 0): {k.tolist()}")
    return float(k[0]), float(k[4]), float(k[2]), float(k[5])


def read_recording(path, topic: str | None = None, *, every: int = 1, colour_topic: str | None = None,
                   info_topic: str | None = None, max_offset: float = 0.02, skip_errors: bool = False,
                   lazy: bool = False):
    """The frames of one topic of a ROS recording, every ``every``-th message.

    Parameters
    ----------
    path : str or path-like
        A ROS 1 ``.bag`` file or a ROS 2 bag folder (read with ``rosbags``: ``pip install
        'dbn3d[ros]'``; no ROS installation needed).
    topic : str, optional
        A ``PointCloud2`` topic (``/camera/depth_registered/points``), or a depth ``Image``
        topic (``/camera/aligned_depth_to_color/image_raw``: 16UC1 millimetres or 32FC1
        metres). May be left out when the recording has one PointCloud2 topic.
    every : int, default=1
        Keep the 1st, (1 + every)-th, ... message (a 30 Hz camera gives 30 frames a second).
    colour_topic : str, optional
        With a depth topic: the colour ``Image`` topic registered to it
        (``/camera/color/image_raw``); each depth image takes the colour image nearest in time,
        within ``max_offset`` seconds.
    info_topic : str, optional
        With a depth topic: its ``CameraInfo`` (default: ``camera_info`` beside the depth topic,
        as ROS drivers publish it).
    max_offset : float, default=0.02
        Seconds between a depth image's stamp and its colour image's.
    skip_errors : bool, default=False
        A message that gives no frame (malformed, or a depth image without a colour image near
        it) raises; with True its error is yielded in place of its data and the rest is read.
    lazy : bool, default=False
        Yield ``(index, receive time (ns), decode)`` instead, ``decode()`` giving ``(stamp,
        frame_id, data)``: a PointCloud2 message is deserialised only when decoded (a live replay
        drops messages unread, as a subscriber's queue does); depth images are read at once.

    Yields
    ------
    index : int
        The message's place on its topic (0-based, before ``every``).
    stamp_ns : int
        Its header stamp in nanoseconds (the recording time where the stamp is 0).
    frame_id : str
        Its header's frame.
    data : PointCloud or dict
        For a PointCloud2 topic, :func:`from_pointcloud2` of it, invalid points kept (an
        organised cloud keeps its ``shape``: :func:`dbn3d.scene.frame_from_cloud` takes the image
        size from it). For a depth topic, ``{"depth": (H, W) array, "depth_scale": values a
        metre, "colour": (H, W, 3) uint8 or None, "intrinsics": (fx, fy, cx, cy) or None}``, the
        arguments of :func:`dbn3d.scene.frame_from_rgbd`.

    Raises
    ------
    CloudFormatError
        No such topic (the frame topics there are named), a topic of another type, a depth image
        without a colour image near it, a damaged recording or message.
    """
    path = Path(path)
    if int(every) < 1:
        raise ValueError(f"every must be >= 1, got {every!r}")
    topics = recording_topics(path)
    topic = _frame_topic(path, topics, topic)
    for extra, kinds in ((colour_topic, IMAGE_TYPES), (info_topic, CAMERA_INFO_TYPES)):
        if extra is not None and topics.get(extra, ("",))[0] not in kinds:
            raise CloudFormatError(path, f"no {kinds[0].rsplit('/', 1)[-1]} topic {extra!r}")
    with _reader(path) as reader:
        if topics[topic][0] in POINTCLOUD2_TYPES and lazy:
            connections = [c for c in reader.connections if c.topic == topic]
            # the reader's own types: a message handed out after the recording's end is read then too
            ts = reader.typestore
            deserialize = ts.deserialize_cdr if reader.is2 else ts.deserialize_ros1
            for index, (connection, timestamp, raw) in enumerate(reader.messages(connections=connections)):
                if not index % int(every):
                    yield index, int(timestamp), _decoder(deserialize, path, topic, index, connection, timestamp,
                                                          raw, skip_errors)
            return
        if topics[topic][0] in POINTCLOUD2_TYPES:
            for index, timestamp, msg in _messages(reader, path, topic, "PointCloud2"):
                if index % int(every):
                    continue
                try:
                    data = from_pointcloud2(msg, keep_invalid=True, name=f"{path}:{topic}#{index}")
                except CloudFormatError as exc:
                    if not skip_errors:
                        raise
                    data = exc
                yield index, _stamp(msg, timestamp), str(msg.header.frame_id), data
            return
        intrinsics = None
        info_topic = info_topic or topic.rsplit("/", 1)[0] + "/camera_info"
        if topics.get(info_topic, ("",))[0] in CAMERA_INFO_TYPES:
            for index, _, msg in _messages(reader, path, info_topic, "CameraInfo"):
                intrinsics = camera_intrinsics(msg, name=f"{path}:{info_topic}#{index}")
                break
        frames = _depth_frames(reader, path, topic, colour_topic, intrinsics, int(every), float(max_offset),
                               skip_errors)
        if not lazy:
            yield from frames
            return
        for index, stamp, frame_id, data in frames:
            yield index, stamp, (lambda s=stamp, f=frame_id, d=data: (s, f, d))


def _decoder(deserialize, path, topic, index, connection, timestamp, raw, skip_errors):
    """``decode()`` of one PointCloud2 message of a lazy :func:`read_recording`."""
    def decode():
        name = f"{path}:{topic}#{index}"
        try:
            msg = deserialize(raw, connection.msgtype)
        except Exception as exc:  # a truncated or corrupt message
            error = CloudFormatError(name, f"not a readable PointCloud2 message ({exc})")
            if not skip_errors:
                raise error from None
            return int(timestamp), "", error
        try:
            data = from_pointcloud2(msg, keep_invalid=True, name=name)
        except CloudFormatError as exc:
            if not skip_errors:
                raise
            data = exc
        return _stamp(msg, timestamp), str(msg.header.frame_id), data

    return decode


def _depth_frames(reader, path, topic, colour_topic, intrinsics, every, max_offset, skip_errors):
    """Depth images in time order, each with the nearest colour image (the last before it or the
    first after it) when ``colour_topic`` is given."""
    wanted = [c for c in reader.connections if c.topic in (topic, colour_topic)]
    pending, before = [], None  # depth messages waiting for the next colour one; the last colour one

    def emit(index, stamp, msg, colour):
        where = f"{path}:{topic}#{index}"
        try:
            depth = image_from_msg(msg, name=where)
            if str(msg.encoding) not in DEPTH_ENCODINGS:
                raise CloudFormatError(where, f"image encoding {msg.encoding!r} is not depth "
                                              f"({', '.join(DEPTH_ENCODINGS)}); is it the colour topic?")
            image = None
            if colour_topic is not None:
                near = [c for c in colour if c is not None and abs(c[0] - stamp) <= max_offset * 1e9]
                if not near:
                    raise CloudFormatError(where, f"no colour image on {colour_topic} within {max_offset} s of it")
                image = image_from_msg(min(near, key=lambda c: abs(c[0] - stamp))[1], name=f"{path}:{colour_topic}")
                if image.ndim != 3:
                    raise CloudFormatError(f"{path}:{colour_topic}", "a depth encoding on the colour topic")
        except CloudFormatError as exc:
            if not skip_errors:
                raise
            return index, stamp, str(msg.header.frame_id), exc
        return (index, stamp, str(msg.header.frame_id),
                {"depth": depth, "depth_scale": DEPTH_ENCODINGS[str(msg.encoding)][1], "colour": image,
                 "intrinsics": intrinsics})

    count = 0
    for connection, timestamp, raw in reader.messages(connections=wanted):
        try:
            msg = reader.deserialize(raw, connection.msgtype)
        except Exception as exc:  # a truncated or corrupt message
            raise CloudFormatError(f"{path}:{connection.topic}", f"not a readable Image message ({exc})") from None
        if connection.topic == topic:
            index, count = count, count + 1
            if index % every:
                continue
            if colour_topic is None:
                yield emit(index, _stamp(msg, timestamp), msg, [])
            else:
                pending.append((index, _stamp(msg, timestamp), msg, before))
        else:
            colour = (_stamp(msg, timestamp), msg)
            for index, stamp, depth_msg, last in pending:
                yield emit(index, stamp, depth_msg, [last, colour])
            pending, before = [], colour
    for index, stamp, depth_msg, last in pending:
        yield emit(index, stamp, depth_msg, [last])


def up_of_frame(frame_id: str):
    """The camera's up in a ROS frame's axes by REP 103: (0, -1, 0) in an optical frame (``*_optical_frame``:
    x right, y down, z forward), (0, 0, 1) in any other named frame (x forward, y left, z up);
    None for an empty name."""
    if not frame_id:
        return None
    return (0.0, -1.0, 0.0) if frame_id.rstrip("/").endswith("optical_frame") else (0.0, 0.0, 1.0)
