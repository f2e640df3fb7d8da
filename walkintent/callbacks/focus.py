"""Log the Grad-CAM focus (Dice of the thresholded heatmap vs the person's mask) during fit."""

from __future__ import annotations

from collections.abc import Iterable
from typing import Any

import lightning as L
import torch

from walkintent.gradcam import GradCAM
from walkintent.metrics.focus import CamMaskFocus

__all__ = ["FocusCallback"]


class FocusCallback(L.Callback):
    """Every ``every_n_epochs`` validation epochs, log ``val/focus_dice`` (and
    ``val/focus_iou``): Grad-CAM of the predicted class at the net's ``cam_layer`` vs the mask.

    Batches ``(image, label, mask)`` come from ``dataloader`` or, when it is None, from the
    trainer's datamodule ``val_dataloader()`` — which must then have been built with ``masks=``
    (the classifier's own validation batches have no masks). ``max_batches`` bounds the cost.

    Lightning runs ``on_validation_epoch_end`` under ``torch.inference_mode()``;
    :class:`GradCAM` re-enables gradients explicitly (``inference_mode(False)`` +
    ``enable_grad()``), and parameter gradients are left untouched. Skipped during the sanity
    check.
    """

    def __init__(
        self,
        every_n_epochs: int = 1,
        dataloader: Iterable[Any] | None = None,
        threshold: float = 0.5,
        max_batches: int | None = None,
    ) -> None:
        if every_n_epochs < 1:
            raise ValueError(f"every_n_epochs must be >= 1, got {every_n_epochs}")
        self.every_n_epochs = every_n_epochs
        self.dataloader = dataloader
        self.threshold = threshold
        self.max_batches = max_batches
        self.last: dict[str, float] | None = None

    def _batches(self, trainer: L.Trainer) -> Iterable[Any]:
        if self.dataloader is not None:
            return self.dataloader
        dm = getattr(trainer, "datamodule", None)
        if dm is None or getattr(dm, "masks", None) is None:
            raise RuntimeError("FocusCallback needs a dataloader with masks or a masks= datamodule")
        return dm.val_dataloader()

    def on_validation_epoch_end(self, trainer: L.Trainer, pl_module: L.LightningModule) -> None:
        if trainer.sanity_checking or (trainer.current_epoch + 1) % self.every_n_epochs:
            return
        net = getattr(pl_module, "net", pl_module)
        was_training = net.training
        net.eval()
        cam = GradCAM(net)
        metric = CamMaskFocus(threshold=self.threshold).to(pl_module.device)
        try:
            for i, batch in enumerate(self._batches(trainer)):
                if self.max_batches is not None and i >= self.max_batches:
                    break
                image = batch[0].to(pl_module.device)
                mask = batch[2].to(pl_module.device)
                heat, _, _ = cam(image)
                metric.update(heat, mask)
        finally:
            net.train(was_training)
        out = metric.compute()
        self.last = {k: float(v) for k, v in out.items()}
        for key in ("dice", "iou"):
            pl_module.log(f"val/focus_{key}", out[key].to(torch.float32), sync_dist=True)
