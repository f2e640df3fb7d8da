"""Per-frame mAP over the intention classes, as a torchmetrics object (online action detection).

The formula is in :mod:`walkintent.metrics.functional.detection`. AP ranks all frames at once,
so the states are the frames' probabilities and targets themselves (list states,
``dist_reduce_fx="cat"``; under DDP every rank's frames are pooled, and the order of the
frames does not change AP).
"""

from __future__ import annotations

import numpy as np
import torch
from torch import Tensor

from walkintent.metrics.base import FrameListMetric
from walkintent.metrics.functional.detection import _as_inputs, frame_average_precision

__all__ = ["FrameMeanAveragePrecision"]


class FrameMeanAveragePrecision(FrameListMetric):
    """``compute()`` → ``{"map": mean AP over the classes with positives, "ap": [K] per class}``
    (float64; NaN for a class without positives) of every frame given to ``update``."""

    def update(self, preds: Tensor | np.ndarray, target: Tensor | np.ndarray) -> None:
        """Add frames: class probabilities ``[B, K]`` and their ground-truth classes ``[B]``."""
        self._append(*_as_inputs(preds, target, self.num_classes))

    def compute(self) -> dict[str, Tensor]:
        frames = self._frames()
        if frames is None:
            scores = torch.zeros(0, self.num_classes, dtype=torch.float64)
            labels = torch.zeros(0, dtype=torch.int64)
        else:
            scores, labels = frames
        ap, mean = frame_average_precision(scores, labels, self.num_classes)
        return {"map": mean.to(self.device), "ap": ap.to(self.device)}
