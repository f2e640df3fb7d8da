"""The paper's preparation of the label timelines, as pure functions on label arrays.

Nothing here reads frames: given a trial's JOY/VEL labels (camera rate) it decides which camera
frames become classification sequences and windows.  The frame cache, the datasets and
:func:`walkintent.data.summary.summarize` all call the same functions, so the counts a summary
reports are exactly what the datasets contain.

The rules (the paper's, made precise):

* **Down-sampling.** The 30 Hz camera stream is used at 15 Hz by keeping every 2nd frame (camera
  frames 0, 2, 4 ...).  In general ``step = round(fps / target_fps)`` and ``fps`` must be an
  integer multiple of ``target_fps``.  A trial with per-frame timestamps (format 1.1) is
  down-sampled **by timestamp** instead (:func:`timestamp_selection`): the colour frame nearest
  each ``1 / target_fps`` tick from the first frame, within a tolerance; ticks without one are
  gaps, and no window or sequence is made across a gap (a :class:`FrameSelection` carries the
  tick of each kept frame so that windows can tell).
* **Action segments.** Each label timeline (JOY, VEL) is cut into runs of one class.  A circuit
  gives both the same run order (stop, walk, turn, walk, stop); the runs are paired in that order
  and an action segment spans the *later* of the two starts to the *earlier* of the two ends, i.e.
  the frames where both labels agree that the action is happening.  When the two run orders
  differ (a label flicker), each VEL run is paired with the same-class JOY run it overlaps most
  (runs without overlap give no segment).
* **Sequences.** From a segment the ``seq_len`` (40) frames centred in it are taken, away from
  both boundaries.  A segment shorter than ``seq_len`` gives no sequence and is counted in
  :attr:`TrialPlan.skipped`.
* **Balanced selection.** A trial contributes its turn and ONE of stop/walk, alternating over a
  participant's trials in ``trial_id`` order: for the j-th trial (0-based) ``j % 4`` = 0 → the
  initial stop, 1 → the walk before the turn, 2 → the final stop, 3 → the walk after the turn.
  With 24 trials per participant (12 right, 12 left turns) each class gets 12 sequences.
* **Windows.** A window is ``window`` (4) consecutive 15 Hz frames with stride 1, labelled with
  its sequence's class: 37 windows per 40-frame sequence.  For whole-trial simulation every window
  of the trial is used, labelled with the (snapped) JOY label of its last frame.
* **Snapping JOY to foot contacts.** The joystick observer reacts late or early; when foot
  contacts are known each JOY transition moves to the camera frame of the nearest contact
  (``sync_frame + round(time_s * fps)``) if that is within ``max_snap_s`` (0.5 s), else it stays.
  Transitions keep their order (a snap that would cross a neighbour is not applied).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from walkintent.data.schema import STOP, TURN_LEFT, TURN_RIGHT, WALK, FootContact
from walkintent.errors import ConfigError
from walkintent.timing import (
    BASE_TARGET_FPS,
    check_bridge_ticks,
    check_tolerance,
)
from walkintent.vocab import MASK_REJECTION_RULES

#: Circuit phases a trial can contribute, in time order.
PHASES: tuple[str, ...] = ("stop_initial", "walk_before", "turn", "walk_after", "stop_final")
#: The stop/walk phase of the j-th trial of a participant is ``ALTERNATION[j % 4]``.
ALTERNATION: tuple[str, ...] = ("stop_initial", "walk_before", "stop_final", "walk_after")


@dataclass(frozen=True)
class Run:
    """A maximal run ``[start, end)`` of one class in a label array."""

    label: int
    start: int
    end: int

    @property
    def length(self) -> int:
        return self.end - self.start


@dataclass(frozen=True)
class SequencePlan:
    """One selected classification sequence of a trial."""

    phase: str  # one of PHASES
    label: int  # class index
    start: int  # first frame, in target-rate (15 Hz) frame indices
    camera_frames: tuple[int, ...]  # the seq_len camera-rate frame indices to read
    #: positions (0 … seq_len − 1) of the frames that fill a bridged gap (the nearest frame
    #: stands in for a tick without one within the tolerance); () for most sequences
    filled: tuple[int, ...] = ()


#: Why a selected phase gave no sequence (:attr:`SkippedSequence.cause`).
SKIP_CAUSES = ("missing", "short", "gaps")


@dataclass(frozen=True)
class SkippedSequence:
    """A selected phase that gave no sequence.

    ``cause``: ``missing`` (the trial has no such phase), ``short`` (its action segment is
    shorter than seq_len) or ``gaps`` (the segment is long enough, but gaps of the 15 Hz
    selection that are too long to bridge leave no gap-free stretch of seq_len frames:
    ``length`` is then the longest stretch, ``segment`` the whole segment).
    """

    phase: str
    length: int  # segment length at the target rate (0 when the phase is missing)
    cause: str = ""
    segment: int = 0  # the whole segment's length (cause ``gaps``)

    def __post_init__(self) -> None:
        if not self.cause:  # entries written before the cause existed
            object.__setattr__(self, "cause", "missing" if self.length == 0 else "short")

    def label(self, turn_class: int) -> int:
        """The class this phase would have given (``turn_class``: the trial's turn)."""
        return phase_label(self.phase, turn_class)


def phase_label(phase: str, turn_class: int) -> int:
    """The class of a circuit phase (the turn's class is the trial's: right or left)."""
    if phase == "turn":
        return turn_class
    return STOP if phase.startswith("stop") else WALK


@dataclass(frozen=True)
class TrialPlan:
    """What one trial contributes to the classification datasets."""

    sequences: tuple[SequencePlan, ...]
    skipped: tuple[SkippedSequence, ...] = field(default=())


def downsample_step(fps: float, target_fps: float = 15.0, *, where: object = None) -> int:
    """Keep every ``step``-th camera frame; ``fps`` must be a multiple of ``target_fps``.

    ``where``: the file the camera rate comes from (``dataset.json``), named in the error.
    """
    at = "" if where is None else f"{where}: "
    if target_fps <= 0 or fps <= 0:
        raise ConfigError(f"{at}frame rates must be positive (fps={fps}, target_fps={target_fps})")
    step = round(fps / target_fps)
    if step < 1 or abs(step * target_fps - fps) > 1e-6 * fps:
        raise ConfigError(
            f"{at}camera rate {fps:g} fps is not a multiple of the target rate {target_fps:g} fps"
        )
    return step


def downsample_indices(
    n_frames: int, fps: float, target_fps: float = 15.0, *, where: object = None
) -> np.ndarray:
    """Camera frame indices kept at the target rate: 0, step, 2*step, ..."""
    return np.arange(0, n_frames, downsample_step(fps, target_fps, where=where), dtype=np.int64)


@dataclass(frozen=True)
class Gap:
    """A run of ``missing`` consecutive target-rate ticks with no frame within the tolerance.

    ``bridged``: the gap is at most the selection's bridge length and lies between two kept
    ticks, so its ticks were filled with the nearest frames (:attr:`FrameSelection.filled`) and
    windows and sequences run across it; an unbridged gap splits the stream.
    """

    first_tick: int  # tick number of the first missing tick (tick 0 = the first colour frame)
    missing: int  # how many ticks in a row
    time_s: float  # the first missing tick's time, on the timestamps' clock (s since sync)
    bridged: bool = False


@dataclass(frozen=True)
class FrameSelection:
    """The target-rate (15 Hz) frames of one trial: which colour (and depth) frame each kept
    tick uses, and the tick it belongs to.

    Without timestamps every tick is kept and ``rgb`` is camera frames 0, step, 2·step …;
    ``ticks[i + 1] - ticks[i] > 1`` marks a gap between kept frames ``i`` and ``i + 1`` (an
    unbridged one: the ticks of a bridged gap are kept, with ``filled`` set).
    """

    rgb: np.ndarray  # int64 [K] colour (camera) frame of each kept tick
    depth: np.ndarray  # int64 [K] depth-stream frame of each kept tick
    ticks: np.ndarray  # int64 [K] tick number of each kept frame, increasing
    gaps: tuple[Gap, ...] = ()  # every run of missing ticks, bridged or not, in order
    target_fps: float = 15.0
    by_timestamp: bool = False
    #: bool [K]: the tick had no frame within the tolerance and lies in a bridged gap, so it
    #: holds the nearest frame instead (None: no tick filled)
    filled: np.ndarray | None = None

    @property
    def n_ticks(self) -> int:
        """Ticks from the first to the last kept one, missing ticks included."""
        return int(self.ticks[-1]) + 1 if self.ticks.size else 0

    @property
    def missing_ticks(self) -> int:
        """Ticks without a frame within the tolerance (filled ones included)."""
        return sum(g.missing for g in self.gaps)

    @property
    def filled_ticks(self) -> int:
        """Ticks of bridged gaps, which hold the nearest frame."""
        return sum(g.missing for g in self.gaps if g.bridged)

    @property
    def splitting_gaps(self) -> tuple[Gap, ...]:
        """The gaps too long to bridge: no window or sequence spans them."""
        return tuple(g for g in self.gaps if not g.bridged)

    def gap_seconds(self, gap: Gap) -> float:
        """How long a gap lasts: its missing ticks × the tick period."""
        return gap.missing / self.target_fps

    def breaks(self) -> np.ndarray:
        """Kept-frame index of the first frame after each gap (int64, increasing)."""
        return np.flatnonzero(np.diff(self.ticks) > 1).astype(np.int64) + 1

    def stretches(self) -> list[tuple[int, int]]:
        """Gap-free ``[start, end)`` runs of kept frames, in order."""
        edges = [0, *self.breaks().tolist(), len(self.ticks)]
        return [(a, b) for a, b in zip(edges[:-1], edges[1:], strict=True) if b > a]


def uniform_selection(
    n_frames: int, fps: float, target_fps: float = 15.0, *, where: object = None
) -> FrameSelection:
    """Version 1.0's rule as a selection: camera frames 0, step, 2·step …, no gaps."""
    idx = downsample_indices(n_frames, fps, target_fps, where=where)
    return FrameSelection(idx, idx, np.arange(len(idx), dtype=np.int64), (), target_fps)


#: Version of the timing rule (tolerance default, one frame per tick, bridging): part of the
#: cache key of every trial with timestamps, so entries of an older rule are rebuilt.
TIMING_RULE_VERSION = 2


def default_tolerance(fps: float, target_fps: float = BASE_TARGET_FPS) -> float:
    """One camera period (1/30 s at 30 fps), so that the neighbour of a dropped tick frame
    stands in for it; half a period when the camera runs at the target rate (15 fps: the
    neighbour is the next tick's own frame, and a stand-in would be a duplicate)."""
    return 1.0 / fps if fps >= 2 * target_fps - 1e-6 else 0.5 / fps


def nearest_frames(timestamps: np.ndarray, times: np.ndarray) -> np.ndarray:
    """Index of the frame whose timestamp is nearest each of ``times`` (the earlier one on a
    tie); ``timestamps`` strictly increasing."""
    times = np.asarray(times, dtype=np.float64)
    if len(timestamps) == 1:
        return np.zeros(len(times), dtype=np.int64)
    right = np.searchsorted(timestamps, times, side="left").clip(1, len(timestamps) - 1)
    left = right - 1
    take_right = (timestamps[right] - times) < (times - timestamps[left])
    return np.where(take_right, right, left).astype(np.int64)


#: Slack on the tolerance for float rounding of ``t0 + k / target_fps``.
TIME_EPS = _EPS = 1e-9


def assign_frames(
    stamps: np.ndarray, ticks_t: np.ndarray, tolerance_s: float
) -> tuple[np.ndarray, ...]:
    """Each tick's nearest frame of one stream and whether it is within the tolerance, each
    frame serving one tick at most.

    Returns ``(frame, ok)``.  With a tolerance of half a tick or more, one frame can be the
    nearest of two neighbouring ticks (both of their own frames dropped): the nearer tick keeps
    it (the earlier on a tie) and the other takes its frame on the far side when that is within
    the tolerance and free, else it is missing.
    """
    frame = nearest_frames(stamps, ticks_t)
    dist = np.abs(stamps[frame] - ticks_t)
    ok = dist <= tolerance_s + _EPS
    shared = np.flatnonzero(ok[1:] & ok[:-1] & (frame[1:] == frame[:-1]))
    for k in shared.tolist():  # ticks k and k + 1 want the same frame (rare)
        if not (ok[k] and ok[k + 1] and frame[k] == frame[k + 1]):
            continue  # already resolved by the previous pair
        loser, step = (k, -1) if dist[k] > dist[k + 1] else (k + 1, 1)
        alt = int(frame[loser]) + step
        neighbour = loser + step  # the tick on the far side, which may hold ``alt``
        free = not (0 <= neighbour < len(frame) and ok[neighbour] and frame[neighbour] == alt)
        if (
            0 <= alt < len(stamps)
            and free
            and abs(stamps[alt] - ticks_t[loser]) <= tolerance_s + _EPS
        ):
            frame[loser] = alt
        else:
            ok[loser] = False
    return frame, ok


def last_tick_slack(tolerance_s: float, target_fps: float) -> float:
    """How far past the last colour frame a tick may lie: the tolerance, but at most a quarter
    tick (half a camera period at 30 fps), so a trial never gains a tick after its end that
    only a stand-in could fill."""
    return min(tolerance_s, 0.25 / target_fps)


def tick_times(rgb_t: np.ndarray, target_fps: float, tolerance_s: float) -> np.ndarray:
    """The ticks ``t0 + k / target_fps`` from the first colour frame to the last (+ slack)."""
    t0 = float(rgb_t[0])
    end = float(rgb_t[-1]) + last_tick_slack(tolerance_s, target_fps)
    n_ticks = int(np.floor((end - t0) * target_fps + _EPS)) + 1
    return t0 + np.arange(n_ticks, dtype=np.float64) / target_fps


def timestamp_selection(
    rgb_timestamps: np.ndarray,
    depth_timestamps: np.ndarray | None = None,
    target_fps: float = 15.0,
    tolerance_s: float = 1.0 / 30.0,
    bridge_ticks: int = 0,
) -> FrameSelection:
    """Down-sample by timestamp: ticks ``t0 + k / target_fps`` from the first colour frame's
    time ``t0`` up to the last colour frame (+ :func:`last_tick_slack`); each tick takes the
    colour frame nearest it, and the depth frame nearest the same tick, when both lie within
    ``tolerance_s`` (each frame serving one tick at most); a tick without them is missing, and
    runs of missing ticks are the selection's gaps.

    ``bridge_ticks``: a gap of at most this many ticks between two kept ticks is bridged: its
    ticks take the nearest colour (and depth) frame whatever the distance, are kept with
    :attr:`FrameSelection.filled` set, and no window or sequence is split there.
    """
    check_tolerance(tolerance_s, target_fps)
    check_bridge_ticks(bridge_ticks)
    rgb_t = np.asarray(rgb_timestamps, dtype=np.float64)
    if rgb_t.ndim != 1 or rgb_t.size == 0:
        raise ValueError("rgb_timestamps must be a non-empty 1-D array")
    ticks_t = tick_times(rgb_t, target_fps, tolerance_s)
    n_ticks = len(ticks_t)
    rgb, ok = assign_frames(rgb_t, ticks_t, tolerance_s)
    if depth_timestamps is None:
        depth = rgb
    else:
        depth_t = np.asarray(depth_timestamps, dtype=np.float64)
        depth, depth_ok = assign_frames(depth_t, ticks_t, tolerance_s)
        ok &= depth_ok
    filled = np.zeros(n_ticks, dtype=bool)
    gaps = []
    missing = np.flatnonzero(~ok)
    if missing.size:
        cuts = np.flatnonzero(np.diff(missing) > 1) + 1
        for run in np.split(missing, cuts):
            first, last = int(run[0]), int(run[-1])
            inside = first > 0 and last < n_ticks - 1  # kept ticks on both sides
            bridged = inside and len(run) <= bridge_ticks
            if bridged:
                filled[run] = True
            gaps.append(Gap(first, len(run), float(ticks_t[first]), bridged))
    if filled.any():  # the nearest frames, whatever the tolerance (ticks of bridged gaps)
        rgb = np.where(filled, nearest_frames(rgb_t, ticks_t), rgb)
        if depth_timestamps is not None:
            depth = np.where(filled, nearest_frames(depth_t, ticks_t), depth)
        else:
            depth = rgb
    kept = np.flatnonzero(ok | filled).astype(np.int64)
    return FrameSelection(
        rgb=rgb[kept],
        depth=depth[kept],
        ticks=kept,
        gaps=tuple(gaps),
        target_fps=target_fps,
        by_timestamp=True,
        filled=filled[kept] if filled.any() else None,
    )


def dropped_frames(timestamps: np.ndarray, fps: float) -> int:
    """Frames a stream at nominal ``fps`` lost, from its timestamps: each interval between two
    frames counts ``round(interval × fps) − 1`` missing frames."""
    times = np.asarray(timestamps, dtype=np.float64)
    if times.size < 2:
        return 0
    return int(np.clip(np.round(np.diff(times) * fps) - 1, 0, None).sum())


def label_runs(labels: np.ndarray) -> list[Run]:
    """Maximal runs of equal labels, in order."""
    labels = np.asarray(labels)
    if labels.size == 0:
        return []
    cuts = np.flatnonzero(labels[1:] != labels[:-1]) + 1
    starts = np.concatenate([[0], cuts])
    ends = np.concatenate([cuts, [labels.size]])
    return [Run(int(labels[s]), int(s), int(e)) for s, e in zip(starts, ends, strict=True)]


def action_segments(joy: np.ndarray, vel: np.ndarray) -> list[Run]:
    """Segments where JOY and VEL agree on the action (see the module docstring).

    Returns runs in time order; a paired JOY/VEL run that does not overlap gives no segment.
    """
    joy_runs, vel_runs = label_runs(joy), label_runs(vel)
    joy_cls = [r.label for r in joy_runs]
    vel_cls = [r.label for r in vel_runs]
    if joy_cls == vel_cls:
        pairs = list(zip(joy_runs, vel_runs, strict=True))
    else:  # a flicker in one timeline: pair each VEL run with the JOY run it overlaps most
        pairs = []
        for v in vel_runs:
            best = max(
                (j for j in joy_runs if j.label == v.label),
                key=lambda j: min(j.end, v.end) - max(j.start, v.start),
                default=None,
            )
            if best is not None:
                pairs.append((best, v))
    segments = []
    for j, v in pairs:
        start, end = max(j.start, v.start), min(j.end, v.end)
        if end > start:
            segments.append(Run(j.label, start, end))
    return segments


def circuit_phases(segments: Sequence[Run]) -> dict[str, Run]:
    """Name the segments of a circuit: initial stop, walk before, turn, walk after, final stop.

    The turn is the longest turn-class segment; the walks are the nearest walk segments on either
    side of it; the stops are the first stop before and the last stop after it.  Phases that the
    trial lacks are absent from the result.
    """
    turns = [i for i, s in enumerate(segments) if s.label in (TURN_RIGHT, TURN_LEFT)]
    if not turns:
        stops = [s for s in segments if s.label == STOP]
        walks = [s for s in segments if s.label == WALK]
        out: dict[str, Run] = {}
        if stops:
            out["stop_initial"] = stops[0]
        if len(stops) > 1:
            out["stop_final"] = stops[-1]
        if walks:
            out["walk_before"] = walks[0]
        return out
    t = max(turns, key=lambda i: (segments[i].length, -i))
    before, after = segments[:t], segments[t + 1 :]
    out = {"turn": segments[t]}
    stops_before = [s for s in before if s.label == STOP]
    walks_before = [s for s in before if s.label == WALK]
    stops_after = [s for s in after if s.label == STOP]
    walks_after = [s for s in after if s.label == WALK]
    if stops_before:
        out["stop_initial"] = stops_before[0]
    if walks_before:
        out["walk_before"] = walks_before[-1]
    if walks_after:
        out["walk_after"] = walks_after[0]
    if stops_after:
        out["stop_final"] = stops_after[-1]
    return out


def centred_start(segment: Run, seq_len: int) -> int | None:
    """Start of the ``seq_len`` frames centred in ``segment``, or None when it is too short."""
    if segment.length < seq_len:
        return None
    return segment.start + (segment.length - seq_len) // 2


def selected_phases(position: int) -> tuple[str, str]:
    """The two phases the ``position``-th trial (0-based, per participant) contributes."""
    if position < 0:
        raise ValueError("trial position must be >= 0")
    return ("turn", ALTERNATION[position % 4])


def plan_trial(
    joy: np.ndarray,
    vel: np.ndarray,
    fps: float,
    position: int,
    *,
    target_fps: float = 15.0,
    seq_len: int = 40,
    where: object = None,
    selection: FrameSelection | None = None,
) -> TrialPlan:
    """The classification sequences of one trial, from its camera-rate labels only (``where``:
    the file the camera rate comes from, named in an error).

    ``selection``: the trial's target-rate frames when it has timestamps
    (:func:`timestamp_selection`); the labels are then those of the chosen colour frames, and a
    sequence is centred in the longest gap-free stretch of its segment.  None: every
    ``fps / target_fps``-th frame (version 1.0).
    """
    filled = None
    if selection is None:
        idx = downsample_indices(len(joy), fps, target_fps, where=where)
        stretches = None
    else:
        idx = selection.rgb
        stretches = selection.stretches() if selection.splitting_gaps else None
        filled = selection.filled
    joy_t, vel_t = np.asarray(joy)[idx], np.asarray(vel)[idx]
    phases = circuit_phases(action_segments(joy_t, vel_t))
    wanted = set(selected_phases(position))
    sequences, skipped = [], []
    for phase in PHASES:  # time order
        if phase not in wanted:
            continue
        seg = phases.get(phase)
        if seg is None:
            skipped.append(SkippedSequence(phase, 0, "missing"))
            continue
        whole = seg
        if stretches is not None:
            seg = _longest_gap_free(seg, stretches)
        start = centred_start(seg, seq_len)
        if start is None:
            span = whole.length  # the segment's length in ticks, its missing ones included
            if selection is not None and whole.length:
                span = int(selection.ticks[whole.end - 1] - selection.ticks[whole.start]) + 1
            cause = "short" if span < seq_len else "gaps"
            skipped.append(SkippedSequence(phase, seg.length, cause, span))
            continue
        cam = tuple(int(i) for i in idx[start : start + seq_len])
        stand_ins = ()
        if filled is not None:
            stand_ins = tuple(int(i) for i in np.flatnonzero(filled[start : start + seq_len]))
        sequences.append(SequencePlan(phase, seg.label, start, cam, stand_ins))
    return TrialPlan(tuple(sequences), tuple(skipped))


def _longest_gap_free(segment: Run, stretches: Sequence[tuple[int, int]]) -> Run:
    """The longest part of ``segment`` inside one gap-free stretch (the earliest on a tie)."""
    best = Run(segment.label, segment.start, segment.start)
    for a, b in stretches:
        lo, hi = max(a, segment.start), min(b, segment.end)
        if hi - lo > best.length:
            best = Run(segment.label, lo, hi)
    return best


def participant_positions(trials: Sequence[tuple[str, int]]) -> dict[str, int]:
    """Map trial_id -> its 0-based position among its participant's trials (trial_id order)."""
    by_participant: dict[int, list[str]] = {}
    for trial_id, participant in trials:
        by_participant.setdefault(participant, []).append(trial_id)
    out: dict[str, int] = {}
    for ids in by_participant.values():
        for j, trial_id in enumerate(sorted(ids)):
            out[trial_id] = j
    return out


def windows_per_sequence(seq_len: int = 40, window: int = 4) -> int:
    """Number of stride-1 windows in a sequence (37 for the paper)."""
    return max(0, seq_len - window + 1)


#: How a rejected mask frame shrinks the segmentation set: ``sequence`` removes its whole
#: 40-frame sequence (the paper's counts, 13209 / 1295 / 4736 = 357 / 35 / 128 sequences x 37
#: windows), ``window`` only the windows that contain it (the project's rule before issue 23).


def check_mask_rejection(rule: str) -> str:
    if rule not in MASK_REJECTION_RULES:
        known = ", ".join(MASK_REJECTION_RULES)
        raise ConfigError(f"unknown mask rejection rule {rule!r}; expected one of {known}")
    return rule


def kept_window_starts(
    rejected: np.ndarray | None, seq_len: int = 40, window: int = 4, rule: str = "sequence"
) -> list[int]:
    """Starts of a sequence's stride-1 windows kept for segmentation.

    ``rejected`` is the sequence's per-frame flag (bool ``[seq_len]``, from a mask source that
    rejects corrupted frames) or None (every window kept).  ``rule`` (see
    :data:`MASK_REJECTION_RULES`): ``sequence`` keeps no window of a sequence with a rejected
    frame, ``window`` keeps the windows without one.  The segmentation datasets and the data
    summary both count with this, so their numbers agree.
    """
    check_mask_rejection(rule)
    starts = range(windows_per_sequence(seq_len, window))
    if rejected is None:
        return list(starts)
    if rule == "sequence":
        return [] if np.asarray(rejected).any() else list(starts)
    return [w for w in starts if not rejected[w : w + window].any()]


def trial_window_ends(
    n_target_frames: int, window: int = 4, ticks: np.ndarray | None = None
) -> np.ndarray:
    """Target-rate index of the last frame of every stride-1 window of a whole trial.

    ``ticks``: the tick of each target-rate frame (:attr:`FrameSelection.ticks`) when the trial
    was selected by timestamp; a window whose frames are not consecutive ticks spans a gap and
    is left out.
    """
    ends = np.arange(window - 1, n_target_frames, dtype=np.int64)
    if ticks is None or ends.size == 0:
        return ends
    ticks = np.asarray(ticks, dtype=np.int64)
    return ends[ticks[ends] - ticks[ends - window + 1] == window - 1]


def contact_frames(
    contacts: Sequence[FootContact],
    sync_frame: int,
    fps: float,
    events: Sequence[str] | None = None,
    timestamps: np.ndarray | None = None,
) -> np.ndarray:
    """Camera frame of each contact event: ``sync_frame + round(time_s * fps)``, or with the
    colour frames' ``timestamps`` (format 1.1) the frame nearest ``time_s``."""
    chosen = [c.time_s for c in contacts if events is None or c.event in events]
    if timestamps is not None:
        times = np.asarray(timestamps, dtype=np.float64)
        return np.sort(nearest_frames(times, np.asarray(chosen, dtype=np.float64)))
    frames = [sync_frame + round(t * fps) for t in chosen]
    return np.asarray(sorted(frames), dtype=np.int64)


def snap_labels(
    joy: np.ndarray,
    contacts: Sequence[FootContact] | None,
    sync_frame: int,
    fps: float,
    max_snap_s: float = 0.5,
    events: Sequence[str] | None = None,
    timestamps: np.ndarray | None = None,
) -> np.ndarray:
    """JOY labels (camera rate) with each transition moved to the nearest foot contact.

    A transition moves only when a contact lies within ``max_snap_s`` and the move keeps it
    strictly between the previous (already snapped) and next transitions; otherwise it stays.
    ``timestamps``: the colour frames' times (format 1.1): contacts are placed on the nearest
    frame and the distance is measured in seconds, so dropped frames do not shift them.
    """
    joy = np.asarray(joy)
    if not contacts or joy.size < 2:
        return joy.copy()
    cf = contact_frames(contacts, sync_frame, fps, events, timestamps)
    cf = cf[(cf >= 1) & (cf <= joy.size - 1)]
    runs = label_runs(joy)
    bounds = [r.start for r in runs[1:]]  # transition frames
    if cf.size == 0 or not bounds:
        return joy.copy()
    max_d = max_snap_s * fps
    new: list[int] = []
    for k, b in enumerate(bounds):
        if timestamps is None:
            nearest = int(cf[np.argmin(np.abs(cf - b))])
        else:
            nearest = int(cf[np.argmin(np.abs(timestamps[cf] - timestamps[b]))])
        lo = new[-1] if new else 0
        hi = bounds[k + 1] if k + 1 < len(bounds) else joy.size
        if timestamps is None:
            near = abs(nearest - b) <= max_d
        else:
            near = abs(float(timestamps[nearest]) - float(timestamps[b])) <= max_snap_s + _EPS
        new.append(nearest if near and lo < nearest < hi else b)
    out = np.empty_like(joy)
    edges = [0, *new, joy.size]
    for r, s, e in zip(runs, edges[:-1], edges[1:], strict=True):
        out[s:e] = r.label
    return out
