"""Per-frame mAP over the intention classes, as a torchmetrics object (online action detection).

The formula is in :mod:`walkintent.metrics.functional.detection`. AP ranks all frames at once,
so the states are the frames' probabilities and targets themselves (list states,
``dist_reduce_fx="cat"``; under DDP every rank's frames are pooled, and the order of the
frames does not change AP).
"""

from __future__ import annotations

from typing import Any

import numpy as np
import torch
from torch import Tensor
from torchmetrics import Metric
from torchmetrics.utilities import dim_zero_cat

from walkintent.metrics.functional.detection import _as_inputs, frame_average_precision

__all__ = ["FrameMeanAveragePrecision"]


class FrameMeanAveragePrecision(Metric):
    """``compute()`` → ``{"map": mean AP over the classes with positives, "ap": [K] per class}``
    (float64; NaN for a class without positives) of every frame given to ``update``."""

    is_differentiable = False
    higher_is_better: bool | None = True
    full_state_update = False

    preds: list[Tensor]
    target: list[Tensor]

    def __init__(self, num_classes: int = 4, **kwargs: Any) -> None:
        super().__init__(**kwargs)
        if num_classes < 2:
            raise ValueError(f"num_classes must be >= 2, got {num_classes}")
        self.num_classes = num_classes
        self.add_state("preds", default=[], dist_reduce_fx="cat")
        self.add_state("target", default=[], dist_reduce_fx="cat")

    def update(self, preds: Tensor | np.ndarray, target: Tensor | np.ndarray) -> None:
        """Add frames: class probabilities ``[B, K]`` and their ground-truth classes ``[B]``."""
        scores, labels = _as_inputs(preds, target, self.num_classes)
        self.preds.append(scores.to(self.device))
        self.target.append(labels.to(self.device))

    def compute(self) -> dict[str, Tensor]:
        if isinstance(self.preds, list) and not self.preds:
            scores = torch.zeros(0, self.num_classes, dtype=torch.float64)
            labels = torch.zeros(0, dtype=torch.int64)
        else:
            scores, labels = dim_zero_cat(self.preds), dim_zero_cat(self.target)
        ap, mean = frame_average_precision(scores, labels, self.num_classes)
        return {"map": mean.to(self.device), "ap": ap.to(self.device)}
