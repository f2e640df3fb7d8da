"""Training-curve and confusion-matrix figures."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from matplotlib.image import imread

from walkintent.errors import ConfigError, WalkIntentError
from walkintent.plots import plot_confusion, plot_training_curves, read_epoch_metrics

# The sparse layout of Lightning's CSVLogger: each log call site writes its own rows.
METRICS = """\
epoch,step,train/acc,train/loss,train/loss_step,val/acc,val/f1,val/loss
0,9,,,1.50,,,
0,19,,,1.30,,,
0,19,,,,0.40,0.35,1.20
0,19,0.30,1.40,,,,
1,29,,,1.00,,,
1,39,,,0.90,,,
1,39,,,,0.60,0.55,0.95
1,39,0.55,0.95,,,,
2,59,,,,0.70,0.66,0.80
2,59,0.72,0.70,,,,
"""

SEGMENTATION = """\
epoch,step,train/dice,train/loss,val/dice,val/loss
0,4,0.50,0.60,,
0,4,,,0.55,0.58
1,9,0.70,0.40,,
1,9,,,0.68,0.42
"""


def _write(tmp_path: Path, text: str) -> Path:
    path = tmp_path / "metrics.csv"
    path.write_text(text)
    return path


def _assert_png(path: Path) -> np.ndarray:
    assert path.is_file() and path.stat().st_size > 0
    image = imread(path)
    assert image.ndim == 3 and image.shape[0] > 50 and image.shape[1] > 50
    assert not [p for p in path.parent.iterdir() if p.name.startswith(".")]  # no temp file
    return image


def test_read_epoch_metrics_sparse_layout(tmp_path: Path) -> None:
    series = read_epoch_metrics(_write(tmp_path, METRICS))
    assert series["val/acc"] == {0: 0.40, 1: 0.60, 2: 0.70}
    assert series["train/acc"] == {0: 0.30, 1: 0.55, 2: 0.72}
    assert series["train/loss"] == {0: 1.40, 1: 0.95, 2: 0.70}  # the epoch value, not steps
    assert series["train/loss_step"] == pytest.approx({0: 1.40, 1: 0.95})  # per-epoch mean


def test_training_curves_png(tmp_path: Path) -> None:
    out = plot_training_curves(_write(tmp_path, METRICS), tmp_path / "figs" / "curves.png")
    image = _assert_png(out)
    assert image.shape[1] > image.shape[0]  # two panels side by side


def test_training_curves_missing_columns(tmp_path: Path) -> None:
    text = "epoch,step,train/acc,train/loss\n0,9,0.3,1.4\n1,19,0.5,1.0\n"  # no validation
    metrics = _write(tmp_path, text)
    _assert_png(plot_training_curves(metrics, tmp_path / "a.png"))
    # a pair with no column at all is left out; only an empty figure is an error
    wide = plot_training_curves(metrics, tmp_path / "b.png", pairs=[("train/acc", "val/acc")])
    narrow = plot_training_curves(
        metrics, tmp_path / "c.png", pairs=[("train/acc", "val/acc"), ("train/dice", "val/dice")]
    )
    assert imread(wide).shape == imread(narrow).shape
    with pytest.raises(WalkIntentError, match="none of train/dice"):
        plot_training_curves(metrics, tmp_path / "d.png", pairs=[("train/dice", "val/dice")])
    assert not (tmp_path / "d.png").exists()


def test_training_curves_segmentation_pairs(tmp_path: Path) -> None:
    pairs = (("train/dice", "val/dice"), ("train/loss", "val/loss"))
    _assert_png(plot_training_curves(_write(tmp_path, SEGMENTATION), tmp_path / "s.png", pairs))


def test_training_curves_rejects_non_metrics_file(tmp_path: Path) -> None:
    with pytest.raises(WalkIntentError, match="epoch"):
        plot_training_curves(_write(tmp_path, "a,b\n1,2\n"), tmp_path / "x.png")
    with pytest.raises(WalkIntentError, match="no such"):
        plot_training_curves(tmp_path / "missing.csv", tmp_path / "x.png")


@pytest.mark.parametrize("normalise", [True, False])
def test_confusion_png(tmp_path: Path, normalise: bool) -> None:
    matrix = np.array([[17, 2, 1, 0], [3, 40, 0, 1], [0, 1, 9, 0], [0, 0, 0, 0]])  # an empty row
    classes = ["stop", "walk", "turn_right", "turn_left"]
    out = plot_confusion(matrix, classes, str(tmp_path / "cm.png"), normalise=normalise, title="t")
    _assert_png(Path(out))


def test_confusion_rejects_bad_shapes(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match=r"\[3, 3\]"):
        plot_confusion(np.eye(4), ["a", "b", "c"], tmp_path / "cm.png")
    with pytest.raises(ConfigError, match=">= 0"):
        plot_confusion(-np.eye(2), ["a", "b"], tmp_path / "cm.png")
    assert list(tmp_path.iterdir()) == []
