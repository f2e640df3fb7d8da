"""Replay whole trials through a kinematic decoder (approach 4 with ``temporal.inputs:
kinematics``): the trial's kinematic stream in, one decision per 15 Hz window out.

The decisions are those of the frame models, at the same windows: one per stride-1 window of the
trial's kept 15 Hz frames (``window`` frames, none across a gap), at the time of its last frame,
scored against the same ground truth (JOY snapped to the foot contacts; the true onsets on
synthetic data). The decoder's input at a window is the kinematic feature vector of its last
tick (:func:`walkintent.kinematics.clips.tick_features`), as in training.

Two ways, the same numbers (tested):

* **batched** (an eager :class:`~walkintent.models.kinematic.KinematicDecoder`): one causal
  clip forward over the trial's windows (milliseconds per trial);
* **streaming** (``stream=True``, and any exported per-step file): one step per window with the
  decoder's state, as the walker runs it; its per-decision latency is the step's.

The geometry extraction (depth → leg kinematics) is not timed here; ``bench latency`` counts it
in the whole decision.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch

from walkintent.data.cache import PrepParams
from walkintent.data.format import TrialRecording
from walkintent.data.labels import snapped_joy
from walkintent.data.sequences import trial_window_ends
from walkintent.errors import WalkIntentError
from walkintent.export import PreprocessingContract, is_kinematic_contract
from walkintent.kinematics import clips as kinematic_clips
from walkintent.kinematics.clips import tick_features
from walkintent.models.stateful import is_kinematic
from walkintent.models.temporal import StatefulModel, stateful_model
from walkintent.online.rules import DecisionRule
from walkintent.replay.delays import ground_truth_transitions, onset_transitions
from walkintent.replay.streaming import TrialResult, _post_figures, apply_rule, online_figures
from walkintent.run.source import open_model

__all__ = [
    "KinematicModel",
    "is_kinematic_contract",
    "load_kinematic_model",
    "replay_kinematic_trial",
    "replay_kinematic_trials",
    "window_features",
]


@dataclass
class KinematicModel:
    """A kinematic decoder and its contract: ``net`` eager (batched clip forward) or ``step`` a
    per-step callable with its state (an exported file, or ``net`` streamed)."""

    contract: PreprocessingContract
    net: torch.nn.Module | None = None
    step: StatefulModel | None = None

    @property
    def classes(self) -> list[str]:
        return self.contract.classes

    @property
    def source(self) -> str:
        return str(self.contract.extra.get("kinematics", "depth"))

    @property
    def odometry(self) -> bool:
        return bool(self.contract.extra.get("odometry", False))

    @property
    def pelvis(self) -> bool:
        return bool(self.contract.extra.get("pelvis", False))


def load_kinematic_model(path: Path | str) -> KinematicModel | None:
    """The kinematic decoder of a run folder (its best checkpoint, eager), an export folder or
    a per-step file; None when ``path`` holds another kind of model."""
    opened = open_model(path, checkpoint=True)
    if opened.eager:
        if not is_kinematic(opened.network):
            return None
        return KinematicModel(opened.contract, net=opened.network.eval())
    if not is_kinematic_contract(opened.contract):
        return None
    model = opened.network
    if not isinstance(model, StatefulModel):
        raise WalkIntentError(f"{path}: a kinematic model file must be a per-step export")
    return KinematicModel(opened.contract, step=model)


@dataclass(frozen=True)
class TrialWindows:
    """One trial's windows as the decoders see them: features at each window's last tick,
    the ground truth and the times."""

    features: np.ndarray  # float32 [N, F] (NaN: not valid)
    target: np.ndarray  # int64 [N] snapped JOY of the window's last frame
    times_s: np.ndarray  # float64 [N]


def window_features(
    trial: TrialRecording,
    source: str,
    odometry: bool,
    window: int,
    params: PrepParams | None = None,
    max_snap_s: float = 0.5,
    stream: Any | None = None,
    pelvis: bool = False,
) -> TrialWindows:
    """The trial's windows (the module doc): the same windows, ground truth and times as
    :class:`~walkintent.data.datasets.TrialWindowDataset` builds from the frame cache."""
    params = params or PrepParams(window=window)
    selection = params.frames(trial)
    if stream is None:
        stream = kinematic_clips.kinematic_stream(trial, source, odometry, params, pelvis)
    where = str(getattr(trial, "path", trial.meta.trial_id))
    ticks = tick_features(stream, selection, where)
    ends = trial_window_ends(len(selection.rgb), window,
                             selection.ticks if selection.by_timestamp else None)  # fmt: skip
    cam = np.asarray(selection.rgb, dtype=np.int64)[ends]
    return TrialWindows(
        features=ticks[ends],
        target=snapped_joy(trial, max_snap_s)[cam],
        times_s=np.asarray(trial.frame_times(selection.rgb), dtype=np.float64)[ends],
    )


def _probabilities(model: KinematicModel, features: np.ndarray, stream: bool) -> tuple[
    np.ndarray, np.ndarray
]:  # fmt: skip
    """Softmax per window ``[N, C]`` and the per-window latency (ms) of the decoder."""
    x = torch.from_numpy(np.ascontiguousarray(features, dtype=np.float32))
    n = len(x)
    with torch.inference_mode():
        if model.step is None and not stream:
            assert model.net is not None
            start = time.perf_counter()
            logits = model.net(x[None])[0] if n else torch.zeros(0, len(model.classes))
            elapsed = (time.perf_counter() - start) * 1e3
            return torch.softmax(logits.float(), 1).numpy(), np.full(n, elapsed / max(n, 1))
        step = model.step if model.step is not None else stateful_model(model.net)  # type: ignore[arg-type]
        step.reset()
        probs, latency = [], []
        for t in range(n):
            start = time.perf_counter()
            logits = step(x[t : t + 1])
            probs.append(torch.softmax(torch.as_tensor(logits).float(), 1)[0].numpy())
            latency.append((time.perf_counter() - start) * 1e3)
    k = len(model.classes)
    return np.asarray(probs, dtype=np.float32).reshape(n, k), np.asarray(latency, dtype=np.float64)


def replay_kinematic_trial(
    model: KinematicModel,
    trial: TrialRecording,
    rule: DecisionRule,
    *,
    params: PrepParams | None = None,
    stream: bool = False,
    kinematics: Any | None = None,
) -> TrialResult:
    """One trial through ``model`` and ``rule`` (reset first): a :class:`TrialResult` like the
    frame decoders' (``kinematics``: the trial's stream, if already loaded)."""
    c = model.contract
    windows = window_features(trial, model.source, model.odometry, c.window, params,
                              stream=kinematics, pelvis=model.pelvis)  # fmt: skip
    probabilities, latency = _probabilities(model, windows.features, stream)
    raw = probabilities.argmax(axis=1).astype(np.int64)
    post = apply_rule(rule, probabilities, windows.times_s)
    n_classes = len(model.classes)
    gt = ground_truth_transitions(windows.target, windows.times_s)
    onsets = None
    if trial.meta.true_onsets:
        onsets = onset_transitions(
            trial.meta.true_onsets, trial.fps, turn_class=trial.meta.circuit.turn_class
        )
    return TrialResult(
        meta=trial.meta,
        times_s=windows.times_s,
        target=windows.target,
        raw=raw,
        probabilities=probabilities,
        latency_ms=latency,
        raw_means=online_figures(raw, windows.target, n_classes)["means"],
        transitions=gt,
        onset_transitions=onsets,
        **_post_figures(post, windows.target, windows.times_s, gt, onsets, n_classes),
    )


def replay_kinematic_trials(
    model: KinematicModel,
    trials: Sequence[TrialRecording],
    rule: DecisionRule,
    *,
    params: PrepParams | None = None,
    stream: bool = False,
    progress: Callable[[Sequence[Any]], Iterable[Any]] | None = None,
) -> list[TrialResult]:
    """:func:`replay_kinematic_trial` on every trial, in order."""
    trials = list(trials)
    return [
        replay_kinematic_trial(model, t, rule, params=params, stream=stream)
        for t in (progress(trials) if progress else trials)
    ]
