"""What a trial simulation writes: ``trials.csv``, ``decisions.csv``, ``rules.csv`` and
``summary.json``.

``summary.json`` holds, over the simulated trials:

* ``ia, wia, ip, cip`` — the mean over trials of each trial's mean curve value (the paper's
  "average online metrics") of the post-processed decisions, ``raw`` the same of the raw
  decisions, ``acc_raw`` / ``acc_post`` the mean accuracies;
* ``w_reading`` — ``"per_class"``: the ``w`` of ``wia``/``cip`` is each class's own ratio of
  seen negatives to seen positives (:mod:`walkintent.metrics.functional.online`);
  ``wia_micro``/``cip_micro`` (also in ``raw``, ``by_speed`` and ``by_rule``) are the same
  metrics with the ``w`` pooled over the classes (always ``n - 1``), the reading before
  issue 13; ``docs/fidelity.md`` compares the two;
* ``delays`` — per transition type: the median (and mean) delay of the detected ones, how many
  were detected and missed, the share within the budget (``within_budget``: delay <= 0.64 s,
  however early) and within the window (``within_window``: -0.64 <= delay <= +0.64 s); a missed
  one counts as not within;
* ``within_budget`` / ``within_window`` — the same shares over all transitions, ``missed`` the
  number of transitions missed;
* ``false_switches`` — the accepted changes to a wrong class that detect no transition
  (:func:`walkintent.replay.delays.false_switches`), in total, and ``false_switches_per_trial``
  their mean per trial;
* ``frame_map`` / ``frame_ap`` — per-frame average precision of the probabilities over every
  decision of every trial pooled, its mean over the classes with positives and per class name
  (:mod:`walkintent.metrics.functional.detection`; as LSTR and the online action detection
  literature report it; independent of the rule);
* ``onset`` — the delays against the true intention onsets (synthetic data only);
* ``by_speed`` — the metrics, delays, shares and false switches per walking speed;
* ``by_rule`` — ``none``, ``paper`` and ``filter`` re-applied to the same probabilities, each
  with ``params``, ``acc``, ``ia, wia, ip, cip``, ``delays``, ``within_window``,
  ``within_budget``, ``missed``, ``false_switches`` and ``false_switches_per_trial``
  (:func:`walkintent.replay.scoring.rule_report`; also ``rules.csv``, one row per rule);
* ``latency_ms`` — median, p95 and max per-decision latency of this run (a streaming replay,
  ``--stream``; ``null`` for a batched one, which times no decision alone);
* ``replay`` — how the trials were replayed: ``mode`` (``batched`` or ``stream``), ``network``
  (how the network was called, in words), ``batch_size``, ``workers``, and its timing:
  ``wall_s`` (the replay alone, without loading or writing), ``recording_s`` (the trials'
  duration), ``seconds_per_minute`` of recording and ``real_time_factor``.

``latency_ms`` and ``replay`` are the only fields that differ between a batched and a streaming
replay of the same trials (the tests check it).

Files are written to a temporary name and renamed, so an interrupted run leaves no half file.
"""

from __future__ import annotations

import csv
import io
import json
import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from walkintent.atomic import write_json, write_text
from walkintent.data.schema import CLASSES, TRANSITIONS
from walkintent.metrics.functional.detection import frame_average_precision
from walkintent.replay.delays import DELAY_BUDGET_S, delay_summary, within_window
from walkintent.replay.scoring import trial_figures
from walkintent.replay.streaming import METRIC_KEYS, TrialResult

__all__ = [
    "frame_map",
    "rules_rows",
    "rules_text",
    "rules_with_ceiling",
    "summarize_results",
    "write_decisions_csv",
    "write_rules_csv",
    "write_trials_csv",
]

#: The online metrics summarised: IA, wIA, IP, cIP (per-class w) and wIA, cIP with the micro w.
METRICS = METRIC_KEYS
#: What ``wia``/``cip`` (without a suffix) use as w.
W_READING = "per_class"


def _nanmean(values: Sequence[float]) -> float | None:
    arr = np.asarray(values, dtype=np.float64)
    arr = arr[~np.isnan(arr)]
    return float(arr.mean()) if arr.size else None


def _switches(results: Sequence[TrialResult]) -> dict[str, Any]:
    total = sum(r.false_switches for r in results)
    return {
        "false_switches": total,
        "false_switches_per_trial": total / len(results) if results else None,
    }


def _group(results: Sequence[TrialResult]) -> dict[str, Any]:
    delays = delay_summary([r.delays for r in results])
    return {
        "trials": len(results),
        **{k: _nanmean([r.means[k] for r in results]) for k in METRICS},
        "raw": {k: _nanmean([r.raw_means[k] for r in results]) for k in METRICS},
        "acc_raw": _nanmean([r.acc_raw for r in results]),
        "acc_post": _nanmean([r.acc_post for r in results]),
        "delays": delays["transitions"],
        "within_budget": delays["within_budget"],
        "within_window": delays["within_window"],
        "missed": delays["missed"],
        **_switches(results),
    }


def _none_if_nan(value: float) -> float | None:
    return None if math.isnan(value) else value


def frame_map(
    results: Sequence[TrialResult], classes: Sequence[str] | None = None
) -> dict[str, Any]:
    """``frame_map`` and ``frame_ap`` (per class name; None for a class no decision has) over
    every decision of every trial, pooled."""
    if results:
        probs = np.concatenate([r.probabilities for r in results])
        target = np.concatenate([r.target for r in results])
    else:
        probs, target = np.zeros((0, len(classes or CLASSES)), np.float32), np.zeros(0, np.int64)
    k = probs.shape[1]
    names = list(classes) if classes is not None else list(CLASSES[:k])
    if len(names) != k:
        raise ValueError(f"{len(names)} class names for {k} probabilities per decision")
    ap, mean = frame_average_precision(probs, target, k)
    return {
        "frame_map": _none_if_nan(float(mean)),
        "frame_ap": {n: _none_if_nan(float(v)) for n, v in zip(names, ap.tolist(), strict=True)},
    }


def summarize_results(
    results: Sequence[TrialResult],
    info: dict[str, Any] | None = None,
    classes: Sequence[str] | None = None,
) -> dict[str, Any]:
    """The ``summary.json`` object (see the module doc) less ``by_rule``; ``info`` is stored as
    it is; ``classes`` names ``frame_ap``'s keys (default: the four intentions)."""
    summary: dict[str, Any] = {
        **(info or {}),
        "budget_s": DELAY_BUDGET_S,
        "w_reading": W_READING,
        **_group(results),
    }
    summary.update(frame_map(results, classes))
    onsets = [r.onset_delays for r in results if r.onset_delays is not None]
    if onsets:
        o = delay_summary(onsets)
        summary["onset"] = {
            "delays": o["transitions"],
            "within_budget": o["within_budget"],
            "within_window": o["within_window"],
        }
    speeds = sorted({r.meta.speed_mps for r in results})
    summary["by_speed"] = {
        f"{s:g}": _group([r for r in results if r.meta.speed_mps == s]) for s in speeds
    }
    lat = np.concatenate([r.latency_ms for r in results]) if results else np.zeros(0)
    lat = lat[~np.isnan(lat)]  # a batched replay times no decision alone: all NaN
    summary["latency_ms"] = {
        "median": float(np.median(lat)) if lat.size else None,
        "p95": float(np.percentile(lat, 95)) if lat.size else None,
        "max": float(lat.max()) if lat.size else None,
    }
    return summary


def _median(entry: dict[str, Any], name: str) -> float | None:
    return (entry.get("delays", {}).get(name) or {}).get("median_s")


def rules_rows(by_rule: dict[str, dict[str, Any]]) -> list[dict[str, Any]]:
    """The ``rules.csv`` rows: one per rule, its headline figures and median delays against
    JOY, the same against the true onsets (``onset_*``, synthetic data) and the share within
    ±0.64 s per speed (``within_window_<speed>``, ``onset_within_window_<speed>``)."""
    rows = []
    heads = ("acc", *METRICS, "within_window", "within_budget", "missed", "false_switches",
             "false_switches_per_trial", "frame_map")  # fmt: skip
    for name, r in by_rule.items():
        row: dict[str, Any] = {"rule": name, "params": json.dumps(r.get("params", {}))}
        row.update({k: r.get(k) for k in heads})
        for t in TRANSITIONS:
            row[f"median_delay_{t}_s"] = _median(r, t)
            row[f"within_window_{t}"] = (r.get("delays", {}).get(t) or {}).get("within_window")
        onsets = r.get("onsets") or {}
        row.update({f"onset_{k}": onsets.get(k) for k in heads})
        for t in TRANSITIONS:
            row[f"onset_median_delay_{t}_s"] = _median(onsets, t)
            row[f"onset_within_window_{t}"] = (onsets.get("delays", {}).get(t) or {}).get(
                "within_window"
            )
        for speed, group in (r.get("by_speed") or {}).items():
            row[f"within_window_{speed}"] = group.get("within_window")
            row[f"onset_within_window_{speed}"] = (group.get("onsets") or {}).get("within_window")
        rows.append(row)
    return rows


def _num(value: float | None, spec: str) -> str:
    return "—" if value is None else format(value, spec)


def _rule_line(name: str, r: dict[str, Any], budget_s: float) -> str:
    medians = "/".join(_num(_median(r, t), "+.2f") for t in TRANSITIONS if t in r["delays"])
    onsets = r.get("onsets") or {}
    return (
        f"{name:<15}{_num(r['acc'], '.3f'):>7}{_num(r['ia'], '.3f'):>7}"
        f"{_num(r['within_window'], '.1%'):>9}{_num(onsets.get('within_window'), '.1%'):>9}"
        f"{r['missed']:>8}{_num(r['false_switches_per_trial'], '.2f'):>12}"
        f"{_num(r.get('frame_map'), '.3f'):>7}  {medians}"
    )


def rules_text(by_rule: dict[str, dict[str, Any]], budget_s: float = DELAY_BUDGET_S) -> str:
    """The rules side by side, one line each, for the end of ``simulate-trials``: against JOY
    (and the share within the window against the true onsets, synthetic data), then the share
    within the window per speed (JOY / onsets)."""
    window = f"±{budget_s:g} s"
    head = (f"{'rule':<15}{'acc':>7}{'IA':>7}{window:>9}{'onsets':>9}{'missed':>8}"
            f"{'false/trial':>12}{'mAP':>7}")  # fmt: skip
    lines = [head + "  median delays " + "/".join(TRANSITIONS) + " (s)"]
    lines += [_rule_line(name, r, budget_s) for name, r in by_rule.items()]
    speeds = list(dict.fromkeys(s for r in by_rule.values() for s in (r.get("by_speed") or {})))
    if speeds:
        lines.append(f"within {window} per speed (JOY / onsets):")
        lines.append(f"{'rule':<15}" + "".join(f"{s + ' m/s':>16}" for s in speeds))
        for name, r in by_rule.items():
            cells = []
            for s in speeds:
                group = (r.get("by_speed") or {}).get(s) or {}
                joy = _num(group.get("within_window"), ".1%")
                onset = _num((group.get("onsets") or {}).get("within_window"), ".1%")
                cells.append(f"{joy + ' / ' + onset:>16}")
            lines.append(f"{name:<15}" + "".join(cells))
    return "\n".join(lines)


def _csv_value(value: Any) -> Any:
    if value is None or (isinstance(value, float) and math.isnan(value)):
        return ""
    if isinstance(value, float):
        return f"{value:.6g}"
    return value


def _csv_text(rows: Sequence[dict[str, Any]]) -> str:
    buf = io.StringIO()
    if rows:
        writer = csv.DictWriter(buf, fieldnames=list(rows[0]), lineterminator="\n")
        writer.writeheader()
        for row in rows:
            writer.writerow({k: _csv_value(v) for k, v in row.items()})
    return buf.getvalue()


def _rule_columns(name: str, result: TrialResult) -> dict[str, Any]:
    """A trial's figures under one rule, against JOY and (synthetic data) the true onsets."""
    row: dict[str, Any] = {}
    for against, prefix in (("joy", f"{name}_"), ("onsets", f"{name}_onset_")):
        fig = trial_figures(result, against)
        if fig is None:
            continue
        row[f"{prefix}acc"] = fig["acc"]
        row[f"{prefix}ia"] = fig["means"]["ia"]
        row[f"{prefix}false_switches"] = fig["false_switches"]
        row[f"{prefix}within_window"] = within_window(fig["delays"])
        for t in TRANSITIONS:
            row[f"{prefix}delay_{t}_s"] = fig["delays"].get(t)
    return row


def write_trials_csv(
    path: Path,
    results: Sequence[TrialResult],
    by_rule: dict[str, Sequence[TrialResult]] | None = None,
) -> None:
    """One row per trial (empty cell: a missed transition, or no onset on real data); with
    ``by_rule`` (the same trials under each rule) also each rule's ACC, IA, false switches,
    share within ±0.64 s and delays, against JOY (``<rule>_…``) and the true onsets
    (``<rule>_onset_…``)."""
    rows = []
    for i, r in enumerate(results):
        row = r.row()
        for name, rescored in (by_rule or {}).items():
            row.update(_rule_columns(name, rescored[i]))
        rows.append(row)
    write_text(path, _csv_text(rows))


def rules_with_ceiling(summary: dict[str, Any]) -> dict[str, dict[str, Any]]:
    """``by_rule`` followed by the ceiling's rules as ``ceiling <rule>`` (when it has one): the
    rows of ``rules.csv`` and of the CLI's rules table."""
    rows = dict(summary.get("by_rule") or {})
    for name, entry in ((summary.get("ceiling") or {}).get("by_rule") or {}).items():
        rows[f"ceiling {name}"] = entry
    return rows


def write_decisions_csv(path: Path, results: Sequence[TrialResult], classes: Sequence[str]) -> None:
    """One row per decision of every trial: time, ground truth, raw, post-processed, p(class)."""
    rows = []
    for r in results:
        for i in range(r.target.size):
            rows.append(
                {
                    "trial_id": r.meta.trial_id,
                    "time_s": float(r.times_s[i]),
                    "target": int(r.target[i]),
                    "raw": int(r.raw[i]),
                    "post": int(r.post[i]),
                    **{f"p_{c}": float(r.probabilities[i, k]) for k, c in enumerate(classes)},
                    "latency_ms": float(r.latency_ms[i]),
                }
            )
    write_text(path, _csv_text(rows))


def write_rules_csv(path: Path, by_rule: dict[str, dict[str, Any]]) -> None:
    """``rules.csv``: one row per decision rule (see :func:`rules_rows`)."""
    write_text(path, _csv_text(rules_rows(by_rule)))


def write_summary(path: Path, summary: dict[str, Any]) -> None:
    write_json(path, summary)
