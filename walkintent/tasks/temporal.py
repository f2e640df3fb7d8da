"""``TemporalClassifier``: approach 4 — a causal temporal decoder trained on whole-trial clips.

The paper's classification recipe (SGD with Nesterov momentum, the plateau schedule, best
checkpoint by validation F1: it is an :class:`IntentClassifier`), with what differs for clips:
batches are ``(clips [B, L, 3, S, S], labels [B, L], loss_mask [B, L], since_s [B, L])`` from
:class:`walkintent.data.clip_datamodule.ClipDataModule`, the loss is taken at every loss window
(``loss``: ``ce`` or ``anticipation``, :mod:`walkintent.tasks.losses`), and the metrics are
window-level over the same windows.
"""

from __future__ import annotations

from typing import Any

import torch
from torch import Tensor, nn

from walkintent.tasks.classification import IntentClassifier
from walkintent.tasks.losses import LOSSES, clip_loss


class TemporalClassifier(IntentClassifier):
    """Train, validate and test a network that maps clips ``[B, L, 3, S, S]`` to ``[B, L, C]``
    logits (:class:`~walkintent.models.temporal.TemporalDecoder`); ``optim`` keywords as
    :class:`IntentClassifier`."""

    def __init__(
        self,
        net: nn.Module,
        *,
        loss: str = "ce",
        anticipation_ramp_s: float = 0.64,
        forgive: str = "all",
        swap_weight: float = 0.0,
        **kwargs: Any,
    ) -> None:
        if loss not in LOSSES:
            raise ValueError(f"unknown loss {loss!r}; choose one of {', '.join(LOSSES)}")
        super().__init__(net, **kwargs)
        self.save_hyperparameters(ignore=["net"])

    def model_step(self, batch: tuple[Tensor, ...]) -> tuple[Tensor, Tensor, Tensor]:
        clips, labels, mask, since = batch[:4]
        logits = self(clips)
        hp = self.hparams
        loss = clip_loss(
            hp.loss,
            logits,
            labels,
            mask,
            since,
            hp.anticipation_ramp_s,
            hp.forgive,
            hp.swap_weight,
        )
        keep = mask.reshape(-1)
        flat_logits = logits.reshape(-1, logits.shape[-1])[keep]
        return loss, flat_logits, labels.reshape(-1)[keep]

    def predict_step(self, batch: tuple[Tensor, ...], batch_idx: int) -> Tensor:
        return torch.softmax(self(batch[0]), dim=-1)
