"""``walkintent data check``: read every file and every frame of a dataset, report every problem.

Opening a dataset stops at its first problem and reads no frame; a lab exporting hundreds of
trials wants the whole list before a long preparation.  The dataset-level files
(``dataset.json``, ``participants.csv``) still stop the check (nothing can be read without
them); past them each trial is checked on its own (``trial.json``, ``labels.csv``,
``contacts.csv``, every RGB, depth and silhouette frame), so that one broken trial does not hide
the others, and each problem names its file.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from walkintent.data import frames as frame_io
from walkintent.data.format import (
    contacts_path,
    frame_source,
    read_contacts,
    read_dataset_info,
    read_labels,
    read_trial_meta,
    silhouette_path,
    trial_folders,
)
from walkintent.data.schema import CameraInfo, DatasetInfo, TrialMeta
from walkintent.errors import RecordingFormatError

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


@dataclass
class CheckReport:
    """What :func:`check_dataset` found: trials checked, frames read per stream, problems."""

    root: Path
    trials: int = 0
    frames: dict[str, int] = field(default_factory=lambda: dict.fromkeys(STREAMS, 0))
    problems: list[Problem] = field(default_factory=list)

    @property
    def ok(self) -> bool:
        return not self.problems

    def to_dict(self) -> dict[str, Any]:
        return {
            "ok": self.ok,
            "dataset": str(self.root),
            "trials": self.trials,
            "frames": dict(self.frames),
            "problems": [p.to_dict() for p in self.problems],
        }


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
    return report


def check_trial(folder: Path, info: DatasetInfo, report: CheckReport) -> str | None:
    """Check one trial folder into ``report``; its trial_id, or None when trial.json is bad."""
    try:
        meta, data = read_trial_meta(folder, {p.id for p in info.participants})
    except RecordingFormatError as error:
        report.problems.append(Problem.of(error))
        return None
    camera = info.camera

    def attempt(step: Callable[[], object]) -> None:
        try:
            step()
        except RecordingFormatError as error:
            report.problems.append(Problem.of(error))

    attempt(lambda: read_labels(folder / "labels.csv", meta.n_frames))

    def contacts() -> None:
        path = contacts_path(folder, data)
        if path is not None:
            read_contacts(path, meta, camera.fps)

    attempt(contacts)
    for key, default in (("rgb", "rgb.mp4"), ("depth", "depth.npz")):
        try:
            source = frame_source(folder, data, key, default)
        except RecordingFormatError as error:
            report.problems.append(Problem.of(error))
            continue
        _check_stream(key, source, meta, camera, report)

    def silhouettes() -> None:
        path = silhouette_path(folder, data)
        if path is not None:
            _check_stream("silhouette", path, meta, camera, report)

    attempt(silhouettes)
    return meta.trial_id


def _check_stream(
    key: str, source: Path, meta: TrialMeta, camera: CameraInfo, report: CheckReport
) -> None:
    """Read every frame of one stream, counting them into ``report.frames[key]``."""
    n = meta.n_frames
    try:
        if source.is_dir():
            _check_png_folder(key, source, n, camera, report)
        elif key == "rgb":
            for _ in frame_io.iter_video(source, n, camera):
                report.frames[key] += 1
        else:
            if key == "depth":
                dtype, shape = np.uint16, (camera.height, camera.width)
            else:
                dtype, shape = np.uint8, (camera.height, (camera.width + 7) // 8)
            for chunk in frame_io.iter_npz_frames(source, key, dtype, shape, n):
                report.frames[key] += len(chunk)
    except RecordingFormatError as error:
        report.problems.append(Problem.of(error))


def _check_png_folder(
    key: str, folder: Path, n_frames: int, camera: CameraInfo, report: CheckReport
) -> None:
    try:
        frame_io.check_png_names(folder, n_frames)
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
