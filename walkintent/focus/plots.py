"""The focus figure: inputs with the Grad-CAM heatmap overlaid and the mask outlined.

Drawn on a bare :class:`matplotlib.figure.Figure` (Agg canvas) and written atomically, as
:mod:`walkintent.plots`.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np
from matplotlib.figure import Figure

from walkintent.plots import _save

__all__ = ["plot_focus_grid"]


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
