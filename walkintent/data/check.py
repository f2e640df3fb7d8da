"""``walkintent data check``: read every file and every frame of a dataset, report every problem.

Opening a dataset stops at its first problem and reads no frame; a lab exporting hundreds of
trials wants the whole list before a long preparation.  The dataset-level files
(``dataset.json``, ``participants.csv``) still stop the check (nothing can be read without
them); past them each trial is checked on its own (``trial.json``, ``labels.csv``,
``contacts.csv``, every RGB, depth and silhouette frame), so that one broken trial does not hide
the others, and each problem names its file.

Format 1.1: the timestamp files are checked like the labels (one per frame, finite, strictly
increasing; the depth stream's frame count is its timestamps' count), and each trial with
timestamps gets a :class:`TrialTiming` line: frames dropped per stream (from the intervals) and
the gaps the 15 Hz selection by timestamp finds with the default tolerance and bridge
(:func:`~walkintent.data.sequences.timestamp_selection`): those bridged with the nearest
frames, and those that split (no window is made across them); then the candidate sequences
each class lost to gaps, the trials planned as the preparation plans them.
Drops and gaps are facts about the recording, not problems: they do not fail the check.  A
camera whose depth is not registered to colour gets a warning (depth-based leg masks assume
registered depth).
"""

from __future__ import annotations

from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from walkintent.data import frames as frame_io
from walkintent.data.cache import PrepParams
from walkintent.data.coverage import TrialSequences, lost_to_gaps
from walkintent.data.format import (
    contacts_path,
    frame_source,
    read_contacts,
    read_dataset_info,
    read_labels,
    read_timestamps,
    read_trial_meta,
    silhouette_path,
    timestamps_path,
    trial_folders,
)
from walkintent.data.schema import FORMAT_VERSION_1_1, CameraInfo, DatasetInfo, TrialMeta
from walkintent.data.sequences import (
    FrameSelection,
    dropped_frames,
    participant_positions,
    plan_trial,
    timestamp_selection,
)
from walkintent.errors import RecordingFormatError
from walkintent.timing import BASE_TARGET_FPS

#: Bad frames of one PNG folder reported one by one; the rest are counted in one more line.
MAX_FRAME_PROBLEMS = 5
STREAMS = ("rgb", "depth", "silhouette")


@dataclass(frozen=True)
class Problem:
    path: Path
    problem: str

    @classmethod
    def of(cls, error: RecordingFormatError) -> Problem:
        return cls(error.path, error.problem)

    def __str__(self) -> str:
        return f"{self.path}: {self.problem}"

    def to_dict(self) -> dict[str, str]:
        return {"path": str(self.path), "problem": self.problem}


@dataclass(frozen=True)
class TrialTiming:
    """The timestamps of one format-1.1 trial: frames, drops and the 15 Hz selection's gaps."""

    path: Path  # the trial folder
    rgb_frames: int
    rgb_dropped: int
    depth_frames: int | None  # None without depth timestamps
    depth_dropped: int | None
    ticks: int  # 15 Hz ticks from the first to the last kept frame
    missing_ticks: int
    gaps: tuple[tuple[float, int], ...]  # (time_s of the first missing tick, ticks missing)
    tolerance_s: float
    bridge_ticks: int = 0
    filled_ticks: int = 0  # ticks of bridged gaps (filled with the nearest frame)
    #: the gaps longer than ``bridge_ticks`` (they split sequences and windows)
    splitting: tuple[tuple[float, int], ...] = ()

    def __str__(self) -> str:
        depth = ""
        if self.depth_frames is not None:
            depth = f", depth {self.depth_frames} frames ({self.depth_dropped} dropped)"
        where = ", ".join(
            f"{t:.3f} s ({n} tick{'s' if n > 1 else ''})" for t, n in self.splitting[:5]
        )
        more = f" and {len(self.splitting) - 5} more" if len(self.splitting) > 5 else ""
        bridged = len(self.gaps) - len(self.splitting)
        gaps = f"; {bridged} gap(s) bridged ({self.filled_ticks} tick(s) filled)" if bridged else ""
        gaps += f"; gaps at {where}{more}" if self.splitting else "; no gap splits"
        return (
            f"{self.path}: colour {self.rgb_frames} frames ({self.rgb_dropped} dropped){depth}; "
            f"{self.missing_ticks} of {self.ticks} ticks at {BASE_TARGET_FPS:g} Hz missing "
            f"(tolerance {self.tolerance_s * 1e3:.1f} ms, bridge {self.bridge_ticks} ticks){gaps}"
        )

    def to_dict(self) -> dict[str, Any]:
        return {
            "path": str(self.path),
            "rgb_frames": self.rgb_frames,
            "rgb_dropped": self.rgb_dropped,
            "depth_frames": self.depth_frames,
            "depth_dropped": self.depth_dropped,
            "ticks": self.ticks,
            "missing_ticks": self.missing_ticks,
            "gaps": [{"time_s": t, "missing_ticks": n} for t, n in self.gaps],
            "tolerance_s": self.tolerance_s,
            "bridge_ticks": self.bridge_ticks,
            "filled_ticks": self.filled_ticks,
            "splitting_gaps": [{"time_s": t, "missing_ticks": n} for t, n in self.splitting],
        }


@dataclass
class CheckReport:
    """What :func:`check_dataset` found: trials checked, frames read per stream, problems;
    warnings and the timestamps of format-1.1 trials (neither fails the check)."""

    root: Path
    trials: int = 0
    frames: dict[str, int] = field(default_factory=lambda: dict.fromkeys(STREAMS, 0))
    problems: list[Problem] = field(default_factory=list)
    warnings: list[Problem] = field(default_factory=list)
    timing: list[TrialTiming] = field(default_factory=list)
    #: per class, the candidate sequences (the preparation's, default split-free plan) that
    #: gaps too long to bridge took away; and which trial lost which phase
    lost_to_gaps: dict[str, int] = field(default_factory=dict)
    lost_phases: list[tuple[str, str]] = field(default_factory=list)
    _timed: list[tuple[TrialMeta, np.ndarray, np.ndarray, FrameSelection]] = field(
        default_factory=list, repr=False
    )
    _order: list[tuple[str, int]] = field(default_factory=list, repr=False)

    @property
    def ok(self) -> bool:
        return not self.problems

    def notes(self) -> list[str]:
        """Human lines for the warnings, the trials whose timestamps show drops or gaps, and
        the candidate sequences lost to gaps."""
        lines = [f"warning: {w}" for w in self.warnings]
        lines += [str(t) for t in self.timing if t.rgb_dropped or t.depth_dropped or t.gaps]
        if self.timing:
            lost = ", ".join(f"{name} {n}" for name, n in self.lost_to_gaps.items())
            where = ", ".join(f"{t} ({p})" for t, p in self.lost_phases[:8])
            more = f" and {len(self.lost_phases) - 8} more" if len(self.lost_phases) > 8 else ""
            lines.append(
                f"candidate sequences lost to gaps: {lost}" + (f": {where}{more}" if where else "")
            )
        return lines

    def to_dict(self) -> dict[str, Any]:
        return {
            "ok": self.ok,
            "dataset": str(self.root),
            "trials": self.trials,
            "frames": dict(self.frames),
            "problems": [p.to_dict() for p in self.problems],
            "warnings": [w.to_dict() for w in self.warnings],
            "timestamps": [t.to_dict() for t in self.timing],
            "lost_to_gaps": dict(self.lost_to_gaps),
            "lost_phases": [{"trial": t, "phase": p} for t, p in self.lost_phases],
        }

    def count_lost(self, params: PrepParams, fps: float) -> None:
        """Plan the trials with timestamps as the preparation does (their position among their
        participant's trials picks the phases) and count what gaps took away."""
        positions = participant_positions(self._order)
        given = []
        for meta, joy, vel, selection in self._timed:
            plan = plan_trial(
                joy, vel, fps, positions[meta.trial_id], target_fps=params.target_fps,
                seq_len=params.seq_len, selection=selection,
            )  # fmt: skip
            given.append(TrialSequences(
                meta.trial_id, meta.circuit.turn_class, tuple(q.label for q in plan.sequences),
                plan.skipped,
            ))  # fmt: skip
            self.lost_phases += [
                (meta.trial_id, s.phase) for s in plan.skipped if s.cause == "gaps"
            ]
        self.lost_to_gaps = lost_to_gaps(given)


def check_dataset(
    root: str | Path,
    progress: Callable[[list[Path]], Iterable[Path]] | None = None,
) -> CheckReport:
    """Check the dataset at ``root`` end to end (module docstring).

    Raises :class:`RecordingFormatError` for a dataset-level problem; every trial-level problem
    is in the report.  ``progress``, when given, wraps the list of trial folders (e.g.
    ``rich.progress.track``).
    """
    root = Path(root)
    if not root.is_dir():
        raise RecordingFormatError(root, "dataset folder does not exist")
    info = read_dataset_info(root)
    folders = trial_folders(root)
    report = CheckReport(root=root)
    if not info.camera.depth_registered:
        extrinsics = (
            "its extrinsics are given (camera.depth_to_colour), but walkintent does not register "
            "depth itself"
            if info.camera.depth_to_colour is not None
            else "and no extrinsics are given (camera.depth_to_colour)"
        )
        report.warnings.append(
            Problem(
                root / "dataset.json",
                f"depth is not registered to colour (camera.depth_registered false); {extrinsics}:"
                " depth-based leg masks will not line up with the colour frames",
            )
        )
    seen: dict[str, Path] = {}
    for folder in progress(folders) if progress is not None else folders:
        report.trials += 1
        trial_id = check_trial(folder, info, report)
        if trial_id is None:
            continue
        if trial_id in seen:
            report.problems.append(
                Problem(folder / "trial.json", f"trial_id {trial_id!r} repeats {seen[trial_id]}")
            )
        seen.setdefault(trial_id, folder)
    report.count_lost(PrepParams(), info.camera.fps)
    return report


def check_trial(folder: Path, info: DatasetInfo, report: CheckReport) -> str | None:
    """Check one trial folder into ``report``; its trial_id, or None when trial.json is bad."""
    try:
        meta, data = read_trial_meta(folder, {p.id for p in info.participants})
    except RecordingFormatError as error:
        report.problems.append(Problem.of(error))
        return None
    camera = info.camera

    def attempt(step: Callable[[], object]) -> Any:
        try:
            return step()
        except RecordingFormatError as error:
            report.problems.append(Problem.of(error))
            return None

    if data.get("format_version") == FORMAT_VERSION_1_1 != info.format_version:
        report.problems.append(
            Problem(
                folder / "trial.json",
                f"is a format 1.1 trial but dataset.json says format_version "
                f'{info.format_version!r} (set it to "1.1")',
            )
        )
    labels = attempt(lambda: read_labels(folder / "labels.csv", meta.n_frames))
    report._order.append((meta.trial_id, meta.participant))
    rgb_file = timestamps_path(folder, data, "rgb_timestamps")
    depth_file = timestamps_path(folder, data, "depth_timestamps")
    rgb_times = (
        None if rgb_file is None else attempt(lambda: read_timestamps(rgb_file, meta.n_frames))
    )
    depth_times = None if depth_file is None else attempt(lambda: read_timestamps(depth_file))
    if rgb_times is not None:
        timing, selection = _timing(folder, rgb_times, depth_times, camera.fps)
        report.timing.append(timing)
        if labels is not None:
            report._timed.append((meta, labels[0], labels[1], selection))

    def contacts() -> None:
        path = contacts_path(folder, data)
        if path is not None:
            read_contacts(path, meta, camera.fps, rgb_times)

    if rgb_file is None or rgb_times is not None:  # contacts need the colour times when named
        attempt(contacts)
    for key, default in (("rgb", "rgb.mp4"), ("depth", "depth.npz")):
        try:
            source = frame_source(folder, data, key, default)
        except RecordingFormatError as error:
            report.problems.append(Problem.of(error))
            continue
        if key == "depth" and depth_file is not None:
            if depth_times is None:  # its count is unknown: the timestamps' problem is listed
                continue
            _check_stream(key, source, meta, camera, report, len(depth_times), depth_file.name)
        else:
            _check_stream(key, source, meta, camera, report)

    def silhouettes() -> None:
        path = silhouette_path(folder, data)
        if path is not None:
            _check_stream("silhouette", path, meta, camera, report)

    attempt(silhouettes)
    return meta.trial_id


def _timing(
    folder: Path, rgb_times: np.ndarray, depth_times: np.ndarray | None, fps: float
) -> tuple[TrialTiming, FrameSelection]:
    """The trial's timing line and its 15 Hz selection under the default preparation."""
    params = PrepParams()
    tolerance = params.tolerance_for(fps)
    selection = timestamp_selection(
        rgb_times, depth_times, BASE_TARGET_FPS, tolerance, params.bridge_ticks
    )
    timing = TrialTiming(
        path=folder,
        rgb_frames=len(rgb_times),
        rgb_dropped=dropped_frames(rgb_times, fps),
        depth_frames=None if depth_times is None else len(depth_times),
        depth_dropped=None if depth_times is None else dropped_frames(depth_times, fps),
        ticks=selection.n_ticks,
        missing_ticks=selection.missing_ticks,
        gaps=tuple((g.time_s, g.missing) for g in selection.gaps),
        tolerance_s=tolerance,
        bridge_ticks=params.bridge_ticks,
        filled_ticks=selection.filled_ticks,
        splitting=tuple((g.time_s, g.missing) for g in selection.splitting_gaps),
    )
    return timing, selection


def _check_stream(
    key: str,
    source: Path,
    meta: TrialMeta,
    camera: CameraInfo,
    report: CheckReport,
    n_frames: int | None = None,
    count_from: str | None = None,
) -> None:
    """Read every frame of one stream, counting them into ``report.frames[key]``
    (``n_frames``: the stream's frame count when ``count_from``, a timestamps file, sets it)."""
    n = meta.n_frames if n_frames is None else n_frames
    try:
        if source.is_dir():
            _check_png_folder(key, source, n, camera, report, count_from)
        elif key == "rgb":
            for _ in frame_io.iter_video(source, n, camera):
                report.frames[key] += 1
        else:
            if key == "depth":
                dtype, shape = np.uint16, (camera.height, camera.width)
            else:
                dtype, shape = np.uint8, (camera.height, (camera.width + 7) // 8)
            for chunk in frame_io.iter_npz_frames(source, key, dtype, shape, n, 64, count_from):
                report.frames[key] += len(chunk)
    except RecordingFormatError as error:
        report.problems.append(Problem.of(error))


def _check_png_folder(
    key: str,
    folder: Path,
    n_frames: int,
    camera: CameraInfo,
    report: CheckReport,
    count_from: str | None = None,
) -> None:
    try:
        frame_io.check_png_names(folder, n_frames, count_from)
    except RecordingFormatError as error:
        report.problems.append(Problem.of(error))
    bad: list[RecordingFormatError] = []
    for index in range(n_frames):
        file = folder / frame_io.frame_file_name(index)
        try:
            frame_io.read_png_frame(file, camera, depth=key == "depth")
        except RecordingFormatError as error:
            bad.append(error)
            continue
        report.frames[key] += 1
    report.problems.extend(Problem.of(e) for e in bad[:MAX_FRAME_PROBLEMS])
    if len(bad) > MAX_FRAME_PROBLEMS:
        report.problems.append(
            Problem(folder, f"{len(bad) - MAX_FRAME_PROBLEMS} more bad {key} frames")
        )
