"""What a trial simulation writes: ``trials.csv``, ``decisions.csv`` and ``summary.json``.

``summary.json`` holds, over the simulated trials:

* ``ia, wia, ip, cip`` — the mean over trials of each trial's mean curve value (the paper's
  "average online metrics") of the post-processed decisions, ``raw`` the same of the raw
  decisions, ``acc_raw`` / ``acc_post`` the mean accuracies;
* ``delays`` — per transition type: the median (and mean) delay of the detected ones, how many
  were detected and missed, and the share within the budget (a missed one counts as not within);
* ``within_budget`` — the share of all transitions detected within the 0.64 s budget;
* ``onset`` — the same delays against the true intention onsets (synthetic data only);
* ``by_speed`` — the metrics, delays and budget share per walking speed;
* ``latency_ms`` — median, p95 and max per-decision latency of this run.

Files are written to a temporary name and renamed, so an interrupted run leaves no half file.
"""

from __future__ import annotations

import csv
import io
import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from walkintent.atomic import write_json, write_text
from walkintent.data.schema import TRANSITIONS
from walkintent.replay.delays import DELAY_BUDGET_S
from walkintent.replay.simulate import TrialResult

__all__ = ["delay_summary", "summarize_results", "write_decisions_csv", "write_trials_csv"]

METRICS = ("ia", "wia", "ip", "cip")


def _nanmean(values: Sequence[float]) -> float | None:
    arr = np.asarray(values, dtype=np.float64)
    arr = arr[~np.isnan(arr)]
    return float(arr.mean()) if arr.size else None


def delay_summary(
    delays: Sequence[dict[str, float | None]], budget_s: float = DELAY_BUDGET_S
) -> dict[str, Any]:
    """Per transition: median/mean delay of the detected, detected/missed counts, budget share;
    plus ``within_budget`` over all transitions (missed ones count as not within)."""
    out: dict[str, Any] = {}
    total = within = 0
    for name in TRANSITIONS:
        present = [d[name] for d in delays if name in d]
        found = np.array([v for v in present if v is not None], dtype=np.float64)
        ok = int((found <= budget_s + 1e-9).sum())
        total += len(present)
        within += ok
        out[name] = {
            "median_s": float(np.median(found)) if found.size else None,
            "mean_s": float(found.mean()) if found.size else None,
            "detected": int(found.size),
            "missed": len(present) - int(found.size),
            "within_budget": ok / len(present) if present else None,
        }
    return {"transitions": out, "within_budget": within / total if total else None}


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
    }


def summarize_results(
    results: Sequence[TrialResult], info: dict[str, Any] | None = None
) -> dict[str, Any]:
    """The ``summary.json`` object (see the module doc); ``info`` is stored as it is."""
    summary: dict[str, Any] = {**(info or {}), "budget_s": DELAY_BUDGET_S, **_group(results)}
    onsets = [r.onset_delays for r in results if r.onset_delays is not None]
    if onsets:
        o = delay_summary(onsets)
        summary["onset"] = {"delays": o["transitions"], "within_budget": o["within_budget"]}
    speeds = sorted({r.meta.speed_mps for r in results})
    summary["by_speed"] = {
        f"{s:g}": _group([r for r in results if r.meta.speed_mps == s]) for s in speeds
    }
    lat = np.concatenate([r.latency_ms for r in results]) if results else np.zeros(0)
    summary["latency_ms"] = {
        "median": float(np.median(lat)) if lat.size else None,
        "p95": float(np.percentile(lat, 95)) if lat.size else None,
        "max": float(lat.max()) if lat.size else None,
    }
    return summary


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


def write_trials_csv(path: Path, results: Sequence[TrialResult]) -> None:
    """One row per trial (empty cell: a missed transition, or no onset on real data)."""
    write_text(path, _csv_text([r.row() for r in results]))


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


def write_summary(path: Path, summary: dict[str, Any]) -> None:
    write_json(path, summary)
