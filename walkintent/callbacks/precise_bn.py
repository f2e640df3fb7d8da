"""Recompute BatchNorm statistics before each validation ("precise BN", as in pycls/Detectron2).

BatchNorm's running mean and variance are an exponential average over the last few training
batches, taken while the weights were still moving. In the short, high-learning-rate runs of
the quick preset they lag the final weights so far that a network with 99 % accuracy in train
mode scored below 50 % in eval mode (observed on the synthetic default). Before every
validation this callback resets the statistics and re-estimates them as a plain average over
``num_batches`` training batches under the current weights; the checkpoint saved after the
validation then carries statistics that match its weights.

Every rank draws the same batches (seeded by the epoch), so under DDP the statistics agree.
"""

from __future__ import annotations

import lightning as L
import torch
from lightning.pytorch.trainer.states import TrainerFn
from torch import nn
from torch.utils.data import DataLoader, Subset

BATCHNORM_TYPES = (nn.BatchNorm1d, nn.BatchNorm2d, nn.BatchNorm3d)


class _EpochItems(torch.utils.data.Dataset):
    """Present ``(epoch, index)`` keys to a dataset that augments per (epoch, index)."""

    def __init__(self, dataset: torch.utils.data.Dataset, epoch: int) -> None:
        self.dataset, self.epoch = dataset, epoch

    def __len__(self) -> int:
        return len(self.dataset)  # type: ignore[arg-type]

    def __getitem__(self, index: int):  # type: ignore[no-untyped-def]
        return self.dataset[(self.epoch, index)]


def recompute_batchnorm(
    model: nn.Module, batches: DataLoader, num_batches: int, device: torch.device
) -> int:
    """Re-estimate every BatchNorm layer's statistics from ``num_batches`` batches.

    Frozen BatchNorm layers (in eval mode, as approach 3's frozen encoder keeps them) are left
    alone. Returns the number of batches used.
    """
    layers = [m for m in model.modules() if isinstance(m, BATCHNORM_TYPES) and m.training]
    if not layers:
        return 0
    momenta = [m.momentum for m in layers]
    for layer in layers:
        layer.reset_running_stats()
        layer.momentum = None  # cumulative average
    used = 0
    try:
        with torch.no_grad():
            for batch in batches:
                if used >= num_batches:
                    break
                model(batch[0].to(device))
                used += 1
    finally:
        for layer, momentum in zip(layers, momenta, strict=True):
            layer.momentum = momentum
    return used


def _takes_epoch_keys(dataset: torch.utils.data.Dataset) -> bool:
    """walkintent's window datasets take ``(epoch, index)``; any other dataset an index."""
    try:
        dataset[(0, 0)]
    except (TypeError, IndexError, KeyError, ValueError):
        return False
    return True


class PreciseBatchNorm(L.Callback):
    """Before each validation, re-estimate BatchNorm statistics on ``num_batches`` batches."""

    def __init__(self, num_batches: int = 20, batch_size: int | None = None) -> None:
        self.num_batches = num_batches
        self.batch_size = batch_size

    def on_validation_start(self, trainer: L.Trainer, pl_module: L.LightningModule) -> None:
        fitting = trainer.state.fn == TrainerFn.FITTING  # not trainer.validate()/test()
        if trainer.sanity_checking or not fitting or self.num_batches <= 0:
            return
        loader = trainer.train_dataloader
        dataset = getattr(loader, "dataset", None)
        if dataset is None:
            return
        epoch = trainer.current_epoch
        generator = torch.Generator().manual_seed(1_000_003 * (epoch + 1))
        batch_size = self.batch_size or getattr(loader, "batch_size", None) or 32
        count = min(len(dataset), self.num_batches * batch_size)
        indices = torch.randperm(len(dataset), generator=generator)[:count].tolist()
        keyed = _EpochItems(dataset, epoch) if _takes_epoch_keys(dataset) else dataset
        items = Subset(keyed, indices)
        batches = DataLoader(items, batch_size=batch_size, shuffle=False, num_workers=0)
        was_training = pl_module.training
        pl_module.train()
        try:
            recompute_batchnorm(pl_module, batches, self.num_batches, pl_module.device)
        finally:
            pl_module.train(was_training)
