"""Intention metrics as torchmetrics ``Metric`` objects sharing one confusion-matrix state.

Each metric accumulates a ``[C, C]`` int64 confusion matrix (``dist_reduce_fx="sum"``, so DDP
syncs it exactly) and derives its value in ``compute``; the formulas and zero-division
conventions are in :mod:`walkintent.metrics.functional.classification`. ``update`` takes
logits/probabilities ``[B, C]`` (argmax) or class indices ``[B]``, and targets ``[B]``.
"""

from __future__ import annotations

from typing import Any

import torch
from torch import Tensor
from torchmetrics import Metric

from walkintent.metrics.functional.classification import (
    _accuracy_compute,
    _confusion_matrix_update,
    _macro_f1_compute,
    _macro_precision_compute,
    _macro_recall_compute,
    _paper_f1_compute,
)

__all__ = [
    "IntentAccuracy",
    "IntentConfusionMatrix",
    "IntentMetrics",
    "MacroF1",
    "MacroPrecision",
    "MacroRecall",
    "PaperF1",
]


class _ConfusionMatrixMetric(Metric):
    """Base: the confusion-matrix state and its update."""

    is_differentiable = False
    higher_is_better: bool | None = True
    full_state_update = False

    confmat: Tensor

    def __init__(self, num_classes: int = 4, **kwargs: Any) -> None:
        super().__init__(**kwargs)
        if num_classes < 2:
            raise ValueError(f"num_classes must be >= 2, got {num_classes}")
        self.num_classes = num_classes
        self.add_state(
            "confmat",
            default=torch.zeros(num_classes, num_classes, dtype=torch.long),
            dist_reduce_fx="sum",
        )

    def update(self, preds: Tensor, target: Tensor) -> None:
        self.confmat += _confusion_matrix_update(preds, target, self.num_classes)


class IntentConfusionMatrix(_ConfusionMatrixMetric):
    """The ``[C, C]`` confusion matrix (rows: true class, columns: predicted)."""

    higher_is_better = None

    def compute(self) -> Tensor:
        return self.confmat.clone()


class IntentAccuracy(_ConfusionMatrixMetric):
    """ACC = correct / total."""

    def compute(self) -> Tensor:
        return _accuracy_compute(self.confmat)


class MacroPrecision(_ConfusionMatrixMetric):
    """Mean over classes of TP / (TP + FP); a class never predicted counts 0 (sklearn
    ``zero_division=0``); classes absent from targets and predictions are left out."""

    def compute(self) -> Tensor:
        return _macro_precision_compute(self.confmat)


class MacroRecall(_ConfusionMatrixMetric):
    """Mean over classes of TP / (TP + FN), same conventions as :class:`MacroPrecision`."""

    def compute(self) -> Tensor:
        return _macro_recall_compute(self.confmat)


class PaperF1(_ConfusionMatrixMetric):
    """The paper's F1: ``2PR / (P + R)`` of the *macro* precision P and recall R.

    Not the usual macro-F1 (:class:`MacroF1`, the mean of per-class F1), which is lower or equal
    in general; report this one to compare with the paper's tables.
    """

    def compute(self) -> Tensor:
        return _paper_f1_compute(self.confmat)


class MacroF1(_ConfusionMatrixMetric):
    """Mean over classes of the per-class F1 (sklearn ``f1_score(average="macro")``)."""

    def compute(self) -> Tensor:
        return _macro_f1_compute(self.confmat)


class IntentMetrics(_ConfusionMatrixMetric):
    """All the paper's numbers from one state: a dict with ``acc, precision, recall, f1
    (the paper's), macro_f1, wrong_pct (100 × (1 − acc)), confusion``.

    One metric rather than a ``MetricCollection`` of six so the confusion matrix is counted once.
    ``confusion`` is a ``[C, C]`` tensor: pass :meth:`scalars` of the result to ``log_dict``.
    """

    higher_is_better = None  # mixed: wrong_pct is lower-is-better

    def compute(self) -> dict[str, Tensor]:
        acc = _accuracy_compute(self.confmat)
        return {
            "acc": acc,
            "precision": _macro_precision_compute(self.confmat),
            "recall": _macro_recall_compute(self.confmat),
            "f1": _paper_f1_compute(self.confmat),
            "macro_f1": _macro_f1_compute(self.confmat),
            "wrong_pct": 100.0 * (1.0 - acc),
            "confusion": self.confmat.clone(),
        }

    @staticmethod
    def scalars(result: dict[str, Tensor]) -> dict[str, Tensor]:
        """The scalar entries of a :meth:`compute` result (everything but ``confusion``)."""
        return {k: v for k, v in result.items() if v.ndim == 0}
