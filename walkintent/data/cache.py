"""On-disk, memory-mapped cache of the frames the preparation selects.

Decoding MP4/PNG frames is by far the slowest part of loading, and it depends only on the
recordings and the preparation parameters, so it is done once and the result is reused.

Layout (under the cache root, default ``$WALKINTENT_CACHE`` or
``$XDG_CACHE_HOME/walkintent/prepared`` or ``~/.cache/walkintent/prepared``)::

    seq-<key>.npy    uint8 [n_seq, seq_len, H, W, 3]  15 Hz frames of a trial's selected sequences
    seq-<key>.json   labels, phases, camera frame indices, skipped phases, shape, key inputs
    trial-<key>.npy  uint8 [T15, H, W, 3]              every 15 Hz frame of a trial (simulation)
    trial-<key>.json
    seqmask-<key>.npy    uint8 [n_seq, seq_len, H, ceil(W/8)]  leg masks of those sequences' frames
    seqmask-<key>.json
    trialmask-<key>.npy  uint8 [T15, H, ceil(W/8)]             leg masks of every 15 Hz frame
    trialmask-<key>.json

Frames are kept at source resolution, so the input form, crop and image size are not part of
the key: changing them reuses the same entries.  The key is the sha256 of the trial's
``fingerprint()`` (which changes whenever a file of the trial, or the camera, depth scale or ROI
in ``dataset.json``, changes), the preparation
parameters, the phases selected for the trial (they depend on the trial's position among its
participant's trials) and a cache format version: a changed recording gets a new key, so a
stale entry is never served.  Files are written under a temporary name and renamed (atomic);
the ``.json`` is written last and acts as the commit marker.  An entry whose JSON is unreadable,
whose ``.npy`` cannot be memory-mapped or whose shape/dtype disagree is rebuilt.  Entries are
never deleted automatically; remove the folder to reclaim the space.

Leg masks (segmentation targets, approach 3) are cached per frame, like the frames, bit-packed
with :func:`numpy.packbits` along the width (1 bit per pixel), by a *mask source*
(:class:`walkintent.masks.registry.MaskSource`: a name and a function
``(trial, camera_frames) -> bool [N, H, W] | None``).  The cache takes the source object, or a
name it looks up in :data:`walkintent.masks.registry.MASK_SOURCES` when given one
(``"silhouette"``: the synthetic datasets' rendered leg silhouettes; ``"depth"``: masks from
the depth frames; others plug in with :func:`~walkintent.masks.registry.register_mask_source`).
A mask key is the frame key's inputs plus the source's name, version and parameters, under its
own format version (:data:`MASK_CACHE_VERSION`), so adding masks leaves every frame entry
valid.  The window rule (union of the window's frames, crop, resize) is applied on the fly: see
:mod:`walkintent.data.inputs`.
"""

from __future__ import annotations

import hashlib
import json
import logging
import os
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from walkintent import atomic
from walkintent.data.default import cache_home
from walkintent.data.format import TrialRecording
from walkintent.data.sequences import (
    TIMING_RULE_VERSION,
    FrameSelection,
    SkippedSequence,
    TrialPlan,
    default_tolerance,
    plan_trial,
    selected_phases,
    timestamp_selection,
    uniform_selection,
)
from walkintent.errors import ConfigError
from walkintent.timing import DEFAULT_BRIDGE_TICKS, check_bridge_ticks, check_tolerance

if TYPE_CHECKING:
    from walkintent.masks.registry import MaskSource

log = logging.getLogger(__name__)

CACHE_VERSION = 1
#: Format version of the mask entries (independent of the frame entries' CACHE_VERSION).
MASK_CACHE_VERSION = 1
CACHE_ENV = "WALKINTENT_CACHE"


@dataclass(frozen=True)
class PrepParams:
    """The preparation parameters the cached frames depend on.

    ``tolerance_s``: how far from a 1/15 s tick a frame may be and still be taken for it, for
    trials with timestamps (format 1.1); None = one camera frame period
    (:func:`~walkintent.data.sequences.default_tolerance`).  ``bridge_ticks``: the longest gap
    (in ticks) that sequences and windows run across, its ticks filled with the nearest frames.
    Trials without timestamps ignore both.
    """

    target_fps: float = 15.0
    seq_len: int = 40
    window: int = 4
    selection: str = "paper-alternation"
    tolerance_s: float | None = None
    bridge_ticks: int = DEFAULT_BRIDGE_TICKS

    def __post_init__(self) -> None:
        if self.tolerance_s is not None:
            check_tolerance(self.tolerance_s, self.target_fps)
        check_bridge_ticks(self.bridge_ticks)

    def key(self, timed: bool = False) -> dict[str, Any]:
        """The parameters as a cache key's part.

        Version 1.0 (``timed`` False): exactly the key of the releases before the timing rule
        existed (``tolerance_s`` only when set, no bridge), so every such entry keeps its key.
        A trial with timestamps (``timed``) adds the timing rule's version and the bridge, so
        an entry selected under an older rule is never served.
        """
        data = asdict(self)
        del data["bridge_ticks"]
        if data["tolerance_s"] is None:
            del data["tolerance_s"]
        if timed:
            data["timing"] = {"rule": TIMING_RULE_VERSION, "bridge_ticks": self.bridge_ticks}
        return data

    def tolerance_for(self, fps: float) -> float:
        """The selection tolerance a trial of camera rate ``fps`` is prepared with."""
        if self.tolerance_s is not None:
            return self.tolerance_s
        return default_tolerance(fps, self.target_fps)

    def frames(self, trial: TrialRecording) -> FrameSelection:
        """The trial's target-rate frames: by timestamp when it has timestamps, else every
        ``fps / target_fps``-th camera frame (version 1.0)."""
        if trial.rgb_timestamps is None:
            return uniform_selection(
                trial.meta.n_frames, trial.fps, self.target_fps, where=trial.dataset_file
            )
        return timestamp_selection(
            trial.rgb_timestamps,
            trial.depth_timestamps,
            self.target_fps,
            self.tolerance_for(trial.fps),
            self.bridge_ticks,
        )

    def plan(self, trial: TrialRecording, position: int) -> TrialPlan:
        """The trial's selected sequences under these parameters (one place, so the cached
        frames, their masks and ``data summary`` can never plan a trial differently)."""
        return plan_trial(
            trial.joy,
            trial.vel,
            trial.fps,
            position,
            target_fps=self.target_fps,
            seq_len=self.seq_len,
            where=trial.dataset_file,
            selection=None if trial.rgb_timestamps is None else self.frames(trial),
        )


def default_cache_dir() -> Path:
    """``$WALKINTENT_CACHE``, else ``prepared/`` under walkintent's cache home.

    The home is ``$WALKINTENT_HOME``, else ``$XDG_CACHE_HOME/walkintent`` (or ``~/.cache``), the
    same folder that holds the default synthetic dataset.
    """
    env = os.environ.get(CACHE_ENV)
    if env:
        return Path(env).expanduser()
    return cache_home() / "prepared"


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
    #: per sequence, the positions of the frames that fill a bridged gap (format 1.1)
    filled: tuple[tuple[int, ...], ...] = field(default=())


@dataclass(eq=False)
class CachedTrialFrames(_MappedEntry):
    """Every target-rate frame of one trial."""

    trial_id: str
    frames_path: Path
    shape: tuple[int, ...]  # (T15, H, W, 3)
    camera_frames: np.ndarray  # int64 [T15]
    #: int64 [T15]: the tick of each frame when selected by timestamp (a jump = a gap: no
    #: window spans it); None for version-1.0 trials (every tick kept).
    ticks: np.ndarray | None = None
    #: bool [T15]: frames that fill a bridged gap (the nearest frame stands in), or None
    filled: np.ndarray | None = None


@dataclass(eq=False)
class CachedMasks(_MappedEntry):
    """Bit-packed per-frame leg masks of a trial, from one mask source.

    ``frames()`` is the packed uint8 map: ``[n_seq, seq_len, H, ceil(W/8)]`` for the selected
    sequences or ``[T15, H, ceil(W/8)]`` for a whole trial; :meth:`masks` unpacks a part of it.
    ``camera_frames`` has the shape of the frame axes (the same as the frame entry's).
    """

    trial_id: str
    source: str
    frames_path: Path | None  # None when the trial has no sequence
    shape: tuple[int, ...]  # packed shape
    width: int
    camera_frames: np.ndarray
    #: bool, the shape of ``camera_frames``: frames whose mask the source rejected (corrupted,
    #: all False in the map), or None when the source does not flag frames.
    rejected: np.ndarray | None = None

    def masks(self, index: Any = ()) -> np.ndarray:
        """``frames()[index]`` unpacked to bool ``[..., H, W]`` (index the frame axes only)."""
        packed = self.frames()[index]
        return np.unpackbits(packed, axis=-1, count=self.width).view(bool)


def get_mask_source(source: str | MaskSource) -> MaskSource:
    """``source`` itself, or the mask source registered under that name.

    The registry lives above this package (:mod:`walkintent.masks.registry`); a name is looked up
    there only when one is given, so importing :mod:`walkintent.data` registers nothing.
    """
    if not isinstance(source, str):
        return source
    from walkintent.masks.registry import get_mask_source as registered

    return registered(source)


def _source_masks(
    trial: TrialRecording, source: MaskSource, camera_frames: np.ndarray
) -> tuple[np.ndarray, np.ndarray | None]:
    """bool ``[*camera_frames.shape, H, W]`` from the source, checked, and the rejected flags
    (``camera_frames.shape``) when the source has ``read_flagged``."""
    flat = camera_frames.reshape(-1)
    rejected = None
    if source.read_flagged is not None:
        got = source.read_flagged(trial, flat)
        masks = None if got is None else got[0]
        if got is not None:
            rejected = np.asarray(got[1], dtype=bool).reshape(camera_frames.shape)
    else:
        masks = source.read(trial, flat)
    if masks is None:
        raise ConfigError(f"{trial.path}: {source.missing}")
    cam = trial.camera
    masks = np.asarray(masks)
    if masks.shape != (len(flat), cam.height, cam.width):
        raise ValueError(
            f"mask source {source.name!r} returned shape {masks.shape} for {trial.path}, "
            f"expected {(len(flat), cam.height, cam.width)}"
        )
    masks = masks.astype(bool, copy=False).reshape(*camera_frames.shape, cam.height, cam.width)
    return masks, rejected


def selection_key(trial: TrialRecording, params: PrepParams) -> dict[str, Any]:
    """The 15 Hz selection's part of a whole-trial key (frames, masks, kinematics): the
    tolerance when set, as before the timing rule for version 1.0; with timestamps also the
    rule's version and the bridge, so an entry selected under another rule is never served."""
    tolerance = params.tolerance_s
    key: dict[str, Any] = {} if tolerance is None else {"tolerance_s": tolerance}
    if _timed(trial):
        key["timing"] = {"rule": TIMING_RULE_VERSION, "bridge_ticks": params.bridge_ticks}
    return key


def _timed(trial: TrialRecording) -> bool:
    """Whether the trial is selected by timestamp (format 1.1), so its keys carry the rule."""
    return trial.rgb_timestamps is not None


def _skipped_row(skipped: SkippedSequence) -> list[Any]:
    """A skipped phase in an entry's JSON: ``[phase, length]`` as before the causes existed,
    ``[phase, length, cause, segment]`` where the cause is not the one the length implies (lost
    to gaps: format 1.1 only)."""
    legacy = SkippedSequence(skipped.phase, skipped.length)
    if skipped.cause != legacy.cause:
        return [skipped.phase, skipped.length, skipped.cause, skipped.segment]
    return [skipped.phase, skipped.length]


def _skipped(row: list[Any]) -> SkippedSequence:
    if len(row) == 4:
        return SkippedSequence(str(row[0]), int(row[1]), str(row[2]), int(row[3]))
    phase, length = row
    return SkippedSequence(str(phase), int(length))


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
                "params": self.params.key(_timed(trial)),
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
                **self._tolerance_key(trial),
            }
        )

    def _tolerance_key(self, trial: TrialRecording) -> dict[str, Any]:
        return selection_key(trial, self.params)

    def masks_key(self, trial: TrialRecording, position: int, source: MaskSource) -> str:
        return _digest(
            {
                "kind": "sequence-masks",
                "version": MASK_CACHE_VERSION,
                "source": source.key(),
                "fingerprint": trial.fingerprint(),
                "params": self.params.key(_timed(trial)),
                "phases": list(selected_phases(position)),
            }
        )

    def trial_masks_key(self, trial: TrialRecording, source: MaskSource) -> str:
        return _digest(
            {
                "kind": "trial-masks",
                "version": MASK_CACHE_VERSION,
                "source": source.key(),
                "fingerprint": trial.fingerprint(),
                "target_fps": self.params.target_fps,
                **self._tolerance_key(trial),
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
            skipped = tuple(_skipped(item) for item in data["skipped"])
            filled = tuple(tuple(int(i) for i in f) for f in data.get("filled", ()))
            entry = CachedSequences(
                trial_id=str(data["trial_id"]),
                participant=int(data["participant"]),
                frames_path=npy if shape[0] else None,
                shape=shape,
                labels=labels,
                phases=tuple(str(p) for p in data["phases"]),
                camera_frames=frames,
                skipped=skipped,
                filled=filled or ((),) * shape[0],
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
        plan = p.plan(trial, position)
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
            "params": p.key(_timed(trial)),
            "shape": list(shape),
            "labels": [s.label for s in plan.sequences],
            "phases": [s.phase for s in plan.sequences],
            "camera_frames": frames_idx.tolist(),
            "skipped": [_skipped_row(s) for s in plan.skipped],
        }
        if any(s.filled for s in plan.sequences):  # format 1.1 only: version 1.0 as before
            data["filled"] = [list(s.filled) for s in plan.sequences]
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
            selection = self.params.frames(trial)
            idx = selection.rgb
            rgb = trial.read_rgb(idx.tolist())
            _save_npy(npy, rgb)
            data: dict[str, Any] = {
                "version": CACHE_VERSION,
                "trial_id": trial.meta.trial_id,
                "fingerprint": trial.fingerprint(),
                "target_fps": self.params.target_fps,
                "shape": list(rgb.shape),
                "camera_frames": idx.tolist(),
            }
            if selection.by_timestamp:
                data["ticks"] = selection.ticks.tolist()
            if selection.filled is not None:
                data["filled"] = np.flatnonzero(selection.filled).tolist()
            atomic.write_json(meta, data)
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
            ticks = data.get("ticks")
            filled = None
            if data.get("filled") is not None:
                filled = np.zeros(shape[0], dtype=bool)
                filled[np.asarray(data["filled"], dtype=np.int64)] = True
            entry = CachedTrialFrames(
                trial_id=str(data["trial_id"]),
                frames_path=npy,
                shape=shape,
                camera_frames=np.asarray(data["camera_frames"], dtype=np.int64).reshape(shape[0]),
                ticks=None if ticks is None else np.asarray(ticks, np.int64).reshape(shape[0]),
                filled=filled,
            )
        except (KeyError, TypeError, ValueError, IndexError):
            return None
        if not _map_ok(npy, shape):
            log.warning("cache entry %s is unreadable or has the wrong shape; rebuilding", npy)
            return None
        return entry

    # -- leg masks ------------------------------------------------------------------------------

    def masks(
        self, trial: TrialRecording, position: int, source: str | MaskSource = "silhouette"
    ) -> CachedMasks:
        """Per-frame masks of the trial's selected sequences (the frames of
        :meth:`sequences` with the same ``position``), from the cache or built now.

        Raises ConfigError (naming the trial folder) when the source has no masks for the trial,
        even if no sequence is selected in it.
        """
        source = get_mask_source(source)
        key = self.masks_key(trial, position, source)
        npy, meta = self.root / f"seqmask-{key}.npy", self.root / f"seqmask-{key}.json"
        entry = self._read_masks(npy, meta, frame_axes=2)
        if entry is None:
            p = self.params
            plan = p.plan(trial, position)
            n = len(plan.sequences)
            idx = np.array([s.camera_frames for s in plan.sequences], dtype=np.int64)
            entry = self._build_masks(trial, source, idx.reshape(n, p.seq_len), npy, meta, 2)
        return entry

    def trial_masks(
        self, trial: TrialRecording, source: str | MaskSource = "silhouette"
    ) -> CachedMasks:
        """Per-frame masks of every target-rate frame (the frames of :meth:`trial_frames`)."""
        source = get_mask_source(source)
        key = self.trial_masks_key(trial, source)
        npy, meta = self.root / f"trialmask-{key}.npy", self.root / f"trialmask-{key}.json"
        entry = self._read_masks(npy, meta, frame_axes=1)
        if entry is None:
            idx = self.params.frames(trial).rgb
            entry = self._build_masks(trial, source, np.asarray(idx, np.int64), npy, meta, 1)
        return entry

    def _build_masks(
        self,
        trial: TrialRecording,
        source: MaskSource,
        camera_frames: np.ndarray,
        npy: Path,
        meta: Path,
        frame_axes: int,
    ) -> CachedMasks:
        masks, rejected = _source_masks(trial, source, camera_frames)
        packed = np.packbits(masks, axis=-1)
        self.root.mkdir(parents=True, exist_ok=True)
        if camera_frames.size:
            _save_npy(npy, packed)
        atomic.write_json(
            meta,
            {
                "version": MASK_CACHE_VERSION,
                "trial_id": trial.meta.trial_id,
                "fingerprint": trial.fingerprint(),
                "source": source.key(),
                "shape": list(packed.shape),
                "width": trial.camera.width,
                "camera_frames": camera_frames.tolist(),
                "rejected": None if rejected is None else rejected.tolist(),
            },
        )
        entry = self._read_masks(npy, meta, frame_axes)
        if entry is None:  # pragma: no cover - only if the disk fails under us
            raise OSError(f"{npy}: cache entry cannot be read back after writing it")
        return entry

    def _read_masks(self, npy: Path, meta: Path, frame_axes: int) -> CachedMasks | None:
        data = _load_json(meta)
        if data is None or data.get("version") != MASK_CACHE_VERSION:
            return None
        try:
            shape = tuple(int(v) for v in data["shape"])
            width = int(data["width"])
            frames = np.asarray(data["camera_frames"], dtype=np.int64).reshape(shape[:frame_axes])
            if len(shape) != frame_axes + 2 or shape[-1] != (width + 7) // 8:
                return None
            flags = data.get("rejected")
            rejected = None
            if flags is not None:
                rejected = np.asarray(flags, dtype=bool).reshape(frames.shape)
            entry = CachedMasks(
                trial_id=str(data["trial_id"]),
                source=str(data["source"]["name"]),
                frames_path=npy if frames.size else None,
                shape=shape,
                width=width,
                camera_frames=frames,
                rejected=rejected,
            )
        except (KeyError, TypeError, ValueError, IndexError):
            return None
        if frames.size and not _map_ok(npy, shape):
            log.warning("cache entry %s is unreadable or has the wrong shape; rebuilding", npy)
            return None
        return entry
