"""Binary segmentation metrics (IoU, Dice) for the UNET's leg masks, as torchmetrics objects.

States are sums only (``dist_reduce_fx="sum"``): pooled TP/FP/FN for the *micro* score, and
the number of images, the sum and the sum of squares of the per-image scores for the per-image
mean and std. Sums of squares keep memory constant over an epoch; they are float64 so that the
std stays accurate over many images. Formulas and conventions (empty-vs-empty image = 1, input
thresholding) are in :mod:`walkintent.metrics.functional.segmentation`.

``compute`` returns, by default (``average="image"``), the **mean over images**, as the
paper's "mean ± std" tables; ``average="micro"`` gives the pooled score.
:class:`SegmentationMetrics` returns everything, std included, in one dict, and the pixel
accuracy (the share of pixels classified right, pooled: Keras' ``binary_accuracy`` over a
segmentation, the "Accuracy" of the paper's segmentation table).
"""

from __future__ import annotations

from typing import Any

import torch
from torch import Tensor

from walkintent.metrics.functional.segmentation import (
    SCORES,
    per_image_stats,
    pixel_accuracy_from_counts,
)
from walkintent.metrics.moments import ScoreMoments

__all__ = ["BinaryDice", "BinaryIoU", "SegmentationMetrics"]


class _BinarySegmentationMetric(ScoreMoments):
    tp: Tensor
    fp: Tensor
    fn: Tensor
    n_pixels: Tensor

    def __init__(
        self,
        threshold: float = 0.5,
        from_logits: bool | None = None,
        **kwargs: Any,
    ) -> None:
        super().__init__(**kwargs)
        self.threshold = threshold
        self.from_logits = from_logits
        for name in ("tp", "fp", "fn", "n_images", "n_pixels"):
            self.add_state(name, default=torch.zeros((), dtype=torch.long), dist_reduce_fx="sum")
        self._add_score_states()

    def update(self, preds: Tensor, target: Tensor) -> None:
        tp, fp, fn = per_image_stats(preds, target, self.threshold, self.from_logits)
        self.tp += tp.sum()
        self.fp += fp.sum()
        self.fn += fn.sum()
        self.n_images += tp.numel()
        self.n_pixels += preds.numel()  # one channel: B x H x W
        for score in self.score_names:
            self._add(score, SCORES[score](tp, fp, fn))

    def _micro(self, score: str) -> Tensor:
        return SCORES[score](self.tp, self.fp, self.fn).float()


class _SingleScore(_BinarySegmentationMetric):
    def __init__(
        self,
        threshold: float = 0.5,
        from_logits: bool | None = None,
        average: str = "image",
        **kwargs: Any,
    ) -> None:
        if average not in ("image", "micro"):
            raise ValueError(f"average must be 'image' or 'micro', got {average!r}")
        super().__init__(threshold, from_logits, **kwargs)
        self.average = average

    def compute(self) -> Tensor:
        (score,) = self.score_names
        if self.average == "micro":
            return self._micro(score)
        return self._mean_std(score)[0]


class BinaryIoU(_SingleScore):
    """IoU = TP / (TP + FP + FN); per-image mean (default) or micro (``average="micro"``)."""

    score_names = ("iou",)


class BinaryDice(_SingleScore):
    """Dice = 2TP / (2TP + FP + FN); per-image mean (default) or micro (``average="micro"``)."""

    score_names = ("dice",)


class SegmentationMetrics(_BinarySegmentationMetric):
    """Every number of the segmentation table in one dict: ``iou, iou_std, iou_micro, dice,
    dice_std, dice_micro`` (``iou``/``dice`` = per-image means; std with ``ddof=0``) and
    ``accuracy``, the pooled pixel accuracy ``(pixels - FP - FN) / pixels``."""

    score_names = ("iou", "dice")

    def compute(self) -> dict[str, Tensor]:
        out: dict[str, Tensor] = {}
        for score in self.score_names:
            mean, std = self._mean_std(score)
            out[score], out[f"{score}_std"], out[f"{score}_micro"] = mean, std, self._micro(score)
        out["accuracy"] = pixel_accuracy_from_counts(self.n_pixels, self.fp, self.fn)
        return out
