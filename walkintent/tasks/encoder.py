"""``EncoderClassifier``: approach 3, stage 2 — the trained UNET's encoder classifies.

Same recipe as :class:`IntentClassifier` (it is one); what differs is how it is built: from a
:class:`LegSegmenter` checkpoint, whose UNET encoder initialises the classifier's encoder and
whose first layers are then frozen (the paper: "the first 16 layers", counted as the Keras UNET
counts ``model.layers``: the whole encoder; see :class:`walkintent.models.unet.UNetClassifier`).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import torch

from walkintent.models import get_model, load_encoder_from_unet
from walkintent.tasks.classification import IntentClassifier


def unet_state_dict_from_checkpoint(path: str | Path) -> dict[str, torch.Tensor]:
    """The UNET weights (``net.*``) of a LegSegmenter checkpoint, loaded with weights_only."""
    checkpoint = torch.load(Path(path), map_location="cpu", weights_only=True)
    prefix = "net."
    return {
        k[len(prefix) :]: v for k, v in checkpoint["state_dict"].items() if k.startswith(prefix)
    }


class EncoderClassifier(IntentClassifier):
    """An :class:`IntentClassifier` whose network is a ``unet_classifier``."""

    @classmethod
    def from_segmenter(
        cls,
        checkpoint: str | Path,
        *,
        model_options: dict[str, Any] | None = None,
        **classifier_kwargs: Any,
    ) -> EncoderClassifier:
        """Build the classifier and copy the encoder of the segmenter at ``checkpoint``.

        ``model_options`` go to the ``unet_classifier`` builder (``base_width``, ``depth``,
        ``frozen_layers`` …) and must describe the same encoder as the segmenter's UNET.
        """
        options = dict(model_options or {})
        net = get_model("unet_classifier", **options)
        load_encoder_from_unet(net, unet_state_dict_from_checkpoint(checkpoint))
        spec = {"name": "unet_classifier", **options}
        classifier_kwargs.setdefault("model_spec", spec)
        return cls(net, **classifier_kwargs)
