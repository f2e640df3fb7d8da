"""``IntentClassifier``: the paper's classification recipe around any 4-way network.

Cross-entropy; SGD with Nesterov momentum (lr 1e-3, momentum 0.9); the learning rate halves when
the training loss has not improved for 4 epochs, down to 1e-4 (the plateau scheduler is stepped
at each epoch's last batch, before the epoch's checkpoints, so a resumed run keeps its learning
rate: see :mod:`walkintent.tasks.base`). The best checkpoint is chosen by
the validation F1 (the paper's: harmonic mean of macro precision and recall), which the training
pipeline monitors as ``val/f1``.
"""

from __future__ import annotations

from typing import Any

import torch
from torch import Tensor, nn

from walkintent.data.schema import CLASSES
from walkintent.metrics import IntentMetrics
from walkintent.tasks.base import StagedTask


class IntentClassifier(StagedTask):
    """Train, validate and test a network that maps images ``[B, 3, S, S]`` to 4 logits.

    ``net`` is kept out of the hyperparameters (``save_hyperparameters(ignore=["net"])``): pass
    an equal network again when loading a checkpoint. ``contract`` (the preprocessing the
    network expects: input form, crop, resolution, classes) travels in the checkpoint so an
    export or a simulation can rebuild the inputs exactly.
    """

    progress_metric = "f1"

    def __init__(
        self,
        net: nn.Module,
        *,
        num_classes: int = len(CLASSES),
        lr: float = 1e-3,
        momentum: float = 0.9,
        nesterov: bool = True,
        weight_decay: float = 0.0,
        lr_factor: float = 0.5,
        lr_patience: int = 4,
        min_lr: float = 1e-4,
        contract: dict[str, Any] | None = None,
        model_spec: dict[str, Any] | None = None,
    ) -> None:
        super().__init__()
        self.save_hyperparameters(ignore=["net"])
        self.net = net
        self.criterion = nn.CrossEntropyLoss()
        # One metric object per stage (as lightning-hydra-template) so none mixes stages.
        # model_step gives logits: the thresholded (Keras) P/R take their softmax.
        self.train_metrics = IntentMetrics(num_classes, scores="logits")
        self.val_metrics = IntentMetrics(num_classes, scores="logits")
        self.test_metrics = IntentMetrics(num_classes, scores="logits")

    def forward(self, x: Tensor) -> Tensor:
        return self.net(x)

    def preprocessing_contract(self) -> dict[str, Any] | None:
        return self.hparams.get("contract")

    # -- steps ----------------------------------------------------------------------------------

    def model_step(self, batch: tuple[Tensor, ...]) -> tuple[Tensor, Tensor, Tensor]:
        images, labels = batch[0], batch[1]
        logits = self(images)
        return self.criterion(logits, labels), logits, labels

    def predict_step(self, batch: tuple[Tensor, ...], batch_idx: int) -> Tensor:
        return torch.softmax(self(batch[0]), dim=1)

    # -- optimisation ---------------------------------------------------------------------------

    def configure_optimizers(self) -> dict[str, Any]:
        hp = self.hparams
        params = [p for p in self.parameters() if p.requires_grad]
        optimizer = torch.optim.SGD(
            params,
            lr=hp.lr,
            momentum=hp.momentum,
            nesterov=hp.nesterov,
            weight_decay=hp.weight_decay,
        )
        scheduler = torch.optim.lr_scheduler.ReduceLROnPlateau(
            optimizer, mode="min", factor=hp.lr_factor, patience=hp.lr_patience, min_lr=hp.min_lr
        )
        # StagedTask steps it (not Lightning), on the epoch's train/loss, before any checkpoint.
        return {
            "optimizer": optimizer,
            "lr_scheduler": {"scheduler": scheduler, "monitor": "train/loss", "interval": "epoch"},
        }
