"""``LegSegmenter``: approach 3, stage 1 — a UNET learns to segment the user's legs.

Binary cross-entropy on logits, Adam (lr 1e-4), best checkpoint by validation loss (the paper's
recipe); Dice and IoU per image (mean ± std, as the paper's segmentation table). Batches are
``(image, label, mask)`` from a DataModule built with masks; the label is ignored here.
"""

from __future__ import annotations

from typing import Any

import torch
from torch import Tensor, nn

from walkintent.metrics import SegmentationMetrics
from walkintent.tasks.base import StagedTask


class LegSegmenter(StagedTask):
    """Train a network that maps images ``[B, 3, S, S]`` to leg logits ``[B, 1, S, S]``."""

    progress_metric = "dice"

    def __init__(
        self,
        net: nn.Module,
        *,
        lr: float = 1e-4,
        threshold: float = 0.5,
        model_spec: dict[str, Any] | None = None,
        contract: dict[str, Any] | None = None,
    ) -> None:
        super().__init__()
        self.save_hyperparameters(ignore=["net"])
        self.net = net
        self.criterion = nn.BCEWithLogitsLoss()
        # One metric object per stage (as lightning-hydra-template) so none mixes stages.
        self.train_metrics = SegmentationMetrics(threshold=threshold, from_logits=True)
        self.val_metrics = SegmentationMetrics(threshold=threshold, from_logits=True)
        self.test_metrics = SegmentationMetrics(threshold=threshold, from_logits=True)

    def forward(self, x: Tensor) -> Tensor:
        return self.net(x)

    def model_step(self, batch: tuple[Tensor, ...]) -> tuple[Tensor, Tensor, Tensor]:
        images, masks = batch[0], batch[2]
        logits = self(images)
        return self.criterion(logits, masks), logits, masks

    def configure_optimizers(self) -> torch.optim.Optimizer:
        return torch.optim.Adam(self.net.parameters(), lr=self.hparams.lr)
