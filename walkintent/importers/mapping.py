"""The import map: which topics (or files) hold what, and how labels and trials are derived.

A map is a small YAML file (``docs/import.md``); every key is typed and checked here, so a typo
is one :class:`~walkintent.importers.errors.MapError` naming the file and the dotted key before
any bag is opened. YAML is read with OmegaConf's loader, which reads ``1e-3`` as a float (PyYAML's
YAML 1.1 reads it as a string). Paths in the map are relative to the map file's folder.

Shipped maps (``walkintent/importers/maps/*.yaml``) are named without a path: ``realsense_ros``
(the RealSense ROS wrapper's topic names) and ``realsense_sdk`` (the RealSense SDK's own bags).
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass, field
from importlib.resources import files
from pathlib import Path
from typing import Any

from walkintent.data.schema import CLASSES, RADII, TURNS
from walkintent.importers.errors import MapError
from walkintent.yaml_errors import yaml_problem

#: Metadata fields of a trial, from the trials CSV or the file-name pattern.
META_FIELDS = ("trial_id", "participant", "turn", "radius", "speed_mps", "light")
REGISTRATIONS = ("aligned", "extrinsics")
CONTACT_TIME_BASES = ("trial", "bag")


@dataclass(frozen=True)
class Topics:
    colour: str | None = None
    depth: str | None = None
    camera_info: str | None = None
    depth_camera_info: str | None = None  # only for registration: extrinsics
    joystick: str | None = None
    velocity: str | None = None
    depth_units: str | None = None  # RealSense SDK: std_msgs/Float32, metres per depth unit


@dataclass(frozen=True)
class DepthMap:
    scale_mm: float | None = None  # millimetres per 16-bit depth unit; never guessed
    float_unit_m: float = 1.0  # metres per unit of a 32FC1 depth image (REP 118: metres)
    registration: str = "aligned"  # aligned: depth already in colour's pixels
    rotation: tuple[float, ...] | None = None  # depth -> colour, row-major 3x3
    translation_m: tuple[float, float, float] | None = None


@dataclass(frozen=True)
class CameraMap:
    fps: float | None = None  # nominal rate; default: the measured one, to a multiple of 15
    size: tuple[int, int] | None = None  # [width, height] to resize to (intrinsics scaled)
    crop_roi: tuple[int, int, int, int] | None = None  # after resizing; default: whole frame
    height_m: float | None = None
    pitch_deg: float | None = None
    intrinsics: tuple[float, float, float, float] | None = None  # fx, fy, cx, cy (video)


@dataclass(frozen=True)
class JoyMap:
    """JOY from a sensor_msgs/Joy: buttons first, then the turn axis, then the forward axis."""

    forward_axis: int = 1
    turn_axis: int = 0  # positive = left, as a ROS joystick's axis 0
    invert_forward: bool = False
    invert_turn: bool = False
    walk_threshold: float = 0.5
    turn_threshold: float = 0.5
    dead_zone: float = 0.1
    buttons: dict[str, int] = field(default_factory=dict)  # class name -> button index


@dataclass(frozen=True)
class VelMap:
    """VEL from the walker's velocity: |angular.z| first (positive = left), then linear.x."""

    linear_threshold: float = 0.05  # m/s
    angular_threshold: float = 0.15  # rad/s


@dataclass(frozen=True)
class SyncMap:
    max_offset_s: float | None = None  # depth-to-colour match; default half a period
    drop_factor: float = 1.5  # a gap longer than this many periods is a drop


@dataclass(frozen=True)
class TrialsMap:
    csv: Path | None = None  # one row per trial: source, metadata, optional start_s/end_s
    pattern: str | None = None  # regex on the source's file name with named groups
    defaults: dict[str, Any] = field(default_factory=dict)


@dataclass(frozen=True)
class ContactsMap:
    pattern: str  # file name with {stem} (the source's name without suffix) or {trial_id}
    time_base: str = "trial"  # trial: s after the trial's first frame; bag: the bag's clock


@dataclass(frozen=True)
class VideoMap:
    """``import video``: files beside each RGB video, by name pattern."""

    depth: str = "{stem}_depth.npz"  # .npy/.npz array [T, H, W] or a video
    timestamps: str | None = None  # optional CSV/NPY of per-frame times (s); else video fps


@dataclass(frozen=True)
class ImportMap:
    path: Path
    topics: Topics = Topics()
    depth: DepthMap = DepthMap()
    camera: CameraMap = CameraMap()
    joy: JoyMap = JoyMap()
    vel: VelMap = VelMap()
    sync: SyncMap = SyncMap()
    trials: TrialsMap = TrialsMap()
    contacts: ContactsMap | None = None
    participants: Path | None = None
    video: VideoMap = VideoMap()
    labels_file: str | None = None  # time_s, joy, vel per source; instead of the topics
    name: str = "imported"
    #: the map as the user named it, for errors: the path as given on the command line, or
    #: "the shipped map realsense_ros" (whose ``path`` is only the base of relative paths)
    label: str = ""

    def __str__(self) -> str:
        return self.label or str(self.path)

    def resolve(self, relative: str) -> Path:
        """A path written in the map, relative to the map file's folder."""
        path = Path(relative).expanduser()
        return path if path.is_absolute() else self.path.parent / path


SECTIONS = {
    "name",
    "topics",
    "depth",
    "camera",
    "labels",
    "sync",
    "trials",
    "contacts",
    "participants",
    "video",
}


# --------------------------------------------------------------------------- checking


class _Reader:
    """Typed access to one section, every error naming ``section.key``."""

    def __init__(self, path: str | Path, data: Any, prefix: str, allowed: set[str]) -> None:
        self.path, self.prefix = path, prefix
        if data is None:
            data = {}
        if not isinstance(data, dict):
            raise MapError(path, prefix, f"must be a mapping, not {data!r}")
        unknown = sorted(set(data) - allowed)
        if unknown:
            raise MapError(
                path,
                self.key(str(unknown[0])),
                f"unknown key (known: {', '.join(sorted(allowed))})",
            )
        self.data = data

    def key(self, name: str) -> str:
        return f"{self.prefix}.{name}" if self.prefix else name

    def fail(self, name: str, problem: str) -> MapError:
        return MapError(self.path, self.key(name), problem)

    def text(self, name: str, default: str | None = None) -> str | None:
        value = self.data.get(name, default)
        if value is None:
            return None
        if not isinstance(value, str) or not value.strip():
            raise self.fail(name, f"must be a non-empty string, not {value!r}")
        return value

    def number(
        self,
        name: str,
        default: float | None = None,
        *,
        positive: bool = False,
        minimum: float | None = None,
        maximum: float | None = None,
    ) -> float | None:
        value = self.data.get(name, default)
        if value is None:
            return None
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise self.fail(name, f"must be a number, not {value!r}")
        value = float(value)
        if not math.isfinite(value):
            raise self.fail(name, f"must be finite, not {value!r}")
        if positive and value <= 0:
            raise self.fail(name, f"must be positive, got {value:g}")
        if minimum is not None and value < minimum:
            raise self.fail(name, f"must be at least {minimum:g}, got {value:g}")
        if maximum is not None and value > maximum:
            raise self.fail(name, f"must be at most {maximum:g}, got {value:g}")
        return value

    def integer(self, name: str, default: int | None = None, minimum: int = 0) -> int | None:
        value = self.data.get(name, default)
        if value is None:
            return None
        if isinstance(value, bool) or not isinstance(value, int) or value < minimum:
            raise self.fail(name, f"must be an integer >= {minimum}, not {value!r}")
        return value

    def flag(self, name: str, default: bool) -> bool:
        value = self.data.get(name, default)
        if not isinstance(value, bool):
            raise self.fail(name, f"must be true or false, not {value!r}")
        return value

    def choice(self, name: str, allowed: tuple[str, ...], default: str) -> str:
        value = self.data.get(name, default)
        if value not in allowed:
            raise self.fail(name, f"must be one of {', '.join(allowed)}, not {value!r}")
        return value

    def numbers(self, name: str, count: int, *, integer: bool = False) -> tuple | None:
        value = self.data.get(name)
        if value is None:
            return None
        kind = "integers" if integer else "numbers"
        if not isinstance(value, list) or len(value) != count:
            raise self.fail(name, f"must be a list of {count} {kind}, not {value!r}")
        for v in value:
            bad = isinstance(v, bool) or not isinstance(v, int if integer else (int, float))
            if bad or not math.isfinite(float(v)):
                raise self.fail(name, f"must be a list of {count} finite {kind}, not {value!r}")
        return tuple(int(v) if integer else float(v) for v in value)

    def section(self, name: str, allowed: set[str]) -> _Reader:
        return _Reader(self.path, self.data.get(name), self.key(name), allowed)


def _fields(cls: type) -> set[str]:
    return set(cls.__dataclass_fields__)


def _topics(r: _Reader) -> Topics:
    return Topics(**{name: r.text(name) for name in _fields(Topics)})


def _depth(r: _Reader) -> DepthMap:
    registration = r.choice("registration", REGISTRATIONS, "aligned")
    rotation = r.numbers("rotation", 9)
    translation = r.numbers("translation_m", 3)
    if registration == "extrinsics" and (rotation is None or translation is None):
        raise r.fail("registration", "extrinsics needs depth.rotation (9) and translation_m (3)")
    return DepthMap(
        scale_mm=r.number("scale_mm", positive=True),
        float_unit_m=r.number("float_unit_m", 1.0, positive=True),  # type: ignore[arg-type]
        registration=registration,
        rotation=rotation,
        translation_m=translation,  # type: ignore[arg-type]
    )


def _camera(r: _Reader) -> CameraMap:
    fps = r.number("fps", positive=True)
    if fps is not None and abs(fps / 15 - round(fps / 15)) > 1e-6:
        raise r.fail("fps", f"must be a multiple of 15 (the models see 15 Hz frames), got {fps:g}")
    size = r.numbers("size", 2, integer=True)
    if size is not None and min(size) < 8:
        raise r.fail("size", f"width and height must be at least 8, got {list(size)}")
    roi = r.numbers("crop_roi", 4, integer=True)
    if roi is not None and (roi[2] <= 0 or roi[3] <= 0 or min(roi) < 0):
        raise r.fail("crop_roi", f"must be [x, y, width, height] inside the frame, got {list(roi)}")
    return CameraMap(
        fps=fps,
        size=size,  # type: ignore[arg-type]
        crop_roi=roi,  # type: ignore[arg-type]
        height_m=r.number("height_m", positive=True),
        pitch_deg=r.number("pitch_deg", minimum=-90, maximum=90),
        intrinsics=r.numbers("intrinsics", 4),  # type: ignore[arg-type]
    )


def _joy(r: _Reader) -> JoyMap:
    buttons = r.section("buttons", set(CLASSES))
    pressed = {name: buttons.integer(name) for name in CLASSES}
    return JoyMap(
        forward_axis=r.integer("forward_axis", 1),  # type: ignore[arg-type]
        turn_axis=r.integer("turn_axis", 0),  # type: ignore[arg-type]
        invert_forward=r.flag("invert_forward", False),
        invert_turn=r.flag("invert_turn", False),
        walk_threshold=r.number("walk_threshold", 0.5, positive=True, maximum=1),  # type: ignore[arg-type]
        turn_threshold=r.number("turn_threshold", 0.5, positive=True, maximum=1),  # type: ignore[arg-type]
        dead_zone=r.number("dead_zone", 0.1, minimum=0, maximum=0.99),  # type: ignore[arg-type]
        buttons={name: index for name, index in pressed.items() if index is not None},
    )


def _vel(r: _Reader) -> VelMap:
    return VelMap(
        linear_threshold=r.number("linear_threshold", 0.05, positive=True),  # type: ignore[arg-type]
        angular_threshold=r.number("angular_threshold", 0.15, positive=True),  # type: ignore[arg-type]
    )


def _trials(r: _Reader, imap_path: Path) -> TrialsMap:
    pattern = r.text("pattern")
    if pattern is not None:
        try:
            compiled = re.compile(pattern)
        except re.error as exc:
            raise r.fail("pattern", f"is not a valid regular expression ({exc})") from None
        unknown = sorted(set(compiled.groupindex) - set(META_FIELDS))
        if unknown:
            raise r.fail(
                "pattern", f"unknown group {unknown[0]!r} (known: {', '.join(META_FIELDS)})"
            )
    csv = r.text("csv")
    defaults = r.section("defaults", set(META_FIELDS) - {"trial_id"})
    values: dict[str, Any] = {}
    if defaults.integer("participant", minimum=1) is not None:
        values["participant"] = defaults.integer("participant", minimum=1)
    for name, allowed in (("turn", TURNS), ("radius", RADII)):
        if name in defaults.data:
            values[name] = defaults.choice(name, allowed, "")
    if "speed_mps" in defaults.data:
        values["speed_mps"] = defaults.number("speed_mps", positive=True)
    if "light" in defaults.data:
        values["light"] = str(defaults.data["light"] or "")
    base = imap_path.parent
    return TrialsMap(
        csv=None if csv is None else (Path(csv) if Path(csv).is_absolute() else base / csv),
        pattern=pattern,
        defaults=values,
    )


def parse_map(data: Any, path: Path, label: str | None = None) -> ImportMap:
    """Check a map's parsed YAML and build the typed :class:`ImportMap` (``label``: how errors
    name the map; default its path)."""
    label = str(path) if label is None else label
    top = _Reader(label, data, "", SECTIONS)
    labels = top.section("labels", {"joy", "vel", "file"})
    contacts = None
    if top.data.get("contacts") is not None:
        c = top.section("contacts", _fields(ContactsMap))
        pattern = c.text("pattern")
        if pattern is None:
            raise c.fail("pattern", "is required (e.g. '{stem}_contacts.csv')")
        contacts = ContactsMap(pattern, c.choice("time_base", CONTACT_TIME_BASES, "trial"))
    video = top.section("video", _fields(VideoMap))
    sync = top.section("sync", _fields(SyncMap))
    participants = top.text("participants")
    imap = ImportMap(
        path=path,
        label=label,
        name=top.text("name", "imported") or "imported",
        labels_file=labels.text("file"),
        topics=_topics(top.section("topics", _fields(Topics))),
        depth=_depth(top.section("depth", _fields(DepthMap))),
        camera=_camera(top.section("camera", _fields(CameraMap))),
        joy=_joy(labels.section("joy", _fields(JoyMap))),
        vel=_vel(labels.section("vel", _fields(VelMap))),
        sync=SyncMap(
            max_offset_s=sync.number("max_offset_s", positive=True),
            drop_factor=sync.number("drop_factor", 1.5, minimum=1.01),  # type: ignore[arg-type]
        ),
        trials=_trials(top.section("trials", _fields(TrialsMap)), path),
        contacts=contacts,
        participants=None if participants is None else Path(participants),
        video=VideoMap(
            depth=video.text("depth", VideoMap.depth),  # type: ignore[arg-type]
            timestamps=video.text("timestamps"),
        ),
    )
    if imap.participants is not None:
        imap = _replace(imap, participants=imap.resolve(str(imap.participants)))
    return imap


def _replace(imap: ImportMap, **changes: Any) -> ImportMap:
    from dataclasses import replace

    return replace(imap, **changes)


def shipped_maps() -> list[str]:
    """Names of the maps shipped in the package (``realsense_ros``, ...)."""
    folder = files("walkintent.importers") / "maps"
    return sorted(e.name[:-5] for e in folder.iterdir() if e.name.endswith(".yaml"))


def load_map(name: str | Path) -> ImportMap:
    """Read and check a map file (a ``.yaml`` path, or a shipped map's name)."""
    from omegaconf import DictConfig, OmegaConf
    from omegaconf.errors import OmegaConfBaseException
    from yaml import YAMLError

    path = Path(name)
    label = str(name)  # errors name the map as the user gave it
    if path.suffix in (".yaml", ".yml"):
        if not path.is_file():
            raise MapError(label, "", "map file does not exist")
        try:
            text = path.read_text(encoding="utf-8-sig")
        except (OSError, UnicodeDecodeError) as exc:
            raise MapError(label, "", f"cannot be read ({exc})") from None
    else:
        if str(name) not in shipped_maps():
            raise MapError(
                label, "", f"no such map file or shipped map (shipped: {', '.join(shipped_maps())})"
            )
        resource = files("walkintent.importers") / "maps" / f"{name}.yaml"
        text = resource.read_text(encoding="utf-8")
        path = Path.cwd() / f"{name}.yaml"  # relative paths of a shipped map: the working dir
        label = f"the shipped map {name}"
    try:
        node = OmegaConf.create(text) if text.strip() else OmegaConf.create({})
    except (YAMLError, OmegaConfBaseException) as exc:
        raise MapError(label, "", f"not valid YAML: {yaml_problem(exc)}") from None
    if not isinstance(node, DictConfig):
        raise MapError(label, "", "must hold a mapping at the top level")
    return parse_map(OmegaConf.to_container(node), path, label)
