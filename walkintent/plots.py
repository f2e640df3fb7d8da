"""Result figures: training curves from a CSVLogger ``metrics.csv`` and confusion matrices.

Figures are drawn on a bare :class:`matplotlib.figure.Figure` with the Agg canvas (no
``pyplot``, no global backend switch, no display needed) and written atomically: a temporary
name beside the PNG, renamed once complete.
"""

from __future__ import annotations

import csv
import math
from collections import defaultdict
from collections.abc import Sequence
from pathlib import Path

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.ticker import MaxNLocator

from walkintent.atomic import atomic_path
from walkintent.errors import ConfigError, WalkIntentError

__all__ = ["plot_confusion", "plot_training_curves", "read_epoch_metrics"]

DEFAULT_PAIRS: tuple[tuple[str, str], ...] = (("train/acc", "val/acc"), ("train/loss", "val/loss"))
_TITLES = {"acc": "Accuracy", "loss": "Loss", "dice": "Dice", "f1": "F1 score", "iou": "IoU"}
_STAGES = {"train": "training", "val": "validation", "test": "test"}


def read_epoch_metrics(metrics_csv: Path | str) -> dict[str, dict[int, float]]:
    """``{column: {epoch: value}}`` from a Lightning ``CSVLogger`` ``metrics.csv``.

    The file is sparse: every ``log`` call site writes its own rows, so epoch-level training and
    validation values sit on different rows with the other cells empty.  A column with several
    values in one epoch (logged per step) is averaged over that epoch.  Lightning's ``_epoch``
    suffix (``on_step=True, on_epoch=True``) is dropped, so ``train/loss_epoch`` is read as
    ``train/loss``, preferred over the per-step ``train/loss_step``.
    """
    path = Path(metrics_csv)
    if not path.is_file():
        raise WalkIntentError(f"{path}: no such metrics file")
    sums: dict[str, dict[int, list[float]]] = defaultdict(lambda: defaultdict(list))
    with path.open(newline="", encoding="utf-8") as handle:
        reader = csv.DictReader(handle)
        if reader.fieldnames is None or "epoch" not in reader.fieldnames:
            raise WalkIntentError(f"{path}: not a Lightning metrics.csv (no 'epoch' column)")
        for row in reader:
            epoch_text = (row.get("epoch") or "").strip()
            if not epoch_text:
                continue
            epoch = int(float(epoch_text))
            for column, text in row.items():
                if column in ("epoch", "step") or column is None or text in (None, ""):
                    continue
                try:
                    value = float(text)
                except ValueError:
                    continue
                if math.isfinite(value):
                    sums[column][epoch].append(value)
    series = {c: {e: float(np.mean(v)) for e, v in sorted(per.items())} for c, per in sums.items()}
    for column in list(series):
        if column.endswith("_epoch"):
            series[column.removesuffix("_epoch")] = series.pop(column)
    for column in list(series):
        if column.endswith("_step") and column.removesuffix("_step") not in series:
            series[column.removesuffix("_step")] = series.pop(column)
    return series


def _title(key: str) -> str:
    name = key.rsplit("/", 1)[-1]
    return _TITLES.get(name, name)


def _label(key: str) -> str:
    stage = key.split("/", 1)[0] if "/" in key else key
    return _STAGES.get(stage, stage)


def _save(fig: Figure, out_png: Path, dpi: int) -> Path:
    FigureCanvasAgg(fig)
    with atomic_path(out_png) as tmp:
        fig.savefig(tmp, format="png", dpi=dpi, bbox_inches="tight")
    return out_png


def plot_training_curves(
    metrics_csv: Path | str,
    out_png: Path | str,
    pairs: Sequence[tuple[str, str]] = DEFAULT_PAIRS,
    title: str | None = None,
    dpi: int = 150,
) -> Path:
    """Per-epoch training vs validation curves, one panel per ``(train_key, val_key)`` pair.

    The paper's appendix figures: accuracy and loss (segmentation runs pass e.g.
    ``(("train/dice", "val/dice"), ("train/loss", "val/loss"))``).  A missing column is left out
    of its panel and a pair with neither column is left out of the figure; only when no pair has
    any data is :class:`~walkintent.errors.WalkIntentError` raised.  Epochs are Lightning's
    (0-based, as in checkpoint names).
    """
    metrics_csv, out_png = Path(metrics_csv), Path(out_png)
    series = read_epoch_metrics(metrics_csv)
    panels = [pair for pair in pairs if any(series.get(key) for key in pair)]
    if not panels:
        wanted = ", ".join(key for pair in pairs for key in pair)
        have = ", ".join(sorted(series)) or "none"
        raise WalkIntentError(f"{metrics_csv}: none of {wanted} logged (columns: {have})")
    fig = Figure(figsize=(5.0 * len(panels), 3.8), layout="constrained")
    for k, pair in enumerate(panels):
        ax = fig.add_subplot(1, len(panels), k + 1)
        for key, style in zip(pair, ("-o", "--s"), strict=False):
            values = series.get(key)
            if not values:
                continue
            ax.plot(list(values), list(values.values()), style, markersize=3, label=_label(key))
        ax.set_xlabel("Epoch")
        ax.set_ylabel(_title(pair[0]))
        ax.set_title(_title(pair[0]))
        ax.xaxis.set_major_locator(MaxNLocator(integer=True))
        ax.grid(True, alpha=0.3)
        ax.legend()
    if title:
        fig.suptitle(title)
    return _save(fig, out_png, dpi)


def plot_confusion(
    matrix: object,
    classes: Sequence[str],
    out_png: Path | str,
    normalise: bool = True,
    title: str = "Confusion matrix",
    dpi: int = 150,
) -> Path:
    """Heatmap of a ``[C, C]`` confusion matrix, rows = true class, columns = predicted class.

    ``normalise`` divides each row by its total (per-class recall on the diagonal; an empty row
    stays 0) and annotates each cell with the rate and, for integer counts, the count.
    """
    out_png = Path(out_png)
    counts = np.asarray(matrix, dtype=np.float64)
    n = len(classes)
    if counts.ndim != 2 or counts.shape != (n, n):
        raise ConfigError(
            f"confusion matrix must be [{n}, {n}] for {n} classes, got {counts.shape}"
        )
    if (counts < 0).any() or not np.isfinite(counts).all():
        raise ConfigError("confusion matrix entries must be finite and >= 0")
    integral = bool(np.all(counts == np.round(counts)))
    if normalise:
        totals = counts.sum(axis=1, keepdims=True)
        shown = np.divide(counts, totals, out=np.zeros_like(counts), where=totals > 0)
        vmax = 1.0
    else:
        shown = counts
        vmax = max(float(counts.max()), 1.0)

    side = max(4.0, 0.9 * n + 2.0)
    fig = Figure(figsize=(side + 1.0, side), layout="constrained")
    ax = fig.add_subplot()
    image = ax.imshow(shown, cmap="Blues", vmin=0.0, vmax=vmax)
    fig.colorbar(image, ax=ax, fraction=0.046, pad=0.04, label="rate" if normalise else "count")
    for i in range(n):
        for j in range(n):
            if normalise:
                text = f"{shown[i, j]:.2f}"
                if integral:
                    text += f"\n({int(counts[i, j])})"
            else:
                text = f"{int(counts[i, j])}" if integral else f"{counts[i, j]:.3g}"
            colour = "white" if shown[i, j] > 0.5 * vmax else "black"
            ax.text(j, i, text, ha="center", va="center", color=colour, fontsize=9)
    ax.set_xticks(range(n), labels=list(classes), rotation=45, ha="right")
    ax.set_yticks(range(n), labels=list(classes))
    ax.set_xlabel("Predicted class")
    ax.set_ylabel("True class")
    ax.set_title(title)
    return _save(fig, out_png, dpi)
