"""Grad-CAM focus metrics as torchmetrics objects (formulas in
:mod:`walkintent.metrics.functional.focus`).

States are sums only (``dist_reduce_fx="sum"``): the number of images and, per measure, the
float64 sum and sum of squares of the per-image values, so ``compute`` gives the mean over
images and the population std (``ddof=0``), the paper's "mean ± std".

:class:`CamMaskDice` / :class:`CamMaskIoU` return the mean (the paper's measure);
:class:`CamMaskFocus` returns a dict ``dice, dice_std, iou, iou_std, outside, outside_std`` and,
when ``update`` is given the motion intensity, ``motion_dice, motion_dice_std``.
"""

from __future__ import annotations

from typing import Any

import torch
from torch import Tensor

from walkintent.metrics.functional.focus import (
    cam_mask_scores,
    motion_soft_dice,
    outside_mask_share,
)
from walkintent.metrics.moments import ScoreMoments

__all__ = ["CamMaskDice", "CamMaskFocus", "CamMaskIoU"]


class _FocusMetric(ScoreMoments):
    score_names: tuple[str, ...] = ("dice", "iou", "outside", "motion_dice")

    def __init__(self, threshold: float = 0.5, **kwargs: Any) -> None:
        super().__init__(**kwargs)
        if not 0.0 <= threshold <= 1.0:
            raise ValueError(f"threshold must be in [0, 1], got {threshold}")
        self.threshold = threshold
        self.add_state("n_images", default=torch.zeros((), dtype=torch.long), dist_reduce_fx="sum")
        self.add_state("n_motion", default=torch.zeros((), dtype=torch.long), dist_reduce_fx="sum")
        self._add_score_states()

    def update(self, heatmap: Tensor, mask: Tensor, motion: Tensor | None = None) -> None:
        scores = cam_mask_scores(heatmap, mask, self.threshold)
        self._add("dice", scores["dice"])
        self._add("iou", scores["iou"])
        self._add("outside", outside_mask_share(heatmap, mask))
        self.n_images += scores["dice"].numel()
        if motion is not None:
            self._add("motion_dice", motion_soft_dice(heatmap, mask, motion))
            self.n_motion += scores["dice"].numel()

    def _count(self, score: str) -> Tensor:
        return self.n_motion if score == "motion_dice" else self.n_images


class CamMaskDice(_FocusMetric):
    """Mean over images of the Dice of the binarised heatmap vs the mask (paper's measure)."""

    def compute(self) -> Tensor:
        return self._mean_std("dice")[0]


class CamMaskIoU(_FocusMetric):
    """Mean over images of the IoU of the binarised heatmap vs the mask."""

    def compute(self) -> Tensor:
        return self._mean_std("iou")[0]


class CamMaskFocus(_FocusMetric):
    """Every focus figure in one dict (``motion_dice*`` only when motion was given)."""

    def compute(self) -> dict[str, Tensor]:
        out: dict[str, Tensor] = {}
        names = ["dice", "iou", "outside"] + (["motion_dice"] if int(self.n_motion) else [])
        for score in names:
            out[score], out[f"{score}_std"] = self._mean_std(score)
        return out
