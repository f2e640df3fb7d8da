"""The paper's online detection metrics (IA, wIA, IP, cIP) of one trial, as a torchmetrics object.

**One metric object = one trial stream.** ``update`` appends consecutive decisions in time order;
``reset()`` starts a new trial. The formulas, the ``average`` modes, the two readings of the
``w`` of wIA/cIP (``w_reading``: ``per_class``, the default, or ``micro``) and the NaN
conventions are in :mod:`walkintent.metrics.functional.online`.

The states are the stream's class indices (list states, ``dist_reduce_fx="cat"``): under DDP the
ranks' lists are concatenated in rank order, which is a time order only if each rank holds a
consecutive piece of the same trial, so score a trial on one process. ``forward`` scores its
batch as a stream of its own (torchmetrics' ``full_state_update=False`` semantics); use
``update`` + ``compute`` for the trial's values.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import torch
from torch import Tensor

from walkintent.metrics.base import FrameListMetric
from walkintent.metrics.functional.online import (
    CURVES,
    _check_modes,
    _online_labels,
    online_curves,
    online_means,
)

__all__ = ["OnlineIntentMetrics"]


class OnlineIntentMetrics(FrameListMetric):
    """IA, wIA, IP, cIP of one trial stream: their final values and their means over time.

    ``compute()`` returns ``{"ia", "wia", "ip", "cip"}`` (the value at the last decision, i.e.
    over the whole trial) and ``{"ia_mean", ...}`` (the per-trial means over time the trial table
    reports), all float64 scalars; :meth:`curves` gives the ``[T]`` curves for the plots.
    """

    def __init__(
        self,
        num_classes: int = 4,
        average: str = "micro",
        w_reading: str = "per_class",
        **kwargs: Any,
    ) -> None:
        super().__init__(num_classes, **kwargs)
        _check_modes(average, w_reading)
        self.average = average
        self.w_reading = w_reading

    def update(self, preds: Tensor | np.ndarray, target: Tensor | np.ndarray) -> None:
        """Append a batch of consecutive decisions (indices ``[B]`` or scores ``[B, n]``)."""
        self._append(*_online_labels(preds, target, self.num_classes))

    def _stream(self) -> tuple[Tensor, Tensor]:
        """The trial's decisions so far."""
        frames = self._frames()
        if frames is None:
            empty = torch.zeros(0, dtype=torch.long, device=self.device)
            return empty, empty
        return frames

    def curves(self) -> dict[str, Tensor]:
        """``{"ia", "wia", "ip", "cip"}``: the ``[T]`` float64 curves of the stream so far."""
        preds, target = self._stream()
        return online_curves(preds, target, self.num_classes, self.average, self.w_reading)

    def compute(self) -> dict[str, Tensor]:
        curves = self.curves()
        nan = torch.tensor(torch.nan, dtype=torch.float64, device=self.device)
        final = {k: curves[k][-1] if curves[k].numel() else nan for k in CURVES}
        means = {f"{k}_mean": v for k, v in online_means(curves).items()}
        return {**final, **means}
