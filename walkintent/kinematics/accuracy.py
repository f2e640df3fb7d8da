"""How well the depth geometry measures the legs: errors against the generator's truth.

For each trial with ``truth/kinematics.npz``, :func:`trial_errors` runs the depth extraction
(:func:`~walkintent.kinematics.depth.measure_depth_stream`, no cache: it is also timed) and
compares each valid feature with the truth at the same tick: the 3-D distance of each foot point
and shank point (cm), the absolute angle difference of each foot yaw and shank pitch (degrees),
the inter-foot distance (cm), and the share of ticks each is valid.  :func:`summarize` gives
the median and 90th percentile over all ticks and feet, overall and per trial speed.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Collection, Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from walkintent.data.format import TrialRecording, open_dataset
from walkintent.data.schema import FEET
from walkintent.errors import WalkIntentError
from walkintent.kinematics.depth import measure_depth_stream
from walkintent.kinematics.features import KinematicStream
from walkintent.kinematics.streams import truth_stream

#: What is compared: name -> (kind, unit).
MEASURES = {
    "foot_position_cm": "foot",
    "foot_yaw_deg": "foot_yaw",
    "shank_position_cm": "shank",
    "shank_pitch_deg": "shank_pitch",
    "feet_distance_cm": "feet_distance",
}


@dataclass
class TrialErrors:
    trial_id: str
    speed_mps: float
    ticks: int
    seconds: float  # extraction time of the whole trial
    errors: dict[str, np.ndarray] = field(default_factory=dict)  # per measure, valid ticks
    valid: dict[str, float] = field(default_factory=dict)  # share of ticks valid


def _angle(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return np.degrees(np.abs((a - b + np.pi) % (2 * np.pi) - np.pi))


def compare(depth: KinematicStream, truth: KinematicStream) -> tuple[dict, dict]:
    """Errors of ``depth`` against ``truth`` (same rows) and validity shares, per measure."""
    if not np.array_equal(depth.camera_frames, truth.camera_frames):
        raise ValueError("the two streams do not have the same rows")
    errors: dict[str, np.ndarray] = {}
    valid: dict[str, float] = {}
    for measure, part in MEASURES.items():
        errs, oks = [], []
        if part in ("foot", "shank"):
            for leg in FEET:
                cols = [depth.names.index(f"{leg}_{part}_{a}") for a in "xyz"]
                ok = depth.valid[:, cols].all(axis=1)
                d = depth.values[ok][:, cols] - truth.values[ok][:, cols]
                errs.append(100 * np.linalg.norm(d, axis=1))
                oks.append(ok)
        elif part == "feet_distance":
            c = depth.names.index(part)
            ok = depth.valid[:, c]
            errs.append(100 * np.abs(depth.values[ok, c] - truth.values[ok, c]))
            oks.append(ok)
        else:
            for leg in FEET:
                c = depth.names.index(f"{leg}_{part}")
                ok = depth.valid[:, c]
                errs.append(_angle(depth.values[ok, c], truth.values[ok, c]))
                oks.append(ok)
        errors[measure] = np.concatenate(errs).astype(np.float64)
        valid[measure] = float(np.mean(np.concatenate(oks))) if oks else 0.0
    return errors, valid


def trial_errors(trial: TrialRecording) -> TrialErrors | None:
    """The depth geometry's errors on one trial; None when it has no truth."""
    truth = truth_stream(trial)
    if truth is None:
        return None
    start = time.perf_counter()
    depth = measure_depth_stream(trial)
    seconds = time.perf_counter() - start
    errors, valid = compare(depth, truth)
    return TrialErrors(trial.trial_id, trial.meta.speed_mps, len(depth), seconds, errors, valid)


def _stats(values: np.ndarray) -> dict[str, float | None]:
    if not len(values):
        return {"median": None, "p90": None}
    return {"median": float(np.median(values)), "p90": float(np.percentile(values, 90))}


def summarize(results: Sequence[TrialErrors]) -> dict[str, Any]:
    """Median and 90th percentile of every measure, overall and per speed, validity shares
    (tick-weighted) and the extraction time per tick."""
    if not results:
        raise WalkIntentError("no trial with generator truth to measure (truth/kinematics.npz)")

    def block(group: Sequence[TrialErrors]) -> dict[str, Any]:
        out: dict[str, Any] = {"trials": len(group), "ticks": int(sum(r.ticks for r in group))}
        for measure in MEASURES:
            out[measure] = _stats(np.concatenate([r.errors[measure] for r in group]))
            weights = np.array([r.ticks for r in group], dtype=float)
            shares = np.array([r.valid[measure] for r in group])
            out[measure]["valid"] = float(np.sum(weights * shares) / weights.sum())
        return out

    summary = block(results)
    summary["ms_per_tick"] = 1000 * sum(r.seconds for r in results) / summary["ticks"]
    speeds = sorted({r.speed_mps for r in results})
    summary["per_speed"] = {
        f"{s:g}": block([r for r in results if r.speed_mps == s]) for s in speeds
    }
    return summary


def measure_trials(
    trials: Iterable[TrialRecording],
    progress: Callable[[Iterable[Any]], Iterable[Any]] | None = None,
) -> dict[str, Any]:
    """:func:`summarize` of :func:`trial_errors` over ``trials`` (those without truth skipped)."""
    items = list(trials)
    results = []
    for trial in items if progress is None else progress(items):
        result = trial_errors(trial)
        if result is not None:
            results.append(result)
    return summarize(results)


def measure_dataset(
    data_dir: str | Path,
    *,
    trials: int | None = None,
    participants: Collection[int] | None = None,
    progress: Callable[[Iterable[Any]], Iterable[Any]] | None = None,
) -> dict[str, Any]:
    """``walkintent data kinematics`` in one call: :func:`measure_trials` over ``trials``
    trials spread :func:`evenly` over the dataset's (all when None), only ``participants``'
    when given."""
    chosen = open_dataset(data_dir).trials
    if participants is not None:
        wanted = set(participants)
        chosen = [t for t in chosen if t.meta.participant in wanted]
    return measure_trials(evenly(chosen, trials), progress=progress)


def evenly(trials: Sequence[TrialRecording], count: int | None) -> list[TrialRecording]:
    """``count`` trials spread evenly over ``trials`` (all of them when None or more)."""
    if count is None or count >= len(trials):
        return list(trials)
    idx = np.unique(np.linspace(0, len(trials) - 1, count).round().astype(int))
    return [trials[i] for i in idx]
