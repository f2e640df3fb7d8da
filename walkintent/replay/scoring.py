"""Score a rule's accepted decisions of many trials against JOY and against the true onsets,
overall and per walking speed: one ``by_rule`` entry of ``summary.json``.

Two references, the same figures:

* ``joy`` (the top level of an entry, as before): the ground truth of the simulation, JOY
  snapped to the foot contacts, and its transitions
  (:func:`~walkintent.replay.delays.ground_truth_transitions`);
* ``onsets`` (synthetic data only): the generator's true intention onsets, their transitions
  (:func:`~walkintent.replay.delays.onset_transitions`) and the per-decision class they imply
  (:func:`onset_targets`: stop before the walk onset, walk, the turn, walk, stop after the stop
  onset).

Each block holds whole-trial ACC, IA/wIA/IP/cIP (trial means), per transition type the median
delay, detected/missed counts and the shares within the budget and within ±0.64 s; the shares
over all transitions, ``missed``, false switches (total and per trial) and the per-frame
``frame_map`` (rule-independent: the probabilities against that reference).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from walkintent.data.schema import STOP, TRANSITIONS
from walkintent.metrics.functional.detection import frame_average_precision
from walkintent.replay.delays import delay_summary, false_switches
from walkintent.replay.streaming import METRIC_KEYS, TrialResult, online_figures

__all__ = ["onset_targets", "reference_block", "rule_report", "trial_figures"]

DELAY_KEYS = ("median_s", "detected", "missed", "within_window", "within_budget")


def onset_targets(result: TrialResult) -> np.ndarray | None:
    """int64 ``[N]``: the class the true onsets give each decision's time (None without)."""
    transitions = result.onset_transitions
    if transitions is None:
        return None
    labels = np.full(result.times_s.shape, STOP, dtype=np.int64)
    for name in TRANSITIONS:  # circuit order: each onset overrides from its time on
        if name in transitions:
            time_s, cls = transitions[name]
            labels[result.times_s >= time_s - 1e-9] = int(cls)
    return labels


def trial_figures(result: TrialResult, against: str) -> dict[str, Any] | None:
    """One trial's accepted decisions scored against ``joy`` or ``onsets`` (None: no onsets):
    ``target``, ``delays``, ``false_switches``, ``acc`` and the online ``means``."""
    if against == "joy":
        return {
            "target": result.target,
            "delays": result.delays,
            "false_switches": result.false_switches,
            "acc": result.acc_post,
            "means": result.means,
        }
    target = onset_targets(result)
    if target is None or result.onset_delays is None:
        return None
    k = result.probabilities.shape[1]
    return {
        "target": target,
        "delays": result.onset_delays,
        "false_switches": false_switches(
            result.post, target, result.times_s, result.onset_transitions
        ),
        "acc": float((result.post == target).mean()) if target.size else float("nan"),
        "means": online_figures(result.post, target, k)["means"],
    }


def _mean(values: Sequence[float]) -> float | None:
    arr = np.asarray(values, dtype=np.float64)
    arr = arr[~np.isnan(arr)]
    return float(arr.mean()) if arr.size else None


def _map(results: Sequence[TrialResult], targets: Sequence[np.ndarray]) -> float | None:
    if not results:
        return None
    probs = np.concatenate([r.probabilities for r in results])
    target = np.concatenate(targets)
    _, mean = frame_average_precision(probs, target, probs.shape[1])
    return None if np.isnan(mean) else float(mean)


def reference_block(results: Sequence[TrialResult], against: str = "joy") -> dict[str, Any] | None:
    """The figures of the results' accepted decisions against one reference (module doc);
    None when a trial has no such reference (``onsets`` on real data)."""
    figures = [trial_figures(r, against) for r in results]
    if not results or any(f is None for f in figures):
        return None
    delays = delay_summary([f["delays"] for f in figures])  # type: ignore[index]
    total = sum(int(f["false_switches"]) for f in figures)  # type: ignore[index]
    return {
        "trials": len(results),
        "acc": _mean([f["acc"] for f in figures]),  # type: ignore[index]
        **{k: _mean([f["means"][k] for f in figures]) for k in METRIC_KEYS},  # type: ignore[index]
        "delays": {n: {k: d[k] for k in DELAY_KEYS} for n, d in delays["transitions"].items()},
        "within_window": delays["within_window"],
        "within_budget": delays["within_budget"],
        "missed": delays["missed"],
        "false_switches": total,
        "false_switches_per_trial": total / len(results),
        "frame_map": _map(results, [f["target"] for f in figures]),  # type: ignore[index]
    }


def _against_both(results: Sequence[TrialResult]) -> dict[str, Any]:
    block = reference_block(results, "joy") or {}
    onsets = reference_block(results, "onsets")
    if onsets is not None:
        block["onsets"] = onsets
    return block


def rule_report(results: Sequence[TrialResult]) -> dict[str, Any]:
    """One ``by_rule`` entry: the figures against JOY at the top level, ``onsets`` against the
    true onsets (synthetic data), and both again per walking speed (``by_speed``)."""
    report = _against_both(results)
    speeds = sorted({r.meta.speed_mps for r in results})
    report["by_speed"] = {
        f"{s:g}": _against_both([r for r in results if r.meta.speed_mps == s]) for s in speeds
    }
    return report
