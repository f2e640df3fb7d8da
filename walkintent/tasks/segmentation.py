"""``LegSegmenter``: approach 3, stage 1 — a UNET learns to segment the user's legs.

Binary cross-entropy on logits, Adam (lr 1e-4), best checkpoint by validation loss (the paper's
recipe); Dice and IoU per image (mean ± std, as the paper's segmentation table). Batches are
``(image, label, mask)`` from a DataModule built with masks; the label is ignored here.
"""

from __future__ import annotations

from typing import Any

import lightning as L
import torch
from torch import Tensor, nn

from walkintent.metrics import SegmentationMetrics

STAGES = ("train", "val", "test")


class LegSegmenter(L.LightningModule):
    """Train a network that maps images ``[B, 3, S, S]`` to leg logits ``[B, 1, S, S]``."""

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
        self.last_results: dict[str, dict[str, float]] = {}

    def forward(self, x: Tensor) -> Tensor:
        return self.net(x)

    def stage_metrics(self, stage: str):  # type: ignore[no-untyped-def]
        return getattr(self, f"{stage}_metrics")

    def _step(self, batch: tuple[Tensor, ...], stage: str) -> Tensor:
        images, masks = batch[0], batch[2]
        logits = self(images)
        loss = self.criterion(logits, masks)
        self.stage_metrics(stage).update(logits.detach(), masks)
        self.log(
            f"{stage}/loss",
            loss,
            on_step=False,
            on_epoch=True,
            prog_bar=stage != "test",
            batch_size=images.shape[0],
            sync_dist=True,
        )
        return loss

    def training_step(self, batch: tuple[Tensor, ...], batch_idx: int) -> Tensor:
        return self._step(batch, "train")

    def validation_step(self, batch: tuple[Tensor, ...], batch_idx: int) -> None:
        self._step(batch, "val")

    def test_step(self, batch: tuple[Tensor, ...], batch_idx: int) -> None:
        self._step(batch, "test")

    def on_train_start(self) -> None:
        self.val_metrics.reset()

    def _log_epoch(self, stage: str) -> None:
        result = {k: float(v) for k, v in self.stage_metrics(stage).compute().items()}
        self.last_results[stage] = result
        for name, value in result.items():
            self.log(f"{stage}/{name}", value, prog_bar=stage == "val" and name == "dice")
        self.stage_metrics(stage).reset()

    def on_train_epoch_end(self) -> None:
        self._log_epoch("train")

    def on_validation_epoch_end(self) -> None:
        self._log_epoch("val")

    def on_test_epoch_end(self) -> None:
        self._log_epoch("test")

    def configure_optimizers(self) -> torch.optim.Optimizer:
        return torch.optim.Adam(self.net.parameters(), lr=self.hparams.lr)
