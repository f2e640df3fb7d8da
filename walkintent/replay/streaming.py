"""Streamed trial replays: whole, untrimmed trials frame by frame through the online decoder.

Each test trial's frames, down-sampled to the model's rate exactly as for training (the frame
cache's whole-trial entries), are pushed one at a time into a
:class:`~walkintent.online.StreamingDecoder`, as the walker's camera would deliver them.  Every
new window gives a raw decision and a post-processed one.  Against the ground truth at each
decision (the JOY label of the window's last frame, snapped to the nearest foot contact when the
trial has contacts, as the paper) come

* the accuracy of the raw and of the post-processed decisions;
* the online metrics IA, wIA, IP, cIP of the post-processed decisions (curves over time and
  their per-trial means, :mod:`walkintent.metrics.functional.online`), and their means for the
  raw decisions, so that what the post-processing gains or costs is visible; ``wia``/``cip``
  use the per-class dynamic ``w`` (the default reading), ``wia_micro``/``cip_micro`` the
  pooled one (``w = n - 1``), both always computed (:func:`online_figures`);
* the delay of each of the circuit's four transitions (:mod:`walkintent.replay.delays`),
  and, on synthetic data, the same delays against the true intention onsets;
* the trial's false switches (:func:`walkintent.replay.delays.false_switches`).

A decision rule depends only on each window's probabilities and time, so another rule can be
re-applied afterwards to a result's stored probabilities (:func:`reapply_rule`): the same
decisions as if the trial had been streamed with it, without running the network again.

Nothing here is random: the same model and trials give the same numbers.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from walkintent.data.datasets import TrialWindowDataset
from walkintent.data.schema import TRANSITIONS, TrialMeta
from walkintent.errors import WalkIntentError
from walkintent.metrics.functional.online import online_curves, online_means
from walkintent.online.decoder import StreamingDecoder
from walkintent.online.rules import DecisionRule, rule_decide
from walkintent.replay.delays import (
    false_switches,
    ground_truth_transitions,
    onset_transitions,
    transition_delays,
)

__all__ = [
    "METRIC_KEYS",
    "TrialResult",
    "apply_rule",
    "check_frames",
    "online_figures",
    "reapply_rule",
    "stream_trial",
    "stream_trials",
    "trial_result",
]

Delays = dict[str, float | None]
Transitions = dict[str, tuple[float, int]]

#: The online metrics of a trial: the paper's four (per-class ``w``) and the micro-``w`` wIA/cIP.
METRIC_KEYS: tuple[str, ...] = ("ia", "wia", "ip", "cip", "wia_micro", "cip_micro")


def online_figures(decisions: np.ndarray, target: np.ndarray, num_classes: int) -> dict[str, Any]:
    """``{"curves", "means"}`` of one trial's decisions, keyed by :data:`METRIC_KEYS`: IA, wIA,
    IP, cIP with the per-class dynamic ``w`` and wIA, cIP with the micro ``w`` (``_micro``)."""
    curves_t = online_curves(decisions, target, num_classes=num_classes, w_reading="per_class")
    micro = online_curves(decisions, target, num_classes=num_classes, w_reading="micro")
    curves_t.update({f"{k}_micro": micro[k] for k in ("wia", "cip")})
    return {
        "curves": {k: v.numpy() for k, v in curves_t.items()},
        "means": {k: float(v) for k, v in online_means(curves_t).items()},
    }


@dataclass
class TrialResult:
    """Everything one simulated trial gives, per decision and summarised."""

    meta: TrialMeta
    times_s: np.ndarray  # float [N]: time of each decision's last frame, from the trial start
    target: np.ndarray  # int64 [N]: ground truth (snapped JOY)
    raw: np.ndarray  # int64 [N]: the network's argmax
    post: np.ndarray  # int64 [N]: after post-processing
    probabilities: np.ndarray  # float32 [N, classes]
    latency_ms: np.ndarray  # float [N]
    curves: dict[str, np.ndarray]  # METRIC_KEYS over time (post-processed decisions)
    means: dict[str, float]  # their per-trial means
    raw_means: dict[str, float]  # the same means for the raw decisions (before post-processing)
    transitions: Transitions  # ground-truth transitions (time_s, new class)
    delays: Delays  # post-processed vs ground truth, per transition (None = missed)
    false_switches: int  # accepted wrong changes that detect no transition (delays.py)
    onset_transitions: Transitions | None  # the true intention onsets (synthetic data only)
    onset_delays: Delays | None  # vs the true onsets (synthetic data only)

    @property
    def acc_raw(self) -> float:
        return float((self.raw == self.target).mean()) if self.target.size else float("nan")

    @property
    def acc_post(self) -> float:
        return float((self.post == self.target).mean()) if self.target.size else float("nan")

    def row(self) -> dict[str, Any]:
        """One line of ``trials.csv``."""
        m = self.meta
        row: dict[str, Any] = {
            "trial_id": m.trial_id,
            "participant": m.participant,
            "circuit": f"{m.circuit.turn}-{m.circuit.radius}",
            "speed_mps": m.speed_mps,
            "light": m.light,
            "decisions": int(self.target.size),
            "acc_raw": self.acc_raw,
            "acc_post": self.acc_post,
            "false_switches": self.false_switches,
            **{k: self.means[k] for k in METRIC_KEYS},
            **{f"{k}_raw": self.raw_means[k] for k in METRIC_KEYS},
        }
        for name in TRANSITIONS:
            row[f"delay_{name}_s"] = self.delays.get(name)
        if self.onset_delays is not None:
            for name in TRANSITIONS:
                row[f"onset_delay_{name}_s"] = self.onset_delays.get(name)
        return row


def check_frames(stream: TrialWindowDataset, decoder: StreamingDecoder) -> None:
    """The recording must have the frame size and rate the model was trained on."""
    extra = decoder.contract.extra
    height, width = stream.cached.shape[1:3]
    trained = extra.get("frame_size")  # [width, height], as the run's contract writes it
    if trained is not None and (int(trained[0]), int(trained[1])) != (width, height):
        raise WalkIntentError(
            f"{stream.meta.trial_id}: frames are {width}x{height} but the model was trained on "
            f"{trained[0]}x{trained[1]} frames (its crop and resize would not match)"
        )
    if stream.window != decoder.contract.window:
        raise WalkIntentError(
            f"the model uses {decoder.contract.window}-frame windows, the data {stream.window}"
        )


def _post_figures(
    post: np.ndarray,
    target: np.ndarray,
    times: np.ndarray,
    transitions: Transitions,
    onsets: Transitions | None,
    num_classes: int,
) -> dict[str, Any]:
    """The TrialResult fields that depend on the accepted decisions ``post``."""
    return {
        "post": post,
        **online_figures(post, target, num_classes),
        "delays": transition_delays(post, times, transitions),
        "false_switches": false_switches(post, target, times, transitions),
        "onset_delays": None if onsets is None else transition_delays(post, times, onsets),
    }


def stream_trial(decoder: StreamingDecoder, stream: TrialWindowDataset) -> TrialResult:
    """Replay one trial (all its target-rate frames) through ``decoder`` (reset first)."""
    check_frames(stream, decoder)
    frames = stream.cached.frames()
    times = stream.frame_times_s
    ticks = stream.cached.ticks  # format 1.1 timestamps: a tick jump is a gap
    after_gap = set() if ticks is None else set((np.flatnonzero(np.diff(ticks) > 1) + 1).tolist())
    decoder.reset()
    decisions = []
    for index, (frame, time_s) in enumerate(zip(frames, times, strict=True)):
        if index in after_gap:
            decoder.restart_window()  # no window spans a gap
        if (decision := decoder.push(frame, time_s)) is not None:
            decisions.append(decision)
    if len(decisions) != len(stream):
        raise WalkIntentError(
            f"{stream.meta.trial_id}: {len(decisions)} decisions for {len(stream)} windows"
        )
    return _result(
        stream,
        raw=np.array([d.raw_class for d in decisions], dtype=np.int64),
        post=np.array([d.label for d in decisions], dtype=np.int64),
        probabilities=np.array([d.probabilities for d in decisions], dtype=np.float32),
        times_s=np.array([d.time_s for d in decisions], dtype=np.float64),
        latency_ms=np.array([d.latency_ms for d in decisions], dtype=np.float64),
        num_classes=len(decoder.classes),
    )


def trial_result(
    stream: TrialWindowDataset,
    probabilities: np.ndarray,
    rule: DecisionRule,
    classes: Sequence[str],
    latency_ms: np.ndarray | None = None,
) -> TrialResult:
    """The :class:`TrialResult` of one trial from its per-window ``probabilities [N, K]`` (in
    the order of ``stream``'s windows, at ``stream.times_s``): the raw argmax, ``rule`` (reset
    first) over the sequence, and every figure, as :func:`stream_trial` computes them from the
    streamed decisions. ``latency_ms``: per decision, NaN when not given (no decision was
    timed alone). Any source of probabilities (a batched network, another decoder) ends here."""
    probabilities = np.asarray(probabilities, dtype=np.float32)
    if probabilities.shape != (len(stream), len(classes)):
        raise WalkIntentError(
            f"{stream.meta.trial_id}: probabilities of shape {probabilities.shape} for "
            f"{len(stream)} windows and {len(classes)} classes"
        )
    times = np.asarray(stream.times_s, dtype=np.float64)
    n = len(stream)
    return _result(
        stream,
        raw=probabilities.argmax(axis=1).astype(np.int64) if n else np.zeros(0, np.int64),
        post=apply_rule(rule, probabilities, times),
        probabilities=probabilities,
        times_s=times,
        latency_ms=np.full(n, np.nan) if latency_ms is None else np.asarray(latency_ms, float),
        num_classes=len(classes),
    )


def _result(
    stream: TrialWindowDataset,
    *,
    raw: np.ndarray,
    post: np.ndarray,
    probabilities: np.ndarray,
    times_s: np.ndarray,
    latency_ms: np.ndarray,
    num_classes: int,
) -> TrialResult:
    target = np.asarray(stream.labels, dtype=np.int64)
    raw_means = online_figures(raw, target, num_classes)["means"]
    gt = ground_truth_transitions(target, times_s)
    onsets: Transitions | None = None
    if stream.meta.true_onsets:
        onsets = onset_transitions(
            stream.meta.true_onsets, stream.fps, turn_class=stream.meta.circuit.turn_class
        )
    return TrialResult(
        meta=stream.meta,
        times_s=times_s,
        target=target,
        raw=raw,
        probabilities=probabilities,
        latency_ms=latency_ms,
        raw_means=raw_means,
        transitions=gt,
        onset_transitions=onsets,
        **_post_figures(post, target, times_s, gt, onsets, num_classes),
    )


def apply_rule(rule: DecisionRule, probabilities: np.ndarray, times_s: np.ndarray) -> np.ndarray:
    """The decisions ``rule`` gives on one stream of per-window ``probabilities [N, K]`` at
    ``times_s [N]`` (reset first): what the decoder would have accepted with that rule."""
    rule.reset()
    return np.array(
        [rule_decide(rule, p, float(t)) for p, t in zip(probabilities, times_s, strict=True)],
        dtype=np.int64,
    )


def reapply_rule(result: TrialResult, rule: DecisionRule) -> TrialResult:
    """``result`` as if simulated with ``rule``: the accepted decisions and everything computed
    from them (curves, means, delays, false switches) redone from the stored probabilities and
    times; the raw decisions, probabilities and latencies stay."""
    post = apply_rule(rule, result.probabilities, result.times_s)
    figures = _post_figures(
        post,
        result.target,
        result.times_s,
        result.transitions,
        result.onset_transitions,
        result.probabilities.shape[1],
    )
    return replace(result, **figures)


def stream_trials(
    decoder: StreamingDecoder,
    streams: Iterable[TrialWindowDataset],
    progress: Callable[[Sequence[TrialWindowDataset]], Iterable[TrialWindowDataset]] | None = None,
) -> list[TrialResult]:
    """:func:`stream_trial` on every stream, in order (``progress`` wraps the list)."""
    streams = list(streams)
    return [stream_trial(decoder, s) for s in (progress(streams) if progress else streams)]
