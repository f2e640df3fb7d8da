"""Read ROS 1 bags, ROS 2 bags (sqlite3 ``.db3`` / ``.mcap``) and RealSense SDK bags.

Through ``rosbags`` (pure Python, maintained, the reader the ROS ecosystem uses without ROS):
its ``AnyReader`` opens all three, taking message definitions from the bag itself (a ROS 2 bag
without them falls back to the Humble types). Each image is decoded, registered to colour (when
the map gives extrinsics) and resized as it is read, so a long trial never holds full-size
frames it will not write. Every problem is a :class:`SourceError` naming the bag and the topic.
"""

from __future__ import annotations

import struct
import zlib
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from walkintent.importers import images
from walkintent.importers.errors import SourceError
from walkintent.importers.labels import joy_class, vel_class
from walkintent.importers.mapping import ImportMap
from walkintent.importers.recording import Intrinsics, Recording, Track
from walkintent.importers.register import register_depth

IMAGE = "sensor_msgs/msg/Image"
COMPRESSED = "sensor_msgs/msg/CompressedImage"
CAMERA_INFO = "sensor_msgs/msg/CameraInfo"
JOY = "sensor_msgs/msg/Joy"
TWIST = "geometry_msgs/msg/Twist"
TWIST_STAMPED = "geometry_msgs/msg/TwistStamped"
ODOMETRY = "nav_msgs/msg/Odometry"
FLOATS = ("std_msgs/msg/Float32", "std_msgs/msg/Float64")

#: The message types each role of the map accepts.
ROLE_TYPES: dict[str, tuple[str, ...]] = {
    "colour": (IMAGE, COMPRESSED),
    "depth": (IMAGE, COMPRESSED),
    "camera_info": (CAMERA_INFO,),
    "depth_camera_info": (CAMERA_INFO,),
    "joystick": (JOY,),
    "velocity": (TWIST, TWIST_STAMPED, ODOMETRY),
    "depth_units": FLOATS,
}
BAG_SUFFIXES = (".bag", ".db3", ".mcap")
#: ``progress(frames read, frames in the source)``
Progress = Callable[[int, int], None]


@dataclass(frozen=True)
class TopicRow:
    topic: str
    msgtype: str
    count: int
    rate_hz: float | None


def is_bag(path: Path) -> bool:
    """A ROS 1/SDK ``.bag``, a ROS 2 storage file or a ROS 2 bag folder."""
    return path.suffix in BAG_SUFFIXES or (path.is_dir() and (path / "metadata.yaml").is_file())


def _read_errors() -> tuple[type[BaseException], ...]:
    from rosbags.highlevel import AnyReaderError
    from rosbags.rosbag1 import ReaderError as Reader1Error
    from rosbags.rosbag2 import ReaderError as Reader2Error
    from rosbags.serde import SerdeError

    return (
        AnyReaderError,
        Reader1Error,
        Reader2Error,
        SerdeError,
        struct.error,
        zlib.error,
        EOFError,
        KeyError,
        IndexError,
        UnicodeDecodeError,
    )


@contextmanager
def open_bag(path: Path) -> Iterator[Any]:
    """An open ``AnyReader``; a bag that cannot be read is one ``SourceError``."""
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore

    if not path.exists():
        raise SourceError(path, "does not exist")
    if not is_bag(path):
        raise SourceError(path, "is not a bag (.bag, .db3, .mcap or a ROS 2 bag folder)")
    errors = _read_errors()
    default = get_typestore(Stores.ROS1_NOETIC if path.suffix == ".bag" else Stores.ROS2_HUMBLE)
    try:
        reader = AnyReader([path], default_typestore=default)
        reader.open()
    except errors as exc:
        raise SourceError(path, f"cannot be read ({_reason(exc)})") from None
    try:
        yield reader
    except errors as exc:
        raise SourceError(path, f"cannot be read ({_reason(exc)})") from None
    finally:
        try:
            reader.close()
        except errors:
            pass


def _reason(exc: BaseException) -> str:
    text = " ".join(str(a) for a in exc.args) or type(exc).__name__
    return text.splitlines()[0].rstrip(".") or type(exc).__name__


def topic_rows(path: Path) -> list[TopicRow]:
    """Each topic of a bag: type, message count and mean rate over its own span."""
    with open_bag(path) as reader:
        first: dict[str, int] = {}
        last: dict[str, int] = {}
        for conn, stamp, _ in reader.messages():
            first.setdefault(conn.topic, stamp)
            last[conn.topic] = stamp
        rows = []
        for topic, info in sorted(reader.topics.items()):
            span = (last.get(topic, 0) - first.get(topic, 0)) / 1e9
            rate = (info.msgcount - 1) / span if info.msgcount > 1 and span > 0 else None
            rows.append(TopicRow(topic, info.msgtype or "(mixed)", int(info.msgcount), rate))
    return rows


def _stamp(msg: Any, fallback: int) -> int:
    """A message's header stamp in ns (the bag's time when it has no header or a zero stamp)."""
    header = getattr(msg, "header", None)
    if header is None:
        return fallback
    ns = int(header.stamp.sec) * 1_000_000_000 + int(header.stamp.nanosec)
    return ns if ns > 0 else fallback


def _intrinsics(msg: Any) -> Intrinsics:
    k = getattr(msg, "k", None)
    k = getattr(msg, "K", None) if k is None else k
    d = getattr(msg, "d", None)
    d = getattr(msg, "D", None) if d is None else d
    k = [float(v) for v in k]
    return Intrinsics(
        width=int(msg.width),
        height=int(msg.height),
        fx=k[0],
        fy=k[4],
        cx=k[2],
        cy=k[5],
        distortion_model=str(msg.distortion_model),
        distortion=tuple(float(v) for v in d),
    )


def _connections(reader: Any, path: Path, imap: ImportMap, roles: tuple[str, ...]) -> dict:
    """role -> the mapped topic's connections, every type checked."""
    topics = reader.topics
    found: dict[str, list] = {}
    for role in roles:
        topic = getattr(imap.topics, role)
        if topic is None:
            continue
        if topic not in topics:
            raise SourceError(
                path,
                f"not in the bag (map key topics.{role}; list them with --print-topics)",
                topic,
            )
        msgtype = topics[topic].msgtype
        if msgtype not in ROLE_TYPES[role]:
            raise SourceError(
                path,
                f"message type {msgtype} is not supported for {role} (expected "
                f"{' or '.join(ROLE_TYPES[role])})",
                topic,
            )
        found[role] = list(topics[topic].connections)
    return found


def _first(reader: Any, conns: list) -> Any | None:
    for conn, _, raw in reader.messages(connections=conns):
        return reader.deserialize(raw, conn.msgtype)
    return None


@dataclass
class _Frames:
    """Stamped frames of one image topic, in the order they arrive."""

    t: list[int]
    frames: list[np.ndarray]

    def append(self, frame: np.ndarray, stamp: int) -> None:
        """Add one decoded frame; every frame of a topic must have the first one's size."""
        if self.frames and frame.shape != self.frames[0].shape:
            raise ValueError(
                f"frame sizes change within the bag ({self.frames[0].shape[1::-1]} "
                f"then {frame.shape[1::-1]}): set camera.size to import it"
            )
        self.t.append(stamp)
        self.frames.append(frame)


def read_bag(path: Path, imap: ImportMap, progress: Progress | None = None) -> Recording:
    """Read one bag into a :class:`Recording` (frames decoded, registered, resized).

    ``progress(done, total)`` is called after each colour frame (``total``: the topic's count).
    """
    import cv2

    with open_bag(path) as reader:
        roles = ("colour", "depth", "camera_info", "joystick", "velocity")
        if imap.depth.registration == "extrinsics":
            roles += ("depth_camera_info",)
        if imap.topics.depth_units is not None:
            roles += ("depth_units",)
        for needed in ("colour", "depth"):
            if getattr(imap.topics, needed) is None:
                raise SourceError(path, f"the map names no {needed} topic (topics.{needed})")
        conns = _connections(reader, path, imap, roles)
        n_colour = int(reader.topics[imap.topics.colour].msgcount)
        topic = imap.topics

        # Small, early facts first: the lens and the depth units.
        info = None
        if "camera_info" in conns:
            msg = _first(reader, conns["camera_info"])
            info = None if msg is None else _intrinsics(msg)
        depth_info = None
        if imap.depth.registration == "extrinsics":
            if "depth_camera_info" not in conns or info is None:
                raise SourceError(
                    path,
                    "depth.registration: extrinsics needs topics.camera_info and "
                    "topics.depth_camera_info",
                )
            msg = _first(reader, conns["depth_camera_info"])
            depth_info = None if msg is None else _intrinsics(msg)
            if depth_info is None:
                raise SourceError(path, "holds no camera info", topic.depth_camera_info)
        scale_mm = imap.depth.scale_mm
        if scale_mm is None and "depth_units" in conns:
            msg = _first(reader, conns["depth_units"])
            if msg is not None and float(msg.data) > 0:
                scale_mm = float(msg.data) * 1000.0  # the SDK stores metres per unit

        colour, depth = _Frames([], []), _Frames([], [])
        joy_t: list[int] = []
        joy_c: list[int] = []
        vel_t: list[int] = []
        vel_c: list[int] = []
        by_id = {c.id: (role, c) for role, cs in conns.items() for c in cs}
        wanted = [
            c for role in ("colour", "depth", "joystick", "velocity") for c in conns.get(role, [])
        ]
        size = imap.camera.size
        depth_float = False
        for conn, bag_t, raw in reader.messages(connections=wanted):
            role = by_id[conn.id][0]
            msg = reader.deserialize(raw, conn.msgtype)
            stamp = _stamp(msg, bag_t)
            where = getattr(topic, role)
            try:
                if role == "colour":
                    rgb = (
                        images.compressed_colour(msg)
                        if conn.msgtype == COMPRESSED
                        else images.colour_image(msg)
                    )
                    if size is not None and rgb.shape[1::-1] != size:
                        rgb = cv2.resize(rgb, size, interpolation=cv2.INTER_AREA)
                    colour.append(rgb, stamp)
                    if progress is not None:
                        progress(len(colour.t), n_colour)
                elif role == "depth":
                    d = (
                        images.compressed_depth(msg)
                        if conn.msgtype == COMPRESSED
                        else images.depth_image(msg)
                    )
                    if d.dtype == np.float32:
                        depth_float = True
                        d = _float_depth_mm(d, imap.depth.float_unit_m)
                    elif scale_mm is None:
                        raise SourceError(
                            path,
                            f"16-bit depth without a scale: set depth.scale_mm in {imap} "
                            "(millimetres per unit; ROS bags do not store it)",
                            where,
                        )
                    if depth_info is not None and info is not None:
                        d = register_depth(
                            d,
                            depth_info,
                            info,
                            imap.depth.rotation,
                            imap.depth.translation_m,
                            1.0 if depth_float else float(scale_mm),  # type: ignore[arg-type]
                        )
                    target = size or (None if info is None else (info.width, info.height))
                    if target is not None and d.shape[::-1] != tuple(target):
                        d = cv2.resize(d, tuple(target), interpolation=cv2.INTER_NEAREST)
                    depth.append(d, stamp)
                elif role == "joystick":
                    joy_t.append(stamp)
                    joy_c.append(joy_class(msg.axes, msg.buttons, imap.joy))
                else:
                    twist = (
                        msg.twist.twist if conn.msgtype == ODOMETRY else getattr(msg, "twist", msg)
                    )
                    vel_t.append(stamp)
                    vel_c.append(vel_class(float(twist.linear.x), float(twist.angular.z), imap.vel))
            except ValueError as exc:
                raise SourceError(path, str(exc), where) from None

    for role, frames in (("colour", colour), ("depth", depth)):
        if not frames.t:
            raise SourceError(path, "holds no messages", getattr(topic, role))
    colour_t, colour_frames = _sorted(colour)
    depth_t, depth_frames = _sorted(depth)
    height, width = colour_frames[0].shape[:2]
    if info is not None and (info.width, info.height) != (width, height):
        info = info.scaled(width, height)
    if depth_frames[0].shape != (height, width):
        raise SourceError(
            path,
            f"depth frames are {depth_frames[0].shape[::-1]} but colour is {(width, height)}: use "
            "the aligned depth topic, give depth.registration: extrinsics, or set camera.size",
            topic.depth,
        )
    tracks = {}
    for role, t, c in (("joystick", joy_t, joy_c), ("velocity", vel_t, vel_c)):
        if getattr(topic, role) is not None and not t:
            raise SourceError(path, "holds no messages", getattr(topic, role))
        tracks[role] = Track(np.asarray(t, np.int64), np.asarray(c, np.int64)) if t else None
    return Recording(
        source=path,
        colour_t=colour_t,
        colour=colour_frames,
        depth_t=depth_t,
        depth=depth_frames,
        depth_scale_mm=1.0 if depth_float else float(scale_mm),  # type: ignore[arg-type]
        intrinsics=info,
        joy=tracks["joystick"],
        vel=tracks["velocity"],
        topics={
            role: getattr(topic, role)
            for role in ("colour", "depth", "camera_info", "joystick", "velocity")
            if getattr(topic, role)
        },
    )


def _float_depth_mm(depth: np.ndarray, unit_m: float) -> np.ndarray:
    """32-bit depth (metres by REP 118, times ``unit_m``) as uint16 millimetres, 0 = no reading."""
    mm = depth.astype(np.float64) * (unit_m * 1000.0)
    mm[~np.isfinite(mm) | (mm <= 0)] = 0
    return np.clip(np.rint(mm), 0, 65535).astype(np.uint16)


def _sorted(frames: _Frames) -> tuple[np.ndarray, list[np.ndarray]]:
    """Frames in stamp order, a repeated stamp kept once (a re-sent message)."""
    t = np.asarray(frames.t, dtype=np.int64)
    order = np.argsort(t, kind="stable")
    keep = [int(i) for k, i in enumerate(order) if k == 0 or t[i] != t[order[k - 1]]]
    return t[keep], [frames.frames[i] for i in keep]
