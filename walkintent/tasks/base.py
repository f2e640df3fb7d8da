"""What every walkintent LightningModule shares: one metric object per stage, the loss and
metric logging, and the figures of the last epoch kept for the run's ``metrics.json``.

A subclass creates ``train_metrics``, ``val_metrics`` and ``test_metrics`` (torchmetrics whose
``compute`` returns a dict of tensors), and implements :meth:`model_step` returning
``(loss, predictions, targets)`` for its metrics' ``update``.

**A training epoch ends at its last batch**, before validation. There the epoch's training
figures (``train/loss``, weighted by batch size, and the metrics) are computed and written to
the loggers as the epoch's train row, and every ``ReduceLROnPlateau`` that monitors one of them
is stepped. Lightning would do both in ``FitLoop.on_advance_end``, *after* the epoch's
checkpoints, which ``ModelCheckpoint`` saves at the end of validation: a run killed after such
a checkpoint lost that epoch's train row, and its resume lost that epoch's plateau step (a
restarted ``FitLoop`` skips plateau schedulers, "metrics are not saved in the checkpoint"), so
it trained on at another learning rate. Done here, both are part of every checkpoint of the
epoch, and Lightning's own step of these schedulers is skipped (:meth:`lr_scheduler_step`).
"""

from __future__ import annotations

from typing import Any

import lightning as L
from torch import Tensor
from torch.optim.lr_scheduler import ReduceLROnPlateau
from torchmetrics import MeanMetric

from walkintent.metrics.states import unshare_metric_states


class StagedTask(L.LightningModule):
    #: The validation metric shown in the progress bar.
    progress_metric: str = ""

    def __init__(self) -> None:
        super().__init__()
        # Per stage, the last epoch's figures (matrices as lists): what metrics.json needs,
        # including the confusion matrix that log() cannot carry.
        self.last_results: dict[str, dict[str, Any]] = {}
        # The training epoch's mean loss, weighted by batch size (as log(on_epoch=True) would).
        self.train_loss = MeanMetric()
        self._train_epoch_open = False

    def stage_metrics(self, stage: str):  # type: ignore[no-untyped-def]
        return getattr(self, f"{stage}_metrics")

    def model_step(self, batch: tuple[Tensor, ...]) -> tuple[Tensor, Tensor, Tensor]:
        raise NotImplementedError

    def _step(self, batch: tuple[Tensor, ...], stage: str) -> Tensor:
        loss, predictions, targets = self.model_step(batch)
        self.stage_metrics(stage).update(predictions.detach(), targets)
        if stage == "train":
            self.train_loss.update(loss.detach(), weight=targets.shape[0])
            self._train_epoch_open = True
            return loss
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

    def setup(self, stage: str) -> None:
        # After a ddp_spawn launch on CPU the metric states still lie in memory shared
        # by all ranks (Lightning unshares parameters and buffers only): give this rank its own.
        unshare_metric_states(self)

    def on_train_start(self) -> None:
        # The sanity check's validation batches must not count towards epoch 0's figures.
        self.val_metrics.reset()

    def _compute(self, stage: str) -> dict[str, Tensor]:
        figures = dict(self.stage_metrics(stage).compute())
        self.stage_metrics(stage).reset()
        self.last_results[stage] = {
            k: (v.cpu().tolist() if v.ndim else float(v)) for k, v in figures.items()
        }
        return figures

    def _log_epoch(self, stage: str) -> None:
        for name, value in self._compute(stage).items():
            if value.ndim == 0:
                show = stage == "val" and name == self.progress_metric
                self.log(f"{stage}/{name}", value, prog_bar=show)

    # -- the end of a training epoch ------------------------------------------------------------

    def _is_last_training_batch(self, batch_idx: int) -> bool:
        trainer = self.trainer
        if trainer.fit_loop.epoch_loop.batch_progress.is_last_batch:
            return True
        return batch_idx + 1 >= trainer.num_training_batches

    def on_train_batch_end(self, outputs: Any, batch: Any, batch_idx: int) -> None:
        if self._is_last_training_batch(batch_idx):
            self._end_training_epoch()

    def on_train_epoch_end(self) -> None:
        # Only for an epoch whose last batch went unrecognised (an epoch cut short by a
        # callback): a resumed epoch ended before its checkpoint already.
        if self._train_epoch_open:
            self._end_training_epoch()

    def _end_training_epoch(self) -> None:
        """Log the epoch's train row and step the plateau schedulers on it (see the module)."""
        self._train_epoch_open = False
        loss = float(self.train_loss.compute())
        self.train_loss.reset()
        metrics = self._compute("train")
        self.last_results["train"]["loss"] = loss
        figures = {"train/loss": loss}
        figures.update({f"train/{n}": float(v) for n, v in metrics.items() if v.ndim == 0})
        self._step_plateau_schedulers(figures)
        # The train row, as Lightning writes an epoch's row (its step is the last batch's).
        row = {**figures, "epoch": self.current_epoch}
        for logger in self.trainer.loggers:
            logger.log_metrics(row, step=max(self.global_step - 1, 0))
            logger.save()
        # The progress bar and callback_metrics (Lightning checks a scheduler's monitor there);
        # logger=False: the row is written already.
        for name, value in figures.items():
            self.log(
                name,
                value,
                on_step=False,
                on_epoch=True,
                prog_bar=name == "train/loss",
                logger=False,
                batch_size=1,
                sync_dist=True,  # equal on every rank already; says so to Lightning
            )

    def _plateau_steps_here(self, scheduler: Any) -> bool:
        """Whether ``scheduler`` is a plateau scheduler on a training figure (stepped here)."""
        for config in self.trainer.lr_scheduler_configs:
            if config.scheduler is scheduler:
                return (
                    isinstance(scheduler, ReduceLROnPlateau)
                    and config.interval == "epoch"
                    and str(config.monitor).startswith("train/")
                )
        return False

    def _step_plateau_schedulers(self, figures: dict[str, float]) -> None:
        for config in self.trainer.lr_scheduler_configs:
            if not self._plateau_steps_here(config.scheduler):
                continue
            if (self.current_epoch + 1) % config.frequency != 0:
                continue
            if config.monitor not in figures:
                continue  # Lightning's monitor check names the missing key at the epoch's end
            config.scheduler.step(figures[config.monitor])

    def lr_scheduler_step(self, scheduler: Any, metric: Any | None) -> None:
        if self._plateau_steps_here(scheduler):
            return  # stepped at the epoch's last batch, before its checkpoints
        super().lr_scheduler_step(scheduler, metric)

    def on_validation_epoch_end(self) -> None:
        self._log_epoch("val")

    def on_test_epoch_end(self) -> None:
        self._log_epoch("test")
