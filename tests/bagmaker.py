"""Write small ROS 1 / ROS 2 bags for the import tests, with rosbags' own writers.

Colour, depth, camera info, joystick and velocity messages are built from the project's class
timelines: each class has a joystick pose and a walker velocity that the test map turns back
into that class, so a test can compare imported labels with the ones it wrote.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

#: axes (turn, forward) and velocity (linear.x, angular.z) per class index.
JOY_AXES = {0: (0.0, 0.0), 1: (0.0, 1.0), 2: (-1.0, 0.6), 3: (1.0, 0.6)}
VELOCITY = {0: (0.0, 0.0), 1: (0.5, 0.0), 2: (0.3, -0.6), 3: (0.3, 0.6)}
TOPICS = {
    "colour": "/camera/color/image_raw",
    "depth": "/camera/aligned_depth_to_color/image_raw",
    "camera_info": "/camera/color/camera_info",
    "joystick": "/joy",
    "velocity": "/cmd_vel",
}
T0_NS = 1_700_000_000_000_000_000


@dataclass
class BagContent:
    rgb: np.ndarray  # uint8 [T, H, W, 3]
    depth: np.ndarray  # uint16 or float32 [Td, H, W]
    rgb_t: np.ndarray  # int64 ns
    depth_t: np.ndarray  # int64 ns
    joy: np.ndarray  # class per colour frame (published at each colour stamp)
    vel: np.ndarray
    fx: float = 30.0
    cx: float = 16.0
    distortion: tuple[float, ...] = (0.1, -0.05, 0.0, 0.0, 0.01)
    colour_encoding: str = "rgb8"  # rgb8, bgr8, jpeg, png
    depth_encoding: str = "16UC1"  # 16UC1, 32FC1, compressedDepth
    velocity_type: str = "geometry_msgs/msg/Twist"
    topics: dict[str, str] = field(default_factory=lambda: dict(TOPICS))
    depth_lens: tuple[float, float] | None = None  # (fx, cx) of a separate depth camera info
    extra: Sequence[tuple[str, str, object]] = ()  # (topic, msgtype, data): one message each


def stamps(n: int, fps: float = 30.0, t0: int = T0_NS) -> np.ndarray:
    return t0 + np.rint(np.arange(n) * 1e9 / fps).astype(np.int64)


def _time(ts, ns: int):  # type: ignore[no-untyped-def]
    return ts.types["builtin_interfaces/msg/Time"](sec=int(ns // 10**9), nanosec=int(ns % 10**9))


def _header(ts, ros: int, ns: int, frame: str = "camera"):  # type: ignore[no-untyped-def]
    header = ts.types["std_msgs/msg/Header"]
    if ros == 1:
        return header(seq=0, stamp=_time(ts, ns), frame_id=frame)
    return header(stamp=_time(ts, ns), frame_id=frame)


def _image(ts, ros, ns, array, encoding):  # type: ignore[no-untyped-def]
    import cv2

    if encoding in ("jpeg", "png"):
        ok, buf = cv2.imencode(f".{'jpg' if encoding == 'jpeg' else 'png'}", array[..., ::-1])
        assert ok
        msg = ts.types["sensor_msgs/msg/CompressedImage"](
            header=_header(ts, ros, ns), format=encoding, data=buf.ravel()
        )
        return msg, "sensor_msgs/msg/CompressedImage"
    if encoding == "compressedDepth":
        ok, buf = cv2.imencode(".png", array)
        assert ok
        data = np.concatenate([np.zeros(12, np.uint8), buf.ravel()])
        msg = ts.types["sensor_msgs/msg/CompressedImage"](
            header=_header(ts, ros, ns), format="16UC1; compressedDepth png", data=data
        )
        return msg, "sensor_msgs/msg/CompressedImage"
    if encoding == "bgr8":
        array = np.ascontiguousarray(array[..., ::-1])
    height, width = array.shape[:2]
    raw = np.ascontiguousarray(array).view(np.uint8).reshape(height, -1)
    msg = ts.types["sensor_msgs/msg/Image"](
        header=_header(ts, ros, ns),
        height=height,
        width=width,
        encoding=encoding,
        is_bigendian=0,
        step=raw.shape[1],
        data=raw.ravel(),
    )
    return msg, "sensor_msgs/msg/Image"


def _camera_info(ts, ros, ns, c: BagContent, depth: bool = False):  # type: ignore[no-untyped-def]
    height, width = (c.depth if depth else c.rgb).shape[1:3]
    fx, cx = c.depth_lens if depth and c.depth_lens else (c.fx, c.cx)
    k = np.array([fx, 0, cx, 0, fx, cx, 0, 0, 1], dtype=np.float64)
    fields = {
        "header": _header(ts, ros, ns),
        "height": height,
        "width": width,
        "distortion_model": "plumb_bob",
        "binning_x": 0,
        "binning_y": 0,
        "roi": ts.types["sensor_msgs/msg/RegionOfInterest"](
            x_offset=0, y_offset=0, height=0, width=0, do_rectify=False
        ),
    }
    names = ("D", "K", "R", "P") if ros == 1 else ("d", "k", "r", "p")
    fields[names[0]] = np.asarray(c.distortion, dtype=np.float64)
    fields[names[1]] = k
    fields[names[2]] = np.eye(3).ravel()
    fields[names[3]] = np.zeros(12)
    return ts.types["sensor_msgs/msg/CameraInfo"](**fields)


def _velocity(ts, ros, ns, cls, msgtype):  # type: ignore[no-untyped-def]
    vec = ts.types["geometry_msgs/msg/Vector3"]
    lin, ang = VELOCITY[int(cls)]
    twist = ts.types["geometry_msgs/msg/Twist"](
        linear=vec(x=lin, y=0.0, z=0.0), angular=vec(x=0.0, y=0.0, z=ang)
    )
    if msgtype == "geometry_msgs/msg/Twist":
        return twist
    if msgtype == "geometry_msgs/msg/TwistStamped":
        return ts.types[msgtype](header=_header(ts, ros, ns), twist=twist)
    pose = ts.types["geometry_msgs/msg/PoseWithCovariance"](
        pose=ts.types["geometry_msgs/msg/Pose"](
            position=ts.types["geometry_msgs/msg/Point"](x=0.0, y=0.0, z=0.0),
            orientation=ts.types["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=0.0, w=1.0),
        ),
        covariance=np.zeros(36),
    )
    return ts.types["nav_msgs/msg/Odometry"](
        header=_header(ts, ros, ns),
        child_frame_id="base_link",
        pose=pose,
        twist=ts.types["geometry_msgs/msg/TwistWithCovariance"](
            twist=twist, covariance=np.zeros(36)
        ),
    )


def write_bag(path: Path, c: BagContent, ros: int = 1, storage: str = "sqlite3") -> Path:
    """Write ``c`` as a ROS 1 ``.bag`` or a ROS 2 bag folder (sqlite3 or mcap) at ``path``."""
    from rosbags.typesys import Stores, get_typestore

    ts = get_typestore(Stores.ROS1_NOETIC if ros == 1 else Stores.ROS2_HUMBLE)
    serialize = ts.serialize_ros1 if ros == 1 else ts.serialize_cdr
    messages: list[tuple[int, str, str, object]] = []  # (bag time, topic, type, msg)
    top = c.topics
    if "camera_info" in top:
        messages.append(
            (
                int(c.rgb_t[0]) - 1,
                top["camera_info"],
                "sensor_msgs/msg/CameraInfo",
                _camera_info(ts, ros, int(c.rgb_t[0]), c),
            )
        )
    if "depth_camera_info" in top:
        messages.append(
            (
                int(c.rgb_t[0]) - 1,
                top["depth_camera_info"],
                "sensor_msgs/msg/CameraInfo",
                _camera_info(ts, ros, int(c.rgb_t[0]), c, depth=True),
            )
        )
    for i, ns in enumerate(c.rgb_t):
        msg, kind = _image(ts, ros, int(ns), c.rgb[i], c.colour_encoding)
        messages.append((int(ns), top["colour"], kind, msg))
        if "joystick" in top:
            turn, forward = JOY_AXES[int(c.joy[i])]
            joy = ts.types["sensor_msgs/msg/Joy"](
                header=_header(ts, ros, int(ns)),
                axes=np.array([turn, forward], dtype=np.float32),
                buttons=np.array([0, 0], dtype=np.int32),
            )
            messages.append((int(ns), top["joystick"], "sensor_msgs/msg/Joy", joy))
        if "velocity" in top:
            vel = _velocity(ts, ros, int(ns), c.vel[i], c.velocity_type)
            messages.append((int(ns), top["velocity"], c.velocity_type, vel))
    for j, ns in enumerate(c.depth_t):
        msg, kind = _image(ts, ros, int(ns), c.depth[j], c.depth_encoding)
        messages.append((int(ns) + 1000, top["depth"], kind, msg))
    for topic, msgtype, value in c.extra:
        messages.append((int(c.rgb_t[0]) - 2, topic, msgtype, ts.types[msgtype](data=value)))
    messages.sort(key=lambda m: m[0])
    if ros == 1:
        from rosbags.rosbag1 import Writer

        writer = Writer(path)
    else:
        from rosbags.rosbag2 import StoragePlugin, Writer

        plugin = StoragePlugin.MCAP if storage == "mcap" else StoragePlugin.SQLITE3
        writer = Writer(path, version=9, storage_plugin=plugin)
    with writer:
        conns: dict[str, object] = {}
        for t, topic, msgtype, msg in messages:
            if topic not in conns:
                conns[topic] = writer.add_connection(topic, msgtype, typestore=ts)
            writer.write(conns[topic], t, serialize(msg, msgtype))
    return path


def class_timeline(n: int) -> tuple[np.ndarray, np.ndarray]:
    """JOY and VEL per frame: stop, walk, turn right, walk, stop (VEL two frames behind)."""
    bounds = np.linspace(0, n, 6).astype(int)
    joy = np.zeros(n, dtype=np.int64)
    for k, cls in enumerate((0, 1, 2, 1, 0)):
        joy[bounds[k] : bounds[k + 1]] = cls
    vel = np.concatenate([joy[:2], joy[:-2]])
    return joy, vel


def content(n: int = 36, size: int = 32, fps: float = 30.0, seed: int = 0, **kw) -> BagContent:  # type: ignore[no-untyped-def]
    """A small recording: random colour, depth 500..3000 mm, the class timeline."""
    rng = np.random.default_rng(seed)
    rgb = rng.integers(0, 256, (n, size, size, 3), dtype=np.uint8)
    depth = rng.integers(500, 3000, (n, size, size), dtype=np.uint16)
    joy, vel = class_timeline(n)
    t = stamps(n, fps)
    depth_t = t + 2_000_000  # depth 2 ms after colour, as a real camera's streams
    return BagContent(rgb=rgb, depth=depth, rgb_t=t, depth_t=depth_t, joy=joy, vel=vel, **kw)


MAP_YAML = """\
name: test-walker
topics:
  colour: {colour}
  depth: {depth}
  camera_info: {camera_info}
  joystick: {joystick}
  velocity: {velocity}
depth:
  scale_mm: 1.0
camera:
  fps: 30
labels:
  joy: {{forward_axis: 1, turn_axis: 0, walk_threshold: 0.5, turn_threshold: 0.5, dead_zone: 0.1}}
  vel: {{linear_threshold: 0.1, angular_threshold: 0.3}}
trials:
  defaults: {{participant: 1, turn: right, radius: wide, speed_mps: 0.7, light: indoor}}
"""


def write_map(path: Path, extra: str = "", **topics: str) -> Path:
    """A test map naming the bag's topics (``extra`` YAML appended, overriding nothing)."""
    names = {**TOPICS, **topics}
    path.write_text(MAP_YAML.format(**names) + extra, encoding="utf-8")
    return path
