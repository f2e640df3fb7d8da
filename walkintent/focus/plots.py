"""The focus figure: inputs with the Grad-CAM heatmap overlaid and the mask outlined.

Drawn on a bare :class:`matplotlib.figure.Figure` (Agg canvas) and written atomically, as
:mod:`walkintent.plots`.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np
from matplotlib.figure import Figure

from walkintent.focus.spans import CamSpan, TrialDecisions, span_labels
from walkintent.plots import _save

__all__ = ["plot_cam_sequences", "plot_focus_grid"]


def plot_focus_grid(
    images: np.ndarray,
    heatmaps: np.ndarray,
    masks: np.ndarray,
    titles: Sequence[str],
    out_png: Path | str,
    *,
    rows: Sequence[str] = ("best", "worst"),
    dpi: int = 120,
) -> Path:
    """A grid with one row per name in ``rows``; ``images [N, H, W, 3]`` in [0, 1], ``heatmaps``
    and ``masks`` ``[N, H, W]``; the N panels fill the rows in order (N divisible by rows)."""
    n = len(images)
    n_rows = max(1, len(rows))
    n_cols = max(1, -(-n // n_rows))
    fig = Figure(figsize=(2.2 * n_cols, 2.4 * n_rows))
    axes = fig.subplots(n_rows, n_cols, squeeze=False)
    for i, ax in enumerate(axes.flat):
        ax.set_axis_off()
        if i >= n:
            continue
        ax.imshow(np.clip(images[i], 0, 1), interpolation="nearest")
        ax.imshow(heatmaps[i], cmap="jet", alpha=0.45, vmin=0, vmax=1, interpolation="bilinear")
        if masks[i].max() > 0 and masks[i].min() < 1:
            ax.contour(masks[i], levels=[0.5], colors="white", linewidths=1.0)
        ax.set_title(titles[i], fontsize=7)
    for r, name in enumerate(rows):
        axes[r, 0].text(
            -0.08,
            0.5,
            name,
            transform=axes[r, 0].transAxes,
            rotation=90,
            ha="right",
            va="center",
            fontsize=9,
        )
    return _save(fig, Path(out_png), dpi)


#: The paper's short class names (0 = stop, 1 = walk, 2 = TR, 3 = TL).
SHORT_CLASSES = ("stop", "walk", "TR", "TL")

#: Title colours of the paper's Grad-CAM figures: the first prediction of the action that
#: begins (green), its first ground-truth frame (blue), a raw prediction the rule did not accept
#: (orange).
ROLE_COLOURS = {"first": "tab:green", "gt": "tab:blue", "noise": "tab:orange", "": "black"}

TRANSITION_NAMES = {
    "walk": "stop → walk",
    "turn": "walk → turn",
    "walk_after_turn": "turn → walk",
    "stop": "walk → stop",
}


def _short(label: int) -> str:
    return SHORT_CLASSES[label] if 0 <= label < len(SHORT_CLASSES) else str(label)


def plot_cam_sequences(
    rows: Sequence[tuple[CamSpan, np.ndarray, np.ndarray]],
    decisions: TrialDecisions,
    out_png: Path,
    *,
    title: str = "",
    dpi: int = 110,
) -> Path:
    """The paper's Grad-CAM figure of one trial: one row per transition (a
    :class:`~walkintent.focus.spans.CamSpan`, its images ``[N, H, W, 3]`` and heatmaps
    ``[N, H, W]``), temporally ordered, each panel titled with its time, ground truth and
    prediction, coloured by its role (legend at the bottom)."""
    n_rows = max(1, len(rows))
    n_cols = max([1, *(len(r[0].indices) for r in rows)])
    fig = Figure(figsize=(1.7 * n_cols + 1.2, 2.0 * n_rows + 0.9))
    axes = fig.subplots(n_rows, n_cols, squeeze=False)
    for ax in axes.flat:
        ax.set_axis_off()
    for r, (span, images, heat) in enumerate(rows):
        roles = span_labels(span, decisions)
        for c, (i, role) in enumerate(zip(span.indices, roles, strict=True)):
            ax = axes[r, c]
            ax.imshow(np.clip(images[c], 0, 1), interpolation="nearest")
            ax.imshow(heat[c], cmap="jet", alpha=0.45, vmin=0, vmax=1, interpolation="bilinear")
            t = float(decisions.times_s[i])
            gt, pred = _short(int(decisions.target[i])), _short(int(decisions.raw[i]))
            text = f"{t:.2f} s\nGT {gt} · P {pred}"
            ax.set_title(text, fontsize=7, color=ROLE_COLOURS[role])
        steps = span.delay_decisions
        if span.detection is None:
            delay = "missed"
        else:
            dt = float(decisions.times_s[span.detection] - decisions.times_s[span.ground_truth])
            delay = f"{dt:+.2f} s ({steps:+d} decisions)"
        axes[r, 0].text(-0.1, 0.5, f"{TRANSITION_NAMES.get(span.name, span.name)}\n{delay}",
                        transform=axes[r, 0].transAxes, rotation=90, ha="right", va="center",
                        fontsize=8)  # fmt: skip
    legend = (
        "green: first accepted prediction of the action that begins; blue: its first "
        "ground-truth frame; orange: a raw prediction the decision rule did not accept "
        "(P = the network's prediction, GT = ground truth). Each row starts two decisions "
        "before the span; long spans are thinned."
    )
    fig.text(0.5, 0.01, legend, ha="center", va="bottom", fontsize=7, wrap=True)
    if title:
        fig.suptitle(title, fontsize=9)
    fig.subplots_adjust(left=0.08, right=0.99, top=0.9 if title else 0.95, bottom=0.12,
                        hspace=0.5, wspace=0.08)  # fmt: skip
    return _save(fig, Path(out_png), dpi)
