"""Read and validate datasets in the trial recording format (``docs/data-format.md``).

``open_dataset`` checks every trial's metadata and labels up front, because a lab would rather
hear about trial 213's typo before a two-hour preparation than during it. Frames are read only
when asked for, and are checked then (size, type, frame count, decodability).
"""

from __future__ import annotations

import csv
import hashlib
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
    FEET,
    FORMAT_VERSION,
    RADII,
    TRANSITIONS,
    TURNS,
    CameraInfo,
    Circuit,
    DatasetInfo,
    FootContact,
    Participant,
    TrialMeta,
)
from walkintent.errors import RecordingFormatError

#: The dataset-level files, beside ``trials/``.
DATASET_FILES = ("dataset.json", "participants.csv")


def _read_json(path: Path) -> dict[str, Any]:
    if not path.is_file():
        raise RecordingFormatError(path, "file is missing")
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise RecordingFormatError(path, f"is not valid JSON ({exc})") from None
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


def _choice(value: Any, allowed: Sequence[str], what: str, path: Path) -> str:
    if value not in allowed:
        raise RecordingFormatError(
            path, f"unknown {what} {value!r} (expected one of {list(allowed)})"
        )
    return value


def _optional_float(text: str, path: Path, line: int, column: str) -> float | None:
    if text.strip() == "":
        return None
    try:
        return float(text)
    except ValueError:
        raise RecordingFormatError(
            path, f"line {line}: '{column}' is not a number: {text!r}"
        ) from None


def _read_csv_rows(path: Path, columns: Sequence[str]) -> list[dict[str, str]]:
    if not path.is_file():
        raise RecordingFormatError(path, "file is missing")
    with path.open(newline="", encoding="utf-8") as handle:
        reader = csv.DictReader(handle)
        header = reader.fieldnames or []
        missing = [c for c in columns if c not in header]
        if missing:
            raise RecordingFormatError(path, f"missing column(s) {missing} (header: {header})")
        return list(reader)


# --------------------------------------------------------------------------- dataset level


def read_dataset_info(root: Path) -> DatasetInfo:
    """Parse ``dataset.json`` and ``participants.csv`` of the dataset at ``root``."""
    path = root / "dataset.json"
    data = _read_json(path)
    version = _require(data, "format_version", path, int)
    if version != FORMAT_VERSION:
        raise RecordingFormatError(
            path,
            f"format_version {version} is not supported (this walkintent reads {FORMAT_VERSION})",
        )
    labels = _require(data, "labels", path, list)
    if tuple(labels) != CLASSES:
        raise RecordingFormatError(path, f"'labels' must be exactly {list(CLASSES)}, got {labels}")
    cam = _require(data, "camera", path, dict)
    number = (int, float)
    try:
        camera = CameraInfo(
            fps=float(_require(cam, "fps", path, number)),
            width=int(_require(cam, "width", path, int)),
            height=int(_require(cam, "height", path, int)),
            fx=float(_require(cam, "fx", path, number)),
            fy=float(_require(cam, "fy", path, number)),
            cx=float(_require(cam, "cx", path, number)),
            cy=float(_require(cam, "cy", path, number)),
            depth_scale_mm=float(cam.get("depth_scale_mm", 1.0)),
            height_m=None if cam.get("height_m") is None else float(cam["height_m"]),
            pitch_deg=None if cam.get("pitch_deg") is None else float(cam["pitch_deg"]),
        )
    except (TypeError, ValueError) as exc:
        raise RecordingFormatError(path, f"bad camera entry ({exc})") from None
    if camera.fps <= 0 or camera.width <= 0 or camera.height <= 0:
        raise RecordingFormatError(path, "camera fps, width and height must be positive")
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
    return DatasetInfo(
        name=str(data.get("name", root.name)),
        camera=camera,
        crop_roi=(x, y, w, h),
        participants=read_participants(root / "participants.csv"),
        synthetic=bool(data.get("synthetic", False)),
        format_version=version,
    )


def read_participants(path: Path) -> tuple[Participant, ...]:
    rows = _read_csv_rows(path, ["id", "sex", "age", "mass_kg", "height_cm"])
    participants: list[Participant] = []
    seen: set[int] = set()
    for line, row in enumerate(rows, start=2):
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


def _read_trial_meta(folder: Path, participant_ids: set[int]) -> tuple[TrialMeta, dict[str, Any]]:
    path = folder / "trial.json"
    data = _require_trial_json(path)
    circuit = _require(data, "circuit", path, dict)
    n_frames = _require(data, "n_frames", path, int)
    if n_frames <= 0:
        raise RecordingFormatError(path, f"n_frames must be positive, got {n_frames}")
    participant = _require(data, "participant", path, int)
    if participant not in participant_ids:
        raise RecordingFormatError(path, f"participant {participant} is not in participants.csv")
    onsets = data.get("true_onsets")
    if onsets is not None:
        if not isinstance(onsets, dict) or not all(
            k in TRANSITIONS and isinstance(v, int) for k, v in onsets.items()
        ):
            raise RecordingFormatError(
                path, f"'true_onsets' must map {list(TRANSITIONS)} to frame numbers: {onsets!r}"
            )
    meta = TrialMeta(
        trial_id=str(_require(data, "trial_id", path, str)),
        participant=participant,
        circuit=Circuit(
            turn=_choice(circuit.get("turn"), TURNS, "turn", path),
            radius=_choice(circuit.get("radius"), RADII, "radius", path),
        ),
        speed_mps=float(_require(data, "speed_mps", path, (int, float))),
        light=str(data.get("light", "")),
        n_frames=n_frames,
        sync_frame=int(data.get("sync_frame", 0)),
        true_onsets=None if onsets is None else dict(onsets),
    )
    return meta, data


def _require_trial_json(path: Path) -> dict[str, Any]:
    if not path.parent.is_dir():
        raise RecordingFormatError(path.parent, "trial folder is missing")
    return _read_json(path)


def _read_labels(path: Path, n_frames: int) -> tuple[np.ndarray, np.ndarray]:
    rows = _read_csv_rows(path, ["frame", "joy", "vel"])
    if len(rows) != n_frames:
        raise RecordingFormatError(
            path, f"has {len(rows)} label rows but trial.json says n_frames = {n_frames}"
        )
    joy = np.empty(n_frames, dtype=np.int64)
    vel = np.empty(n_frames, dtype=np.int64)
    for i, row in enumerate(rows):
        line = i + 2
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


def _read_contacts(path: Path) -> list[FootContact]:
    rows = _read_csv_rows(path, ["time_s", "foot", "event"])
    contacts: list[FootContact] = []
    last = -math.inf
    for line, row in enumerate(rows, start=2):
        try:
            t = float(row["time_s"])
        except ValueError:
            raise RecordingFormatError(
                path, f"line {line}: time_s {row['time_s']!r} is not a number"
            ) from None
        if t < last:
            raise RecordingFormatError(path, f"line {line}: contacts are not in time order")
        last = t
        foot = _choice(row["foot"].strip(), FEET, f"foot (line {line})", path)
        event = _choice(row["event"].strip(), CONTACT_EVENTS, f"event (line {line})", path)
        contacts.append(FootContact(time_s=t, foot=foot, event=event))
    return contacts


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

    @property
    def fps(self) -> float:
        return self.camera.fps

    @property
    def trial_id(self) -> str:
        return self.meta.trial_id

    def contact_frames(self) -> np.ndarray:
        """Camera frame of each foot contact (``sync_frame + round(time_s * fps)``)."""
        if not self.contacts:
            return np.empty(0, dtype=np.int64)
        times = np.array([c.time_s for c in self.contacts])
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
        """Depth frames as uint16 ``[N, H, W]`` in camera units (``depth_scale_mm`` mm each)."""
        idx = self._indices(frames)
        if self.depth_source.suffix.lower() == ".npz":
            array = frame_io.read_npz_array(self.depth_source, "depth", np.uint16)
            frame_io.check_stack(
                array, self.depth_source, self.meta.n_frames, self.camera, channels=None
            )
            return array[idx]
        return frame_io.read_png_folder(
            self.depth_source, idx, self.meta.n_frames, self.camera, depth=True
        )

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
        for source in (self.rgb_source, self.depth_source, self.silhouette_source):
            if source is None:
                continue
            files = sorted(source.iterdir()) if source.is_dir() else [source]
            for file in files:
                stat = file.stat()
                digest.update(f"{file.name}:{stat.st_size}:{stat.st_mtime_ns};".encode())
        return digest.hexdigest()[:32]


def _frame_source(folder: Path, data: dict[str, Any], key: str, default: str) -> Path:
    name = data.get(key, default)
    if not isinstance(name, str) or not name or "/" in name or name.startswith("."):
        raise RecordingFormatError(folder / "trial.json", f"'{key}' must be a file or folder name")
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
    facts = {
        "camera": asdict(info.camera),
        "crop_roi": list(info.crop_roi),
        "synthetic": info.synthetic,
        "format_version": info.format_version,
    }
    text = json.dumps(facts, sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(text.encode()).hexdigest()[:32]


def read_trial(folder: Path, info: DatasetInfo) -> TrialRecording:
    """Read one trial folder's metadata and labels (frames stay on disk)."""
    meta, data = _read_trial_meta(folder, {p.id for p in info.participants})
    joy, vel = _read_labels(folder / "labels.csv", meta.n_frames)
    contacts_name = data.get("contacts")
    contacts = None
    if contacts_name is not None or (folder / "contacts.csv").is_file():
        contacts = _read_contacts(folder / str(contacts_name or "contacts.csv"))
    silhouette = data.get("silhouette")
    silhouette_source = None
    if silhouette is not None:
        silhouette_source = folder / str(silhouette)
        if not silhouette_source.is_file():
            raise RecordingFormatError(silhouette_source, "silhouette file is missing")
    return TrialRecording(
        path=folder,
        meta=meta,
        camera=info.camera,
        joy=joy,
        vel=vel,
        contacts=contacts,
        rgb_source=_frame_source(folder, data, "rgb", "rgb.mp4"),
        depth_source=_frame_source(folder, data, "depth", "depth.npz"),
        silhouette_source=silhouette_source,
        dataset_digest=dataset_digest(info),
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


def open_dataset(root: str | Path) -> Recordings:
    """Open and validate the dataset at ``root`` (metadata and labels of every trial)."""
    root = Path(root)
    if not root.is_dir():
        raise RecordingFormatError(root, "dataset folder does not exist")
    info = read_dataset_info(root)
    trials_dir = root / "trials"
    if not trials_dir.is_dir():
        raise RecordingFormatError(trials_dir, "folder is missing")
    folders = sorted(p for p in trials_dir.iterdir() if p.is_dir() and not p.name.startswith("."))
    if not folders:
        raise RecordingFormatError(trials_dir, "holds no trial folders")
    trials = [read_trial(folder, info) for folder in folders]
    seen: dict[str, Path] = {}
    for trial in trials:
        if trial.meta.trial_id in seen:
            raise RecordingFormatError(
                trial.path, f"trial_id {trial.meta.trial_id!r} repeats {seen[trial.meta.trial_id]}"
            )
        seen[trial.meta.trial_id] = trial.path
    trials.sort(key=lambda t: t.meta.trial_id)
    return Recordings(root=root, info=info, trials=trials)
