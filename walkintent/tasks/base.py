"""What every walkintent LightningModule shares: one metric object per stage, the loss and
metric logging, and the figures of the last epoch kept for the run's ``metrics.json``.

A subclass creates ``train_metrics``, ``val_metrics`` and ``test_metrics`` (torchmetrics whose
``compute`` returns a dict of tensors), and implements :meth:`model_step` returning
``(loss, predictions, targets)`` for its metrics' ``update``.
"""

from __future__ import annotations

from typing import Any

import lightning as L
from torch import Tensor


class StagedTask(L.LightningModule):
    #: The validation metric shown in the progress bar.
    progress_metric: str = ""

    def __init__(self) -> None:
        super().__init__()
        # Per stage, the last epoch's figures (matrices as lists): what metrics.json needs,
        # including the confusion matrix that log() cannot carry.
        self.last_results: dict[str, dict[str, Any]] = {}

    def stage_metrics(self, stage: str):  # type: ignore[no-untyped-def]
        return getattr(self, f"{stage}_metrics")

    def model_step(self, batch: tuple[Tensor, ...]) -> tuple[Tensor, Tensor, Tensor]:
        raise NotImplementedError

    def _step(self, batch: tuple[Tensor, ...], stage: str) -> Tensor:
        loss, predictions, targets = self.model_step(batch)
        self.stage_metrics(stage).update(predictions.detach(), targets)
        self.log(
            f"{stage}/loss",
            loss,
            on_step=False,
            on_epoch=True,
            prog_bar=stage != "test",
            batch_size=targets.shape[0],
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
        # The sanity check's validation batches must not count towards epoch 0's figures.
        self.val_metrics.reset()

    def _log_epoch(self, stage: str) -> None:
        figures = self.stage_metrics(stage).compute()
        self.last_results[stage] = {
            k: (v.cpu().tolist() if v.ndim else float(v)) for k, v in figures.items()
        }
        for name, value in figures.items():
            if value.ndim == 0:
                show = stage == "val" and name == self.progress_metric
                self.log(f"{stage}/{name}", value, prog_bar=show)
        self.stage_metrics(stage).reset()

    def on_train_epoch_end(self) -> None:
        self._log_epoch("train")

    def on_validation_epoch_end(self) -> None:
        self._log_epoch("val")

    def on_test_epoch_end(self) -> None:
        self._log_epoch("test")
