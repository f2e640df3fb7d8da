"""``IntentClassifier``: the paper's classification recipe around any 4-way network.

Cross-entropy; SGD with Nesterov momentum (lr 1e-3, momentum 0.9); the learning rate halves when
the training loss has not improved for 4 epochs, down to 1e-4, counted as Keras'
``ReduceLROnPlateau(patience=4)`` counts (:func:`keras_plateau`; the plateau scheduler is
stepped at each epoch's last batch, before the epoch's checkpoints, so a resumed run keeps its
learning rate: see :mod:`walkintent.tasks.base`). The best checkpoint is chosen by
the validation F1 of Keras' thresholded precision and recall (``val/f1_keras``, the F1 column
of the paper's tables), which the training pipeline monitors
(:data:`walkintent.run.fit.CLASSIFIER_MONITOR`).
"""

from __future__ import annotations

from typing import Any

import torch
from torch import Tensor, nn
from torch.optim.lr_scheduler import ReduceLROnPlateau

from walkintent.data.schema import CLASSES
from walkintent.metrics import IntentMetrics
from walkintent.tasks.base import StagedTask

#: Keras' ``ReduceLROnPlateau`` default ``min_delta``: an improvement beats the best by this much.
KERAS_MIN_DELTA = 1e-4


def keras_plateau(
    optimizer: torch.optim.Optimizer,
    *,
    factor: float,
    patience: int,
    min_lr: float,
    min_delta: float = KERAS_MIN_DELTA,
) -> ReduceLROnPlateau:
    """A PyTorch plateau scheduler that cuts the learning rate at the epochs where Keras'
    ``ReduceLROnPlateau(patience=patience, min_delta=min_delta)`` would (``mode="min"``,
    no cooldown); ``patience`` is in Keras' meaning, as the paper's "within 4 epochs".

    Keras counts ``wait += 1`` on each epoch without improvement and cuts once
    ``wait >= patience``; PyTorch counts ``num_bad_epochs`` the same way but cuts once
    ``num_bad_epochs > patience``, one epoch later. So PyTorch gets ``patience - 1`` (Keras'
    0 and 1 both cut at the first bad epoch: PyTorch's 0). Keras' improvement test is absolute
    (``current < best - min_delta``), PyTorch's default relative: ``threshold_mode="abs"``.
    """
    return ReduceLROnPlateau(
        optimizer,
        mode="min",
        factor=factor,
        patience=max(patience - 1, 0),
        threshold=min_delta,
        threshold_mode="abs",
        min_lr=min_lr,
    )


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
        scheduler = keras_plateau(
            optimizer, factor=hp.lr_factor, patience=hp.lr_patience, min_lr=hp.min_lr
        )
        # StagedTask steps it (not Lightning), on the epoch's train/loss, before any checkpoint.
        return {
            "optimizer": optimizer,
            "lr_scheduler": {"scheduler": scheduler, "monitor": "train/loss", "interval": "epoch"},
        }
