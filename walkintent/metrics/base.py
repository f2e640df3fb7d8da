"""What the metric classes share: the ``num_classes`` check and the frame-list states.

:class:`FrameListMetric` is the base of the metrics that need every frame at once (AP ranks them,
the online metrics read them in time order), so no running sum will do: their states are the
frames' predictions and targets (list states, ``dist_reduce_fx="cat"``).
"""

from __future__ import annotations

from typing import Any

from torch import Tensor
from torchmetrics import Metric
from torchmetrics.utilities import dim_zero_cat

__all__ = ["FrameListMetric", "check_num_classes"]


def check_num_classes(num_classes: int) -> None:
    """Refuse fewer than two classes, where no score means anything."""
    if num_classes < 2:
        raise ValueError(f"num_classes must be >= 2, got {num_classes}")


class FrameListMetric(Metric):
    """Base: ``preds`` and ``target`` list states of every frame given to :meth:`_append`."""

    is_differentiable = False
    higher_is_better: bool | None = True
    full_state_update = False

    preds: list[Tensor]
    target: list[Tensor]

    def __init__(self, num_classes: int = 4, **kwargs: Any) -> None:
        super().__init__(**kwargs)
        check_num_classes(num_classes)
        self.num_classes = num_classes
        self.add_state("preds", default=[], dist_reduce_fx="cat")
        self.add_state("target", default=[], dist_reduce_fx="cat")

    def _append(self, preds: Tensor, target: Tensor) -> None:
        """Keep a batch of checked frames, on the metric's device."""
        self.preds.append(preds.to(self.device))
        self.target.append(target.to(self.device))

    def _frames(self) -> tuple[Tensor, Tensor] | None:
        """Every frame so far (None before the first); a state is a tensor after a DDP sync, a
        list before."""
        if isinstance(self.preds, list) and not self.preds:
            return None
        return dim_zero_cat(self.preds), dim_zero_cat(self.target)
