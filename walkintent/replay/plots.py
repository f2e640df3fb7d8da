"""Figures of a trial simulation, as the paper's: labels over time and the online metric curves
of one trial, and the delays of every trial per transition type against the budget."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np
from matplotlib.figure import Figure

from walkintent.data.schema import TRANSITIONS
from walkintent.plots import _save
from walkintent.replay.delays import DELAY_BUDGET_S
from walkintent.replay.streaming import TrialResult

__all__ = ["plot_delays", "plot_trial"]

_CURVES = (("ia", "IA", "-"), ("wia", "wIA", "--"), ("ip", "IP", "-."), ("cip", "cIP", ":"))


def plot_trial(result: TrialResult, classes: Sequence[str], out_png: Path, dpi: int = 120) -> Path:
    """Ground truth (dashed), raw predictions (dotted), the decisions after the rule (solid) over
    time, and the four online metric curves below."""
    m = result.meta
    t = result.times_s
    fig = Figure(figsize=(9.0, 5.6), layout="constrained")
    top, bottom = fig.subplots(2, 1, sharex=True, height_ratios=(1.2, 1.0))
    top.step(t, result.raw, where="post", linestyle=":", color="tab:orange", label="predicted")
    top.step(t, result.post, where="post", linestyle="-", color="tab:blue", label="after the rule")
    top.step(t, result.target, where="post", linestyle="--", color="black", label="ground truth")
    top.set_yticks(range(len(classes)), labels=list(classes))
    top.set_ylim(-0.4, len(classes) - 0.6)
    top.legend(loc="upper right", fontsize=8)
    top.grid(True, alpha=0.3)
    delays = ", ".join(
        f"{name} {'missed' if d is None else f'{d:+.2f} s'}" for name, d in result.delays.items()
    )
    top.set_title(
        f"{m.trial_id}: turn {m.circuit.turn}, {m.speed_mps:g} m/s, {m.light} — "
        f"acc {result.acc_raw:.3f} raw, {result.acc_post:.3f} post, "
        f"{result.false_switches} false switches\ndelays: {delays}",
        fontsize=9,
    )
    for key, label, style in _CURVES:
        bottom.plot(t, result.curves[key], style, label=f"{label} (mean {result.means[key]:.3f})")
    bottom.set_ylim(0.0, 1.02)
    bottom.set_xlabel("Time (s)")
    bottom.set_ylabel("Online metric")
    bottom.legend(loc="lower right", fontsize=8, ncol=2)
    bottom.grid(True, alpha=0.3)
    return _save(fig, out_png, dpi)


def plot_delays(
    results: Sequence[TrialResult], out_png: Path, budget_s: float = DELAY_BUDGET_S, dpi: int = 120
) -> Path:
    """Every trial's delay per transition type, by speed, with the budget and the window's lower
    bound (a detection below it is too early to count); missed ones counted in the axis labels."""
    speeds = sorted({r.meta.speed_mps for r in results})
    fig = Figure(figsize=(8.0, 4.2), layout="constrained")
    ax = fig.add_subplot()
    width = 0.8 / max(len(speeds), 1)
    labels = []
    for k, name in enumerate(TRANSITIONS):
        missed = sum(1 for r in results if name in r.delays and r.delays[name] is None)
        labels.append(f"{name}\n({missed} missed)" if missed else name)
        for j, s in enumerate(speeds):
            values = [r.delays.get(name) for r in results if r.meta.speed_mps == s]
            found = np.array([v for v in values if v is not None], dtype=np.float64)
            x = k + (j - (len(speeds) - 1) / 2) * width
            jitter = np.linspace(-0.3, 0.3, found.size) * width if found.size > 1 else 0.0 * found
            ax.plot(
                x + jitter,
                found,
                "o",
                markersize=3,
                alpha=0.7,
                color=f"C{j}",
                label=f"{s:g} m/s" if k == 0 else None,
            )
    ax.axhline(budget_s, color="red", linestyle="--", label=f"budget {budget_s:g} s")
    ax.axhline(-budget_s, color="red", linestyle=":", label=f"window ±{budget_s:g} s")
    ax.axhline(0.0, color="grey", linewidth=0.8)
    ax.set_xticks(range(len(TRANSITIONS)), labels=labels)
    ax.set_ylabel("Delay (s), negative = early")
    ax.set_title(f"Transition delays of {len(results)} trials (decisions after the rule)")
    ax.grid(True, axis="y", alpha=0.3)
    ax.legend(fontsize=8)
    return _save(fig, out_png, dpi)
