"""Intention metrics as torchmetrics ``Metric`` objects sharing one confusion-matrix state.

Each metric accumulates a ``[C, C]`` int64 confusion matrix (``dist_reduce_fx="sum"``, so DDP
syncs it exactly) and derives its value in ``compute``; the formulas and zero-division
conventions are in :mod:`walkintent.metrics.functional.classification`. ``update`` takes
logits/probabilities ``[B, C]`` (argmax) or class indices ``[B]``, and targets ``[B]``.

:class:`KerasPrecision`, :class:`KerasRecall` and :class:`KerasF1` are the micro precision and
recall of the probabilities thresholded at 0.5 (Keras' default ``Precision()`` /
``Recall()``, the columns the paper's tables report): their state is the pooled TP, FP, FN
(``[3]`` int64, summed under DDP). :class:`IntentMetrics` carries both states.
"""

from __future__ import annotations

from typing import Any

import torch
from torch import Tensor
from torchmetrics import Metric

from walkintent.metrics.base import check_num_classes
from walkintent.metrics.functional.classification import (
    SCORES,
    _accuracy_compute,
    _confusion_matrix_update,
    _keras_f1_compute,
    _keras_precision_compute,
    _keras_recall_compute,
    _macro_f1_compute,
    _macro_precision_compute,
    _macro_recall_compute,
    _paper_f1_compute,
    _thresholded_stats_update,
)

__all__ = [
    "IntentAccuracy",
    "IntentConfusionMatrix",
    "IntentMetrics",
    "KerasF1",
    "KerasPrecision",
    "KerasRecall",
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
        check_num_classes(num_classes)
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


def _check_threshold(threshold: float, scores: str) -> None:
    if not 0.0 <= threshold < 1.0:
        raise ValueError(f"threshold must be in [0, 1), got {threshold}")
    if scores not in SCORES:
        raise ValueError(f"scores must be one of {SCORES}, got {scores!r}")


class _ThresholdedMetric(Metric):
    """Base: the pooled TP, FP, FN of the thresholded one-hot predictions (Keras' counts).

    ``scores``: ``"logits"`` (softmax first), ``"probabilities"``, or ``"auto"`` (see
    :mod:`walkintent.metrics.functional.classification`).
    """

    is_differentiable = False
    higher_is_better: bool | None = True
    full_state_update = False

    stats: Tensor

    def __init__(
        self,
        num_classes: int = 4,
        threshold: float = 0.5,
        scores: str = "auto",
        **kwargs: Any,
    ) -> None:
        super().__init__(**kwargs)
        check_num_classes(num_classes)
        _check_threshold(threshold, scores)
        self.num_classes, self.threshold, self.scores = num_classes, threshold, scores
        self.add_state("stats", default=torch.zeros(3, dtype=torch.long), dist_reduce_fx="sum")

    def update(self, preds: Tensor, target: Tensor) -> None:
        self.stats += _thresholded_stats_update(
            preds, target, self.num_classes, self.threshold, self.scores
        )


class KerasPrecision(_ThresholdedMetric):
    """Micro TP / (TP + FP) over the probabilities thresholded at 0.5 (Keras ``Precision()``)."""

    def compute(self) -> Tensor:
        return _keras_precision_compute(self.stats)


class KerasRecall(_ThresholdedMetric):
    """Micro TP / (TP + FN) over the probabilities thresholded at 0.5 (Keras ``Recall()``)."""

    def compute(self) -> Tensor:
        return _keras_recall_compute(self.stats)


class KerasF1(_ThresholdedMetric):
    """``2PR / (P + R)`` of :class:`KerasPrecision` and :class:`KerasRecall`."""

    def compute(self) -> Tensor:
        return _keras_f1_compute(self.stats)


class IntentMetrics(_ConfusionMatrixMetric):
    """All the paper's numbers from two states: a dict with ``acc, precision, recall, f1
    (the paper's), macro_f1, wrong_pct (100 × (1 − acc)), confusion`` from the confusion
    matrix, and ``precision_keras, recall_keras, f1_keras`` (thresholded micro, the columns
    that compare with the paper's tables) from the pooled thresholded counts.

    One metric rather than a ``MetricCollection`` so each state is counted once.
    ``confusion`` is a ``[C, C]`` tensor: pass :meth:`scalars` of the result to ``log_dict``.
    ``threshold`` and ``scores`` are those of :class:`KerasPrecision`; a LightningModule that
    passes logits says ``scores="logits"``.
    """

    higher_is_better = None  # mixed: wrong_pct is lower-is-better

    keras_stats: Tensor

    def __init__(
        self,
        num_classes: int = 4,
        threshold: float = 0.5,
        scores: str = "auto",
        **kwargs: Any,
    ) -> None:
        super().__init__(num_classes, **kwargs)
        _check_threshold(threshold, scores)
        self.threshold, self.scores = threshold, scores
        self.add_state(
            "keras_stats", default=torch.zeros(3, dtype=torch.long), dist_reduce_fx="sum"
        )

    def update(self, preds: Tensor, target: Tensor) -> None:
        super().update(preds, target)
        self.keras_stats += _thresholded_stats_update(
            preds, target, self.num_classes, self.threshold, self.scores
        )

    def compute(self) -> dict[str, Tensor]:
        acc = _accuracy_compute(self.confmat)
        return {
            "acc": acc,
            "precision": _macro_precision_compute(self.confmat),
            "recall": _macro_recall_compute(self.confmat),
            "f1": _paper_f1_compute(self.confmat),
            "macro_f1": _macro_f1_compute(self.confmat),
            "precision_keras": _keras_precision_compute(self.keras_stats),
            "recall_keras": _keras_recall_compute(self.keras_stats),
            "f1_keras": _keras_f1_compute(self.keras_stats),
            "wrong_pct": 100.0 * (1.0 - acc),
            "confusion": self.confmat.clone(),
        }

    @staticmethod
    def scalars(result: dict[str, Tensor]) -> dict[str, Tensor]:
        """The scalar entries of a :meth:`compute` result (everything but ``confusion``)."""
        return {k: v for k, v in result.items() if v.ndim == 0}
