"""Read and validate datasets in the trial recording format (``docs/data-format.md``).

``open_dataset`` checks every trial's metadata and labels up front, because a lab would rather
hear about trial 213's typo before a two-hour preparation than during it. Frames are read only
when asked for, and are checked then (size, type, frame count, decodability);
:func:`walkintent.data.check.check_dataset` reads all of them and reports every problem.

Every error is a :class:`RecordingFormatError` naming the file at fault.  Text files are UTF-8
(a byte-order mark, as Excel writes, is accepted); numbers must be finite and in range.

Version 1.0 reads exactly as it always has; version 1.1 adds optional per-frame timestamps
(``rgb_timestamps.csv`` / ``depth_timestamps.csv``), lens distortion and the depth-to-colour
registration statement, each checked here (``docs/data-format.md``, "Version 1.1").
"""

from __future__ import annotations

import codecs
import csv
import hashlib
import io
import json
import math
from collections.abc import Sequence
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np

from walkintent.data import frames as frame_io
from walkintent.data.schema import (
    CLASS_INDEX,
    CLASSES,
    CONTACT_EVENTS,
    DISTORTION_MODELS,
    FEET,
    FORMAT_VERSION,
    FORMAT_VERSION_1_1,
    RADII,
    READABLE_VERSIONS,
    TRANSITIONS,
    TURNS,
    CameraInfo,
    Circuit,
    DatasetInfo,
    Distortion,
    FootContact,
    Participant,
    TrialMeta,
)
from walkintent.data.sequences import nearest_frames
from walkintent.errors import RecordingFormatError

#: The dataset-level files, beside ``trials/``.
DATASET_FILES = ("dataset.json", "participants.csv")
#: The camera rate must be a multiple of this (the models see 15 Hz frames: 15, 30, 60 fps …).
BASE_RATE_HZ = 15.0


# --------------------------------------------------------------------------- text files


def read_text(path: Path) -> str:
    """A UTF-8 text file's content (a leading byte-order mark dropped)."""
    if not path.is_file():
        raise RecordingFormatError(path, "file is missing")
    try:
        raw = path.read_bytes()
    except OSError as exc:
        raise RecordingFormatError(path, f"cannot be read ({exc.strerror or exc})") from None
    if raw.startswith(codecs.BOM_UTF8):
        raw = raw[len(codecs.BOM_UTF8) :]
    try:
        return raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        line = raw[: exc.start].count(b"\n") + 1
        raise RecordingFormatError(
            path,
            f"line {line}: byte 0x{raw[exc.start]:02x} is not UTF-8 text (save the file as UTF-8)",
        ) from None


def _no_constant(name: str) -> Any:
    raise ValueError(f"{name} is not a number (write a finite number, or leave the key out)")


def _read_json(path: Path) -> dict[str, Any]:
    text = read_text(path)
    try:
        data = json.loads(text, parse_constant=_no_constant)
    except json.JSONDecodeError as exc:
        raise RecordingFormatError(path, f"is not valid JSON ({exc})") from None
    except ValueError as exc:
        raise RecordingFormatError(path, f"is not valid JSON: {exc}") from None
    if not isinstance(data, dict):
        raise RecordingFormatError(path, "must hold a JSON object")
    return data


def _require(data: dict[str, Any], key: str, path: Path, kind: type | tuple[type, ...]) -> Any:
    if key not in data:
        raise RecordingFormatError(path, f"missing key '{key}'")
    value = data[key]
    if isinstance(value, bool) and bool not in (kind if isinstance(kind, tuple) else (kind,)):
        raise RecordingFormatError(path, f"'{key}' must be a number, not {value!r}")
    if not isinstance(value, kind):
        raise RecordingFormatError(path, f"'{key}' has the wrong type ({value!r})")
    return value


def _number(
    data: dict[str, Any],
    key: str,
    path: Path,
    *,
    positive: bool = False,
    minimum: float | None = None,
    maximum: float | None = None,
    required: bool = True,
    default: float | None = None,
    label: str | None = None,
) -> float | None:
    """``data[key]`` as a finite float, checked against the bounds (None/default when absent)."""
    label = label or key
    if key not in data or (not required and data[key] is None):
        if required:
            raise RecordingFormatError(path, f"missing key '{label}'")
        return default
    value = data[key]
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise RecordingFormatError(path, f"'{label}' must be a number, not {value!r}")
    value = float(value)
    if not math.isfinite(value):
        raise RecordingFormatError(path, f"'{label}' must be a finite number, not {value!r}")
    if positive and value <= 0:
        raise RecordingFormatError(path, f"'{label}' must be positive, got {value:g}")
    if minimum is not None and value < minimum:
        raise RecordingFormatError(path, f"'{label}' must be at least {minimum:g}, got {value:g}")
    if maximum is not None and value > maximum:
        raise RecordingFormatError(path, f"'{label}' must be at most {maximum:g}, got {value:g}")
    return value


def _choice(value: Any, allowed: Sequence[str], what: str, path: Path) -> str:
    if value not in allowed:
        raise RecordingFormatError(
            path, f"unknown {what} {value!r} (expected one of {list(allowed)})"
        )
    return value


def _float_cell(text: str, path: Path, line: int, column: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise RecordingFormatError(
            path, f"line {line}: '{column}' is not a number: {text!r}"
        ) from None
    if not math.isfinite(value):
        raise RecordingFormatError(path, f"line {line}: '{column}' must be finite, got {text!r}")
    return value


def _optional_float(text: str, path: Path, line: int, column: str) -> float | None:
    if text.strip() == "":
        return None
    value = _float_cell(text, path, line, column)
    if value <= 0:
        raise RecordingFormatError(path, f"line {line}: '{column}' must be positive, got {text!r}")
    return value


def _read_csv_rows(path: Path, columns: Sequence[str]) -> list[tuple[int, dict[str, str]]]:
    """``(line number, row)`` of each data row, every row holding each of ``columns``."""
    text = read_text(path)
    reader = csv.DictReader(io.StringIO(text, newline=""))
    try:
        header = reader.fieldnames or []
        missing = [c for c in columns if c not in header]
        if missing:
            raise RecordingFormatError(path, f"missing column(s) {missing} (header: {header})")
        rows: list[tuple[int, dict[str, str]]] = []
        for row in reader:
            extra = row.pop(None, None)  # type: ignore[call-overload]
            given = len(header) + len(extra) if extra else sum(v is not None for v in row.values())
            if given != len(header):
                raise RecordingFormatError(
                    path,
                    f"line {reader.line_num}: {given} fields, but the header has {len(header)}",
                )
            rows.append((reader.line_num, row))
    except csv.Error as exc:
        raise RecordingFormatError(path, f"line {reader.line_num}: not valid CSV ({exc})") from None
    return rows


# --------------------------------------------------------------------------- dataset level


def _read_distortion(cam: dict[str, Any], path: Path) -> Distortion | None:
    value = cam.get("distortion")
    if value is None:
        return None
    if not isinstance(value, dict) or set(value) != {"model", "coefficients"}:
        raise RecordingFormatError(
            path, '\'camera.distortion\' must be {"model": …, "coefficients": [...]}'
        )
    model = _choice(value["model"], list(DISTORTION_MODELS), "distortion model", path)
    coefficients = value["coefficients"]
    want = DISTORTION_MODELS[model]
    if not isinstance(coefficients, list) or len(coefficients) != want:
        raise RecordingFormatError(
            path, f"distortion model {model!r} takes {want} coefficients, got {coefficients!r}"
        )
    numbers = {f"camera.distortion.coefficients[{i}]": c for i, c in enumerate(coefficients)}
    return Distortion(
        model=model, coefficients=tuple(_coefficient(numbers, k, path) for k in numbers)
    )


def _coefficient(numbers: dict[str, Any], key: str, path: Path) -> float:
    value = _number(numbers, key, path)
    assert value is not None  # required
    return value


def _read_extrinsics(cam: dict[str, Any], path: Path) -> tuple[tuple[float, ...], ...] | None:
    value = cam.get("depth_to_colour")
    if value is None:
        return None
    ok = isinstance(value, list) and len(value) == 4
    ok = ok and all(isinstance(row, list) and len(row) == 4 for row in value)
    ok = ok and all(
        isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)
        for row in value
        for v in row
    )
    if not ok:
        raise RecordingFormatError(
            path, f"'camera.depth_to_colour' must be a 4x4 list of finite numbers: {value!r}"
        )
    if [float(v) for v in value[3]] != [0.0, 0.0, 0.0, 1.0]:
        raise RecordingFormatError(
            path, f"'camera.depth_to_colour' last row must be [0, 0, 0, 1], got {value[3]}"
        )
    return tuple(tuple(float(v) for v in row) for row in value)


#: ``camera`` keys that need format 1.1.
CAMERA_KEYS_1_1 = ("distortion", "depth_registered", "depth_to_colour")


def _read_camera(
    cam: dict[str, Any], path: Path, version: int | str = FORMAT_VERSION
) -> CameraInfo:
    used = [k for k in CAMERA_KEYS_1_1 if k in cam]
    if used and version != FORMAT_VERSION_1_1:
        raise RecordingFormatError(
            path, f'camera.{used[0]} needs "format_version": "1.1" (this file says {version!r})'
        )
    registered = cam.get("depth_registered", True)
    if not isinstance(registered, bool):
        raise RecordingFormatError(
            path, f"'camera.depth_registered' must be true or false, not {registered!r}"
        )

    def number(key: str, **bounds: Any) -> Any:
        return _number(cam, key, path, label=f"camera.{key}", **bounds)

    fps = number("fps", positive=True)
    width = _require(cam, "width", path, int)
    height = _require(cam, "height", path, int)
    if width <= 0 or height <= 0:
        raise RecordingFormatError(
            path, f"camera width and height must be positive, got {width}x{height}"
        )
    steps = fps / BASE_RATE_HZ
    if abs(steps - round(steps)) > 1e-6 * steps or round(steps) < 1:
        raise RecordingFormatError(
            path,
            f"camera rate {fps:g} fps is not a multiple of {BASE_RATE_HZ:g} Hz (the models see "
            f"{BASE_RATE_HZ:g} Hz frames: record at 15, 30, 60 … fps)",
        )
    return CameraInfo(
        fps=fps,
        width=width,
        height=height,
        fx=number("fx", positive=True),
        fy=number("fy", positive=True),
        cx=number("cx", minimum=0.0, maximum=float(width)),
        cy=number("cy", minimum=0.0, maximum=float(height)),
        depth_scale_mm=number("depth_scale_mm", positive=True, required=False, default=1.0),
        height_m=number("height_m", positive=True, required=False),
        pitch_deg=number("pitch_deg", minimum=-90.0, maximum=90.0, required=False),
        distortion=_read_distortion(cam, path),
        depth_registered=registered,
        depth_to_colour=_read_extrinsics(cam, path),
    )


def _read_version(data: dict[str, Any], path: Path) -> int | str:
    """``format_version``: 1 for version 1.0 (written ``1`` or ``"1.0"``), else ``"1.1"``."""
    if "format_version" not in data:
        raise RecordingFormatError(path, "missing key 'format_version'")
    version = data["format_version"]
    if isinstance(version, bool) or version not in READABLE_VERSIONS:
        raise RecordingFormatError(
            path,
            f"format_version {version} is not supported (this walkintent reads "
            f'{FORMAT_VERSION} and "{FORMAT_VERSION_1_1}")',
        )
    return FORMAT_VERSION_1_1 if version == FORMAT_VERSION_1_1 else FORMAT_VERSION


def read_dataset_info(root: Path) -> DatasetInfo:
    """Parse ``dataset.json`` and ``participants.csv`` of the dataset at ``root``."""
    path = root / "dataset.json"
    data = _read_json(path)
    version = _read_version(data, path)
    labels = _require(data, "labels", path, list)
    if tuple(labels) != CLASSES:
        raise RecordingFormatError(path, f"'labels' must be exactly {list(CLASSES)}, got {labels}")
    camera = _read_camera(_require(data, "camera", path, dict), path, version)
    roi = _require(data, "crop_roi", path, list)
    if len(roi) != 4 or not all(isinstance(v, int) and not isinstance(v, bool) for v in roi):
        raise RecordingFormatError(
            path, f"'crop_roi' must be [x, y, width, height] integers: {roi}"
        )
    x, y, w, h = roi
    if w <= 0 or h <= 0 or x < 0 or y < 0 or x + w > camera.width or y + h > camera.height:
        raise RecordingFormatError(
            path, f"'crop_roi' {roi} does not fit in the {camera.width}x{camera.height} frame"
        )
    name = data.get("name", root.name)
    if not isinstance(name, str):
        raise RecordingFormatError(path, f"'name' must be a string, not {name!r}")
    synthetic = data.get("synthetic", False)
    if not isinstance(synthetic, bool):
        raise RecordingFormatError(path, f"'synthetic' must be true or false, not {synthetic!r}")
    return DatasetInfo(
        name=name,
        camera=camera,
        crop_roi=(x, y, w, h),
        participants=read_participants(root / "participants.csv"),
        synthetic=synthetic,
        format_version=version,
    )


def read_participants(path: Path) -> tuple[Participant, ...]:
    rows = _read_csv_rows(path, ["id", "sex", "age", "mass_kg", "height_cm"])
    participants: list[Participant] = []
    seen: set[int] = set()
    for line, row in rows:
        try:
            pid = int(row["id"])
        except ValueError:
            raise RecordingFormatError(
                path, f"line {line}: id {row['id']!r} is not an integer"
            ) from None
        if pid <= 0 or pid in seen:
            raise RecordingFormatError(
                path, f"line {line}: id {pid} is not positive or is repeated"
            )
        seen.add(pid)
        sex = row["sex"].strip() or None
        if sex not in (None, "M", "F"):
            raise RecordingFormatError(path, f"line {line}: sex must be M, F or empty, got {sex!r}")
        participants.append(
            Participant(
                id=pid,
                sex=sex,
                age=_optional_float(row["age"], path, line, "age"),
                mass_kg=_optional_float(row["mass_kg"], path, line, "mass_kg"),
                height_cm=_optional_float(row["height_cm"], path, line, "height_cm"),
            )
        )
    if not participants:
        raise RecordingFormatError(path, "lists no participants")
    return tuple(participants)


# --------------------------------------------------------------------------- trial level


def _frame_index(value: Any, what: str, n_frames: int, path: Path) -> int:
    if isinstance(value, bool) or not isinstance(value, int):
        raise RecordingFormatError(path, f"{what} must be an integer frame number, not {value!r}")
    if not 0 <= value < n_frames:
        raise RecordingFormatError(
            path, f"{what} {value} is outside the trial's frames 0..{n_frames - 1}"
        )
    return value


def _file_name(data: dict[str, Any], key: str, path: Path) -> str | None:
    """``data[key]``: the name of a file of the trial folder, or None when absent."""
    name = data.get(key)
    if name is None:
        return None
    if not isinstance(name, str) or not name or "/" in name or "\\" in name or name[0] == ".":
        raise RecordingFormatError(path, f"'{key}' must be a file or folder name, not {name!r}")
    return name


def read_trial_meta(folder: Path, participant_ids: set[int]) -> tuple[TrialMeta, dict[str, Any]]:
    """``trial.json`` of a trial folder, checked, and its raw content."""
    path = folder / "trial.json"
    data = _require_trial_json(path)
    trial_id = _require(data, "trial_id", path, str)
    if not trial_id.strip():
        raise RecordingFormatError(path, "'trial_id' must not be empty")
    circuit = _require(data, "circuit", path, dict)
    n_frames = _require(data, "n_frames", path, int)
    if n_frames <= 0:
        raise RecordingFormatError(path, f"n_frames must be positive, got {n_frames}")
    participant = _require(data, "participant", path, int)
    if participant not in participant_ids:
        raise RecordingFormatError(path, f"participant {participant} is not in participants.csv")
    sync_frame = _frame_index(data.get("sync_frame", 0), "sync_frame", n_frames, path)
    onsets = data.get("true_onsets")
    if onsets is not None:
        if not isinstance(onsets, dict) or not all(k in TRANSITIONS for k in onsets):
            raise RecordingFormatError(
                path, f"'true_onsets' must map {list(TRANSITIONS)} to frame numbers: {onsets!r}"
            )
        for key, value in onsets.items():
            _frame_index(value, f"true_onsets.{key}", n_frames, path)
    light = data.get("light", "")
    if not isinstance(light, str):
        raise RecordingFormatError(path, f"'light' must be a string, not {light!r}")
    meta = TrialMeta(
        trial_id=trial_id,
        participant=participant,
        circuit=Circuit(
            turn=_choice(circuit.get("turn"), TURNS, "turn", path),
            radius=_choice(circuit.get("radius"), RADII, "radius", path),
        ),
        speed_mps=_number(data, "speed_mps", path, positive=True),  # type: ignore[arg-type]
        light=light,
        n_frames=n_frames,
        sync_frame=sync_frame,
        true_onsets=None if onsets is None else dict(onsets),
    )
    for key in ("rgb", "depth", "contacts", "silhouette", *TIMESTAMP_KEYS):
        _file_name(data, key, path)
    version = data.get("format_version")
    if version is not None and version != FORMAT_VERSION_1_1:
        raise RecordingFormatError(
            path, f'format_version {version!r} is not supported in trial.json (only "1.1")'
        )
    used = [k for k in TIMESTAMP_KEYS if k in data]
    if used and version != FORMAT_VERSION_1_1:
        raise RecordingFormatError(path, f'\'{used[0]}\' needs "format_version": "1.1"')
    if "depth_timestamps" in data and "rgb_timestamps" not in data:
        raise RecordingFormatError(path, "'depth_timestamps' needs 'rgb_timestamps'")
    return meta, data


def _require_trial_json(path: Path) -> dict[str, Any]:
    if not path.parent.is_dir():
        raise RecordingFormatError(path.parent, "trial folder is missing")
    return _read_json(path)


#: ``trial.json`` keys naming the per-frame timestamp files (format 1.1).
TIMESTAMP_KEYS = ("rgb_timestamps", "depth_timestamps")


def read_timestamps(path: Path, n_frames: int | None = None) -> np.ndarray:
    """float64 ``time_s`` of a timestamps CSV (``frame,time_s``): one row per frame, numbered
    0, 1, … without gaps, finite and strictly increasing; ``n_frames`` rows when given."""
    rows = _read_csv_rows(path, ["frame", "time_s"])
    if n_frames is not None and len(rows) != n_frames:
        raise RecordingFormatError(
            path, f"has {len(rows)} timestamps but trial.json says n_frames = {n_frames}"
        )
    if not rows:
        raise RecordingFormatError(path, "holds no timestamps")
    times = np.empty(len(rows), dtype=np.float64)
    for i, (line, row) in enumerate(rows):
        if row["frame"].strip() != str(i):
            raise RecordingFormatError(
                path, f"line {line}: expected frame {i}, got {row['frame']!r}"
            )
        times[i] = _float_cell(row["time_s"], path, line, "time_s")
        if i and times[i] <= times[i - 1]:
            raise RecordingFormatError(
                path,
                f"line {line}: time_s {times[i]!r} is not after the previous frame's "
                f"{times[i - 1]!r} (timestamps must be strictly increasing)",
            )
    return times


def read_labels(path: Path, n_frames: int) -> tuple[np.ndarray, np.ndarray]:
    """JOY and VEL class indices of ``labels.csv``, one per camera frame."""
    rows = _read_csv_rows(path, ["frame", "joy", "vel"])
    if len(rows) != n_frames:
        raise RecordingFormatError(
            path, f"has {len(rows)} label rows but trial.json says n_frames = {n_frames}"
        )
    joy = np.empty(n_frames, dtype=np.int64)
    vel = np.empty(n_frames, dtype=np.int64)
    for i, (line, row) in enumerate(rows):
        if row["frame"].strip() != str(i):
            raise RecordingFormatError(
                path, f"line {line}: expected frame {i}, got {row['frame']!r}"
            )
        for column, out in (("joy", joy), ("vel", vel)):
            name = (row[column] or "").strip()
            if name not in CLASS_INDEX:
                raise RecordingFormatError(
                    path,
                    f"line {line}: unknown {column} label {name!r} "
                    f"(expected one of {list(CLASSES)})",
                )
            out[i] = CLASS_INDEX[name]
    return joy, vel


def read_contacts(
    path: Path, meta: TrialMeta, fps: float, rgb_timestamps: np.ndarray | None = None
) -> list[FootContact]:
    """Foot contacts of ``contacts.csv``, each inside the trial: camera frame ``sync_frame +
    round(time_s × fps)`` (version 1.0), or with ``rgb_timestamps`` within half a camera frame
    of the first to the last colour frame's time."""
    rows = _read_csv_rows(path, ["time_s", "foot", "event"])
    contacts: list[FootContact] = []
    last = -math.inf
    for line, row in rows:
        t = _float_cell(row["time_s"], path, line, "time_s")
        if t < last:
            raise RecordingFormatError(path, f"line {line}: contacts are not in time order")
        last = t
        if rgb_timestamps is not None:
            half = 0.5 / fps
            lo, hi = float(rgb_timestamps[0]), float(rgb_timestamps[-1])
            if not lo - half <= t <= hi + half:
                raise RecordingFormatError(
                    path,
                    f"line {line}: time_s {t:g} is outside the trial's colour frames "
                    f"({lo:g} … {hi:g} s in rgb_timestamps)",
                )
        else:
            frame = meta.sync_frame + round(t * fps)
            if not 0 <= frame < meta.n_frames:
                raise RecordingFormatError(
                    path,
                    f"line {line}: time_s {t:g} is camera frame {frame} (sync_frame "
                    f"{meta.sync_frame} + time_s × {fps:g} fps), outside the trial's frames "
                    f"0..{meta.n_frames - 1}",
                )
        foot = _choice(row["foot"].strip(), FEET, f"foot (line {line})", path)
        event = _choice(row["event"].strip(), CONTACT_EVENTS, f"event (line {line})", path)
        contacts.append(FootContact(time_s=t, foot=foot, event=event))
    return contacts


def timestamps_path(folder: Path, data: dict[str, Any], key: str) -> Path | None:
    """The trial's ``rgb_timestamps`` / ``depth_timestamps`` file named in ``trial.json``."""
    name = _file_name(data, key, folder / "trial.json")
    return None if name is None else folder / name


def contacts_path(folder: Path, data: dict[str, Any]) -> Path | None:
    """The trial's contacts file (``trial.json``'s ``contacts``, else ``contacts.csv`` if it
    exists), or None."""
    name = _file_name(data, "contacts", folder / "trial.json")
    if name is None and not (folder / "contacts.csv").is_file():
        return None
    return folder / (name or "contacts.csv")


def silhouette_path(folder: Path, data: dict[str, Any]) -> Path | None:
    """The trial's silhouette archive (checked to exist), or None when it has none."""
    name = _file_name(data, "silhouette", folder / "trial.json")
    if name is None:
        return None
    source = folder / name
    if not source.is_file():
        raise RecordingFormatError(source, "silhouette file is missing")
    return source


@dataclass
class TrialRecording:
    """One trial on disk: metadata and labels in memory, frames read on demand."""

    path: Path
    meta: TrialMeta
    camera: CameraInfo
    joy: np.ndarray
    vel: np.ndarray
    contacts: list[FootContact] | None
    rgb_source: Path
    depth_source: Path
    silhouette_source: Path | None
    #: :func:`dataset_digest` of the dataset the trial belongs to (part of :meth:`fingerprint`).
    dataset_digest: str = ""
    #: float64 ``[n_frames]``: each colour frame's time, s since the sync pulse (format 1.1).
    rgb_timestamps: np.ndarray | None = None
    #: float64 ``[n_depth_frames]``: each depth frame's time, same clock (format 1.1).
    depth_timestamps: np.ndarray | None = None
    #: The timestamp files read (hashed by :meth:`fingerprint`).
    timestamp_files: tuple[Path, ...] = ()

    @property
    def fps(self) -> float:
        return self.camera.fps

    @property
    def trial_id(self) -> str:
        return self.meta.trial_id

    @property
    def n_depth_frames(self) -> int:
        """Frames of the depth stream: one per depth timestamp, else one per colour frame."""
        if self.depth_timestamps is None:
            return self.meta.n_frames
        return len(self.depth_timestamps)

    def frame_times(self, frames: Sequence[int] | np.ndarray) -> np.ndarray:
        """Seconds from the trial's first colour frame to each colour frame of ``frames``:
        ``rgb_timestamps[f] - rgb_timestamps[0]`` with timestamps, else ``f / fps``."""
        idx = np.asarray(frames, dtype=np.int64)
        if self.rgb_timestamps is None:
            return idx / self.fps
        return self.rgb_timestamps[idx] - self.rgb_timestamps[0]

    def depth_frames_of(self, frames: Sequence[int] | np.ndarray) -> np.ndarray:
        """The depth frame belonging to each colour frame of ``frames``: the same index, or with
        ``depth_timestamps`` the depth frame nearest the colour frame's time."""
        idx = np.asarray(frames, dtype=np.int64)
        if self.depth_timestamps is None or self.rgb_timestamps is None:
            return idx
        return nearest_frames(self.depth_timestamps, self.rgb_timestamps[idx])

    @property
    def dataset_file(self) -> Path:
        """The ``dataset.json`` the trial's camera facts come from (``DATASET/trials/NAME``)."""
        return self.path.parent.parent / "dataset.json"

    def contact_frames(self) -> np.ndarray:
        """Camera frame of each foot contact (``sync_frame + round(time_s * fps)``, or with
        timestamps the colour frame nearest ``time_s``)."""
        if not self.contacts:
            return np.empty(0, dtype=np.int64)
        times = np.array([c.time_s for c in self.contacts])
        if self.rgb_timestamps is not None:
            return nearest_frames(self.rgb_timestamps, times)
        return self.meta.sync_frame + np.round(times * self.fps).astype(np.int64)

    # -- frames -------------------------------------------------------------------------------

    def _indices(self, frames: Sequence[int] | None) -> np.ndarray:
        if frames is None:
            return np.arange(self.meta.n_frames)
        idx = np.asarray(frames, dtype=np.int64)
        if idx.size and (idx.min() < 0 or idx.max() >= self.meta.n_frames):
            raise IndexError(f"{self.path}: frame index outside 0..{self.meta.n_frames - 1}")
        return idx

    def read_rgb(self, frames: Sequence[int] | None = None) -> np.ndarray:
        """RGB frames as uint8 ``[N, H, W, 3]`` in RGB order."""
        idx = self._indices(frames)
        if self.rgb_source.suffix.lower() == ".mp4":
            return frame_io.read_video(self.rgb_source, idx, self.meta.n_frames, self.camera)
        return frame_io.read_png_folder(
            self.rgb_source, idx, self.meta.n_frames, self.camera, depth=False
        )

    def read_depth(self, frames: Sequence[int] | None = None) -> np.ndarray:
        """Depth frames as uint16 ``[N, H, W]`` in camera units (``depth_scale_mm`` mm each),
        of the colour frames ``frames`` (:meth:`depth_frames_of`; all colour frames when None)."""
        return self.read_depth_stream(self.depth_frames_of(self._indices(frames)))

    def read_depth_stream(self, frames: Sequence[int] | np.ndarray | None = None) -> np.ndarray:
        """Depth frames by their own index in the depth stream (all of them when None)."""
        n = self.n_depth_frames
        idx = np.arange(n) if frames is None else np.asarray(frames, dtype=np.int64)
        if idx.size and (idx.min() < 0 or idx.max() >= n):
            raise IndexError(f"{self.depth_source}: depth frame index outside 0..{n - 1}")
        named = self.depth_count_from
        if self.depth_source.suffix.lower() == ".npz":
            array = frame_io.read_npz_array(self.depth_source, "depth", np.uint16)
            frame_io.check_stack(array, self.depth_source, n, self.camera, None, named)
            return array[idx]
        return frame_io.read_png_folder(
            self.depth_source, idx, n, self.camera, depth=True, count_from=named
        )

    @property
    def depth_count_from(self) -> str | None:
        """The depth timestamps' file name (it sets the depth frame count), else None."""
        return None if self.depth_timestamps is None else self.timestamp_files[-1].name

    def read_silhouette(self, frames: Sequence[int] | None = None) -> np.ndarray | None:
        """Rendered leg silhouettes (synthetic data only) as bool ``[N, H, W]``, else None."""
        if self.silhouette_source is None:
            return None
        packed = frame_io.read_npz_array(self.silhouette_source, "silhouette", np.uint8)
        width = self.camera.width
        expected = (self.meta.n_frames, self.camera.height, (width + 7) // 8)
        if packed.shape != expected:
            raise RecordingFormatError(
                self.silhouette_source, f"has shape {packed.shape}, expected {expected}"
            )
        idx = self._indices(frames)
        return np.unpackbits(packed[idx], axis=-1, count=width).astype(bool)

    # -- identity -----------------------------------------------------------------------------

    def fingerprint(self) -> str:
        """A digest that changes whenever any file of this trial, or the dataset-level facts
        its frames are read with (camera, depth scale, ROI: :func:`dataset_digest`), change.

        Small files are hashed by content; frame files by name, size and modification time, so
        that fingerprinting hundreds of trials stays cheap while an edited or re-exported
        recording never matches its old cache entries.
        """
        digest = hashlib.sha256()
        digest.update(f"dataset:{self.dataset_digest};".encode())
        for name in ("trial.json", "labels.csv", "contacts.csv"):
            file = self.path / name
            if file.is_file():
                digest.update(name.encode())
                digest.update(file.read_bytes())
        for file in self.timestamp_files:  # format 1.1 only: a 1.0 trial's digest is unchanged
            digest.update(file.name.encode())
            digest.update(file.read_bytes())
        for source in (self.rgb_source, self.depth_source, self.silhouette_source):
            if source is None:
                continue
            files = sorted(source.iterdir()) if source.is_dir() else [source]
            for file in files:
                stat = file.stat()
                digest.update(f"{file.name}:{stat.st_size}:{stat.st_mtime_ns};".encode())
        return digest.hexdigest()[:32]


def frame_source(folder: Path, data: dict[str, Any], key: str, default: str) -> Path:
    """The RGB (``key="rgb"``) or depth frames of a trial: a file or a PNG folder, checked."""
    name = _file_name(data, key, folder / "trial.json") or default
    source = folder / name
    if not source.exists():
        raise RecordingFormatError(source, f"{key} frames are missing")
    if source.is_file() and source.suffix.lower() not in (".mp4", ".npz"):
        raise RecordingFormatError(source, f"{key} must be an .mp4/.npz file or a PNG folder")
    if key == "rgb" and source.is_file() and source.suffix.lower() != ".mp4":
        raise RecordingFormatError(source, "rgb must be an .mp4 file or a folder of PNGs")
    if key == "depth" and source.is_file() and source.suffix.lower() != ".npz":
        raise RecordingFormatError(source, "depth must be an .npz file or a folder of 16-bit PNGs")
    return source


def dataset_digest(info: DatasetInfo) -> str:
    """Digest of the dataset-level facts that frames and labels are read with (camera, depth
    scale, ROI, format version), so that editing ``dataset.json`` in place invalidates every
    cache entry built from its trials; the name and the participants do not take part."""
    camera = asdict(info.camera)
    for key, default in (("distortion", None), ("depth_registered", True)):
        if camera[key] == default:  # format 1.1 facts, left out at their 1.0 values so that a
            del camera[key]  # 1.0 dataset keeps every cache key it had
    if camera["depth_to_colour"] is None:
        del camera["depth_to_colour"]
    facts = {
        "camera": camera,
        "crop_roi": list(info.crop_roi),
        "synthetic": info.synthetic,
        "format_version": info.format_version,
    }
    text = json.dumps(facts, sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(text.encode()).hexdigest()[:32]


def read_trial(folder: Path, info: DatasetInfo) -> TrialRecording:
    """Read one trial folder's metadata and labels (frames stay on disk)."""
    meta, data = read_trial_meta(folder, {p.id for p in info.participants})
    if data.get("format_version") == FORMAT_VERSION_1_1 != info.format_version:
        raise RecordingFormatError(
            folder / "trial.json",
            f"is a format 1.1 trial but dataset.json says format_version {info.format_version!r} "
            '(set it to "1.1")',
        )
    joy, vel = read_labels(folder / "labels.csv", meta.n_frames)
    rgb_file = timestamps_path(folder, data, "rgb_timestamps")
    depth_file = timestamps_path(folder, data, "depth_timestamps")
    rgb_times = None if rgb_file is None else read_timestamps(rgb_file, meta.n_frames)
    depth_times = None if depth_file is None else read_timestamps(depth_file)
    contacts_file = contacts_path(folder, data)
    contacts = None
    if contacts_file is not None:
        contacts = read_contacts(contacts_file, meta, info.camera.fps, rgb_times)
    return TrialRecording(
        path=folder,
        meta=meta,
        camera=info.camera,
        joy=joy,
        vel=vel,
        contacts=contacts,
        rgb_source=frame_source(folder, data, "rgb", "rgb.mp4"),
        depth_source=frame_source(folder, data, "depth", "depth.npz"),
        silhouette_source=silhouette_path(folder, data),
        dataset_digest=dataset_digest(info),
        rgb_timestamps=rgb_times,
        depth_timestamps=depth_times,
        timestamp_files=tuple(f for f in (rgb_file, depth_file) if f is not None),
    )


@dataclass
class Recordings:
    """A whole dataset: its facts and its trials (sorted by trial id)."""

    root: Path
    info: DatasetInfo
    trials: list[TrialRecording]

    def participant_ids(self) -> list[int]:
        return sorted(p.id for p in self.info.participants)

    def trials_of(self, participants: Sequence[int]) -> list[TrialRecording]:
        wanted = set(participants)
        return [t for t in self.trials if t.meta.participant in wanted]

    def fingerprint(self) -> str:
        """A digest of the whole dataset's identity: the content of its dataset-level files
        (``dataset.json``, ``participants.csv``) and every trial's
        :meth:`TrialRecording.fingerprint` in trial-id order; a run records it to notice a
        changed dataset."""
        digest = hashlib.sha256()
        for name in DATASET_FILES:
            file = self.root / name
            digest.update(name.encode())
            digest.update(file.read_bytes() if file.is_file() else b"<missing>")
        for trial in sorted(self.trials, key=lambda t: t.meta.trial_id):
            digest.update(f"{trial.meta.trial_id}:{trial.fingerprint()};".encode())
        return digest.hexdigest()[:32]


def _dataset_root(root: Path) -> Path:
    if not root.is_dir():
        raise RecordingFormatError(root, "dataset folder does not exist")
    return root


def trial_folders(root: Path) -> list[Path]:
    """The trial folders of the dataset at ``root``, sorted by name (``.*`` ones left out)."""
    trials_dir = _dataset_root(root) / "trials"
    if not trials_dir.is_dir():
        raise RecordingFormatError(trials_dir, "folder is missing")
    folders = sorted(p for p in trials_dir.iterdir() if p.is_dir() and not p.name.startswith("."))
    if not folders:
        raise RecordingFormatError(trials_dir, "holds no trial folders")
    return folders


def open_dataset(root: str | Path) -> Recordings:
    """Open and validate the dataset at ``root`` (metadata and labels of every trial)."""
    root = Path(root)
    info = read_dataset_info(_dataset_root(root))
    trials = [read_trial(folder, info) for folder in trial_folders(root)]
    seen: dict[str, Path] = {}
    for trial in trials:
        if trial.meta.trial_id in seen:
            raise RecordingFormatError(
                trial.path, f"trial_id {trial.meta.trial_id!r} repeats {seen[trial.meta.trial_id]}"
            )
        seen[trial.meta.trial_id] = trial.path
    trials.sort(key=lambda t: t.meta.trial_id)
    return Recordings(root=root, info=info, trials=trials)
