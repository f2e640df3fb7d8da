"""On-disk, memory-mapped cache of the frames the preparation selects.

Decoding MP4/PNG frames is by far the slowest part of loading, and it depends only on the
recordings and the preparation parameters, so it is done once and the result is reused.

Layout (under the cache root, default ``$WALKINTENT_CACHE`` or
``$XDG_CACHE_HOME/walkintent/prepared`` or ``~/.cache/walkintent/prepared``)::

    seq-<key>.npy    uint8 [n_seq, seq_len, H, W, 3]  15 Hz frames of a trial's selected sequences
    seq-<key>.json   labels, phases, camera frame indices, skipped phases, shape, key inputs
    trial-<key>.npy  uint8 [T15, H, W, 3]              every 15 Hz frame of a trial (simulation)
    trial-<key>.json

Frames are kept at source resolution, so the input form, crop and image size are not part of
the key: changing them reuses the same entries.  The key is the sha256 of the trial's
``fingerprint()`` (which changes whenever a file of the trial changes), the preparation
parameters, the phases selected for the trial (they depend on the trial's position among its
participant's trials) and a cache format version: a changed recording gets a new key, so a
stale entry is never served.  Files are written under a temporary name and renamed (atomic);
the ``.json`` is written last and acts as the commit marker.  An entry whose JSON is unreadable,
whose ``.npy`` cannot be memory-mapped or whose shape/dtype disagree is rebuilt.  Entries are
never deleted automatically; remove the folder to reclaim the space.
"""

from __future__ import annotations

import hashlib
import json
import logging
import os
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from walkintent import atomic
from walkintent.data.format import TrialRecording
from walkintent.data.sequences import (
    SkippedSequence,
    downsample_indices,
    plan_trial,
    selected_phases,
)

log = logging.getLogger(__name__)

CACHE_VERSION = 1
CACHE_ENV = "WALKINTENT_CACHE"


@dataclass(frozen=True)
class PrepParams:
    """The preparation parameters the cached frames depend on."""

    target_fps: float = 15.0
    seq_len: int = 40
    window: int = 4
    selection: str = "paper-alternation"


def default_cache_dir() -> Path:
    """``$WALKINTENT_CACHE``, else ``$XDG_CACHE_HOME/walkintent/prepared`` (or ``~/.cache``)."""
    env = os.environ.get(CACHE_ENV)
    if env:
        return Path(env).expanduser()
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base).expanduser() / "walkintent" / "prepared"


class _MappedEntry:
    """A cache entry whose frames are memory-mapped lazily, once per process.

    The open map is dropped when pickled (DataLoader workers re-open the file) so that sending a
    dataset to a worker never copies the frames.
    """

    frames_path: Path | None
    shape: tuple[int, ...]

    def frames(self) -> np.ndarray:
        mm = self.__dict__.get("_mm")
        if mm is None:
            if self.frames_path is None:
                mm = np.empty(self.shape, dtype=np.uint8)
            else:
                mm = np.load(self.frames_path, mmap_mode="r")
            self.__dict__["_mm"] = mm
        return mm

    def __getstate__(self) -> dict[str, Any]:
        state = dict(self.__dict__)
        state.pop("_mm", None)
        return state


@dataclass(eq=False)
class CachedSequences(_MappedEntry):
    """The selected classification sequences of one trial."""

    trial_id: str
    participant: int
    frames_path: Path | None  # None when the trial has no sequence
    shape: tuple[int, ...]  # (n_seq, seq_len, H, W, 3)
    labels: np.ndarray  # int64 [n_seq]
    phases: tuple[str, ...]
    camera_frames: np.ndarray  # int64 [n_seq, seq_len]
    skipped: tuple[SkippedSequence, ...] = field(default=())


@dataclass(eq=False)
class CachedTrialFrames(_MappedEntry):
    """Every target-rate frame of one trial."""

    trial_id: str
    frames_path: Path
    shape: tuple[int, ...]  # (T15, H, W, 3)
    camera_frames: np.ndarray  # int64 [T15]


def _digest(data: dict[str, Any]) -> str:
    text = json.dumps(data, sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(text.encode()).hexdigest()


def _load_json(path: Path) -> dict[str, Any] | None:
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    return data if isinstance(data, dict) else None


def _map_ok(path: Path, shape: tuple[int, ...]) -> bool:
    try:
        array = np.load(path, mmap_mode="r")
    except (OSError, ValueError, EOFError):
        return False
    return array.dtype == np.uint8 and tuple(array.shape) == shape


def _save_npy(path: Path, array: np.ndarray) -> None:
    with atomic.atomic_path(path) as tmp, tmp.open("wb") as handle:
        np.save(handle, np.ascontiguousarray(array))


class FrameCache:
    """Builds and serves the cached frames of trials for one set of preparation parameters."""

    def __init__(self, root: Path | str | None = None, params: PrepParams | None = None) -> None:
        self.root = Path(root) if root is not None else default_cache_dir()
        self.params = params or PrepParams()

    # -- keys ---------------------------------------------------------------------------------

    def sequences_key(self, trial: TrialRecording, position: int) -> str:
        return _digest(
            {
                "kind": "sequences",
                "version": CACHE_VERSION,
                "fingerprint": trial.fingerprint(),
                "params": asdict(self.params),
                "phases": list(selected_phases(position)),
            }
        )

    def trial_key(self, trial: TrialRecording) -> str:
        return _digest(
            {
                "kind": "trial",
                "version": CACHE_VERSION,
                "fingerprint": trial.fingerprint(),
                "target_fps": self.params.target_fps,
            }
        )

    # -- classification sequences ---------------------------------------------------------------

    def sequences(self, trial: TrialRecording, position: int) -> CachedSequences:
        """The trial's selected sequences, from the cache or built now (``position``: the
        trial's 0-based index among its participant's trials, which picks stop/walk)."""
        key = self.sequences_key(trial, position)
        npy, meta = self.root / f"seq-{key}.npy", self.root / f"seq-{key}.json"
        entry = self._read_sequences(npy, meta)
        if entry is None:
            entry = self._build_sequences(trial, position, npy, meta)
        return entry

    def _read_sequences(self, npy: Path, meta: Path) -> CachedSequences | None:
        data = _load_json(meta)
        if data is None or data.get("version") != CACHE_VERSION:
            return None
        try:
            shape = tuple(int(v) for v in data["shape"])
            labels = np.asarray(data["labels"], dtype=np.int64).reshape(shape[0])
            frames = np.asarray(data["camera_frames"], dtype=np.int64).reshape(shape[:2])
            skipped = tuple(SkippedSequence(str(p), int(n)) for p, n in data["skipped"])
            entry = CachedSequences(
                trial_id=str(data["trial_id"]),
                participant=int(data["participant"]),
                frames_path=npy if shape[0] else None,
                shape=shape,
                labels=labels,
                phases=tuple(str(p) for p in data["phases"]),
                camera_frames=frames,
                skipped=skipped,
            )
        except (KeyError, TypeError, ValueError, IndexError):
            return None
        if shape[0] and not _map_ok(npy, shape):
            log.warning("cache entry %s is unreadable or has the wrong shape; rebuilding", npy)
            return None
        return entry

    def _build_sequences(
        self, trial: TrialRecording, position: int, npy: Path, meta: Path
    ) -> CachedSequences:
        p = self.params
        plan = plan_trial(
            trial.joy, trial.vel, trial.fps, position, target_fps=p.target_fps, seq_len=p.seq_len
        )
        cam = trial.camera
        n = len(plan.sequences)
        shape = (n, p.seq_len, cam.height, cam.width, 3)
        frames_idx = np.array([s.camera_frames for s in plan.sequences], dtype=np.int64)
        frames_idx = frames_idx.reshape(n, p.seq_len)
        if n:
            rgb = trial.read_rgb(frames_idx.reshape(-1).tolist())
            _save_npy(npy, rgb.reshape(shape))
        data = {
            "version": CACHE_VERSION,
            "trial_id": trial.meta.trial_id,
            "participant": trial.meta.participant,
            "fingerprint": trial.fingerprint(),
            "params": asdict(p),
            "shape": list(shape),
            "labels": [s.label for s in plan.sequences],
            "phases": [s.phase for s in plan.sequences],
            "camera_frames": frames_idx.tolist(),
            "skipped": [[s.phase, s.length] for s in plan.skipped],
        }
        self.root.mkdir(parents=True, exist_ok=True)
        atomic.write_json(meta, data)
        entry = self._read_sequences(npy, meta)
        if entry is None:  # pragma: no cover - only if the disk fails under us
            raise OSError(f"{npy}: cache entry cannot be read back after writing it")
        return entry

    # -- whole trials ---------------------------------------------------------------------------

    def trial_frames(self, trial: TrialRecording) -> CachedTrialFrames:
        """Every target-rate frame of the trial, from the cache or built now."""
        key = self.trial_key(trial)
        npy, meta = self.root / f"trial-{key}.npy", self.root / f"trial-{key}.json"
        entry = self._read_trial(npy, meta)
        if entry is None:
            idx = downsample_indices(trial.meta.n_frames, trial.fps, self.params.target_fps)
            rgb = trial.read_rgb(idx.tolist())
            _save_npy(npy, rgb)
            atomic.write_json(
                meta,
                {
                    "version": CACHE_VERSION,
                    "trial_id": trial.meta.trial_id,
                    "fingerprint": trial.fingerprint(),
                    "target_fps": self.params.target_fps,
                    "shape": list(rgb.shape),
                    "camera_frames": idx.tolist(),
                },
            )
            entry = self._read_trial(npy, meta)
            if entry is None:  # pragma: no cover
                raise OSError(f"{npy}: cache entry cannot be read back after writing it")
        return entry

    def _read_trial(self, npy: Path, meta: Path) -> CachedTrialFrames | None:
        data = _load_json(meta)
        if data is None or data.get("version") != CACHE_VERSION:
            return None
        try:
            shape = tuple(int(v) for v in data["shape"])
            entry = CachedTrialFrames(
                trial_id=str(data["trial_id"]),
                frames_path=npy,
                shape=shape,
                camera_frames=np.asarray(data["camera_frames"], dtype=np.int64).reshape(shape[0]),
            )
        except (KeyError, TypeError, ValueError, IndexError):
            return None
        if not _map_ok(npy, shape):
            log.warning("cache entry %s is unreadable or has the wrong shape; rebuilding", npy)
            return None
        return entry
