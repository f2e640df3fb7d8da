"""Issue 13's fidelity choices: both readings of the w of wIA/cIP in a simulation's summary, and
the learning-rate plateau cut after as many epochs as Keras' ReduceLROnPlateau."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from walkintent.data.schema import Circuit, TrialMeta
from walkintent.metrics.functional.online import online_curves
from walkintent.replay.report import rules_rows, summarize_results
from walkintent.replay.scoring import rule_report
from walkintent.replay.streaming import METRIC_KEYS, TrialResult, online_figures

# --- the two readings of w in summary.json -----------------------------------------------------


def _trial(i: int, target: np.ndarray, post: np.ndarray, raw: np.ndarray) -> TrialResult:
    """A simulated trial made by hand (no network): what the summary reads from it."""
    n = target.size
    meta = TrialMeta(f"t{i}", participant=3, circuit=Circuit("right", "wide"),
                     speed_mps=0.5 + 0.5 * (i % 2), light="day", n_frames=n)  # fmt: skip
    figures = online_figures(post, target, 4)
    return TrialResult(
        meta=meta,
        times_s=np.arange(n) / 15.0,
        target=target,
        raw=raw,
        post=post,
        probabilities=np.eye(4, dtype=np.float32)[raw],
        latency_ms=np.ones(n),
        curves=figures["curves"],
        means=figures["means"],
        raw_means=online_figures(raw, target, 4)["means"],
        transitions={},
        delays={},
        false_switches=0,
        onset_transitions=None,
        onset_delays=None,
    )


def _results() -> list[TrialResult]:
    rng = np.random.default_rng(0)
    out = []
    for i in range(4):
        target = np.repeat([0, 1, 2, 1, 0], rng.integers(4, 9, size=5))
        post = np.where(rng.random(target.size) < 0.2, rng.integers(0, 4, target.size), target)
        raw = np.where(rng.random(target.size) < 0.3, rng.integers(0, 4, target.size), target)
        out.append(_trial(i, target, post, raw))
    return out


def _mean_of_means(results: list[TrialResult], key: str, reading: str, raw: bool = False):
    """Independently: each trial's mean curve value, then the mean over the trials."""
    metric = key.removesuffix("_micro")
    values = []
    for r in results:
        decisions = r.raw if raw else r.post
        curve = online_curves(decisions, r.target, 4, w_reading=reading)[metric]
        values.append(float(curve.mean()))
    return float(np.mean(values))


def test_summary_reports_both_readings_and_names_the_default() -> None:
    results = _results()
    summary = summarize_results(results, {"rule": "paper"})
    assert summary["w_reading"] == "per_class"
    for key in ("ia", "wia", "ip", "cip"):
        assert summary[key] == pytest.approx(_mean_of_means(results, key, "per_class"))
        assert summary["raw"][key] == pytest.approx(
            _mean_of_means(results, key, "per_class", raw=True)
        )
    for key in ("wia_micro", "cip_micro"):
        assert summary[key] == pytest.approx(_mean_of_means(results, key, "micro"))
        assert summary["raw"][key] == pytest.approx(_mean_of_means(results, key, "micro", True))
    assert summary["wia"] != pytest.approx(summary["wia_micro"])  # the readings differ here
    # the micro reading is a function of the running accuracy: wIA = (1 + 5a)/6 per instant
    r = results[0]
    a = np.cumsum(r.post == r.target) / np.arange(1, r.target.size + 1)
    np.testing.assert_allclose(r.curves["wia_micro"], (1 + 5 * a) / 6)
    for speed in summary["by_speed"].values():
        assert set(METRIC_KEYS) <= set(speed)
    entry = rule_report(results)
    assert entry["wia_micro"] == summary["wia_micro"] and entry["wia"] == summary["wia"]
    row = rules_rows({"paper": entry})[0]
    assert {"wia", "cip", "wia_micro", "cip_micro"} <= set(row)
    assert {"wia_micro", "cip_micro", "wia_micro_raw"} <= set(r.row())


def test_all_correct_trials_score_one_in_both_readings() -> None:
    target = np.repeat([0, 1, 3, 1, 0], 6)
    summary = summarize_results([_trial(0, target, target.copy(), target.copy())])
    for key in METRIC_KEYS:
        assert summary[key] == pytest.approx(1.0), key


def test_online_figures_curves_are_the_functional_curves() -> None:
    target = np.repeat([0, 1, 2, 1, 0], 5)
    post = target.copy()
    post[[3, 7, 12, 20]] = [1, 2, 1, 3]
    figures = online_figures(post, target, 4)
    assert set(figures["curves"]) == set(METRIC_KEYS) == set(figures["means"])
    per_class = online_curves(torch.from_numpy(post), torch.from_numpy(target))
    micro = online_curves(post, target, w_reading="micro")
    np.testing.assert_array_equal(figures["curves"]["wia"], per_class["wia"].numpy())
    np.testing.assert_array_equal(figures["curves"]["cip_micro"], micro["cip"].numpy())
