"""Approach 3: a UNET segments the user's legs; its encoder, re-used, classifies the intention.

``UNet`` follows Ronneberger et al. (2015): ``depth`` down-sampling steps (max-pool 2×2), two
3×3 convolutions per level, transposed-conv up-sampling and skip concatenations, a 1×1 conv to
one channel of logits. Differences, on purpose: ``padding=1`` ("same") so the mask has the input
size, and BatchNorm after each conv (``batch_norm=True``; set ``False`` for the original). All
convolutions get He-normal init (``kaiming_normal_``, fan_in, relu), biases zero, as the paper.
Input height and width must be multiples of ``2 ** depth`` (16 by default).
"""

from __future__ import annotations

from collections import OrderedDict
from collections.abc import Mapping
from pathlib import Path

import torch
from torch import Tensor, nn

from walkintent.errors import ConfigError
from walkintent.models.registry import register_model
from walkintent.models.weights import (
    Weights,
    load_state_dict_file,
    load_weights_into,
    parse_weights,
)

__all__ = [
    "ConvBNReLU",
    "DoubleConv",
    "UNet",
    "UNetClassifier",
    "UNetEncoder",
    "load_encoder_from_unet",
    "unet",
    "unet_classifier",
]

#: A Keras ``model.layers`` entry of the encoder: its name and the module it maps to here (None:
#: a layer without weights that this encoder does not have, the Input and the Dropouts).
KerasLayer = tuple[str, nn.Module | None]


class ConvBNReLU(nn.Sequential):
    """conv3×3 ("same" padding) → BatchNorm (optional) → ReLU."""

    def __init__(self, in_channels: int, out_channels: int, batch_norm: bool = True) -> None:
        layers: list[tuple[str, nn.Module]] = [
            ("conv", nn.Conv2d(in_channels, out_channels, 3, padding=1, bias=not batch_norm))
        ]
        if batch_norm:
            layers.append(("bn", nn.BatchNorm2d(out_channels)))
        layers.append(("act", nn.ReLU(inplace=True)))
        super().__init__(OrderedDict(layers))


class DoubleConv(nn.Sequential):
    """The UNET's two-convolution block of each level."""

    def __init__(self, in_channels: int, out_channels: int, batch_norm: bool = True) -> None:
        super().__init__(
            ConvBNReLU(in_channels, out_channels, batch_norm),
            ConvBNReLU(out_channels, out_channels, batch_norm),
        )


class UNetEncoder(nn.Module):
    """The contracting path, bottleneck included; returns every level's features (the skips)."""

    def __init__(
        self, in_channels: int = 3, base_width: int = 64, depth: int = 4, batch_norm: bool = True
    ) -> None:
        super().__init__()
        if depth < 1 or base_width < 1:
            raise ConfigError(f"UNET depth and base_width must be >= 1, got {depth}, {base_width}")
        self.widths = [base_width * 2**i for i in range(depth + 1)]
        stages: list[nn.Module] = [DoubleConv(in_channels, self.widths[0], batch_norm)]
        for i in range(1, depth + 1):
            stages.append(
                nn.Sequential(
                    OrderedDict(
                        pool=nn.MaxPool2d(2),
                        block=DoubleConv(self.widths[i - 1], self.widths[i], batch_norm),
                    )
                )
            )
        self.stages = nn.ModuleList(stages)
        self.out_channels = self.widths[-1]

    def keras_layers(self) -> list[KerasLayer]:
        """The encoder as the common Keras UNET lists it in ``model.layers``, in order.

        ``input``; per level ``k`` (1 … depth + 1) ``pool{k-1}`` (from level 2), ``conv{k}_1``,
        ``conv{k}_2`` (each a Keras ``Conv2D(activation="relu")``: here one conv-BN-ReLU
        block); a ``drop{k}`` (Dropout 0.5) after the last two levels, before their pool. For
        depth 4: input, conv1 ×2, pool1, conv2 ×2, pool2, conv3 ×2, pool3, conv4 ×2, drop4,
        pool4, conv5 ×2, drop5: 17 entries, the first 16 of which hold all 10 convolutions.
        """
        depth = len(self.stages) - 1
        entries: list[KerasLayer] = [("input", None)]
        for i, stage in enumerate(self.stages):
            level = i + 1
            if i == 0:
                block = stage
            else:
                entries.append((f"pool{level - 1}", stage.pool))
                block = stage.block
            entries += [(f"conv{level}_1", block[0]), (f"conv{level}_2", block[1])]
            if level >= depth:  # Keras' drop4 and drop5 (no weights; this encoder has none)
                entries.append((f"drop{level}", None))
        return entries

    def forward(self, x: Tensor) -> list[Tensor]:
        features: list[Tensor] = []
        for stage in self.stages:
            x = stage(x)
            features.append(x)
        return features


class _UpStage(nn.Module):
    def __init__(self, in_channels: int, out_channels: int, batch_norm: bool) -> None:
        super().__init__()
        self.up = nn.ConvTranspose2d(in_channels, out_channels, kernel_size=2, stride=2)
        self.block = DoubleConv(2 * out_channels, out_channels, batch_norm)

    def forward(self, x: Tensor, skip: Tensor) -> Tensor:
        return self.block(torch.cat([skip, self.up(x)], dim=1))


class UNetDecoder(nn.Module):
    """The expanding path: up-sample, concatenate the skip, two convolutions."""

    def __init__(self, widths: list[int], batch_norm: bool = True) -> None:
        super().__init__()
        self.stages = nn.ModuleList(
            _UpStage(widths[i], widths[i - 1], batch_norm) for i in range(len(widths) - 1, 0, -1)
        )

    def forward(self, features: list[Tensor]) -> Tensor:
        x = features[-1]
        for i, stage in enumerate(self.stages):
            x = stage(x, features[-(i + 2)])
        return x


def init_he_normal(module: nn.Module) -> None:
    """He-normal init (fan_in, relu) of every (transposed) convolution, zero biases; BN at 1/0.

    Keras' ``he_normal`` is a truncated normal of the same standard deviation; the difference
    (no truncation at 2σ) is immaterial for training.
    """
    for m in module.modules():
        if isinstance(m, nn.Conv2d | nn.ConvTranspose2d):
            nn.init.kaiming_normal_(m.weight, mode="fan_in", nonlinearity="relu")
            if m.bias is not None:
                nn.init.zeros_(m.bias)
        elif isinstance(m, nn.BatchNorm2d):
            nn.init.ones_(m.weight)
            nn.init.zeros_(m.bias)


def _check_size(x: Tensor, divisor: int) -> None:
    if torch.jit.is_tracing():  # a traced graph keeps no Python checks; avoid TracerWarnings
        return
    if x.shape[-2] % divisor != 0 or x.shape[-1] % divisor != 0:
        raise ValueError(
            "UNET input height and width must be multiples of "
            + str(divisor)
            + ", got "
            + str(x.shape[-2])
            + "x"
            + str(x.shape[-1])
        )


class UNet(nn.Module):
    """Binary leg segmentation: ``[B, C, H, W]`` → logits ``[B, out_channels, H, W]``."""

    def __init__(
        self,
        in_channels: int = 3,
        out_channels: int = 1,
        base_width: int = 64,
        depth: int = 4,
        batch_norm: bool = True,
    ) -> None:
        super().__init__()
        self.size_divisor = 2**depth
        self.encoder = UNetEncoder(in_channels, base_width, depth, batch_norm)
        self.decoder = UNetDecoder(self.encoder.widths, batch_norm)
        self.head = nn.Conv2d(base_width, out_channels, kernel_size=1)
        init_he_normal(self)

    def forward(self, x: Tensor) -> Tensor:
        _check_size(x, self.size_divisor)
        return self.head(self.decoder(self.encoder(x)))


class UNetClassifier(nn.Module):
    """Approach 3's classifier: UNET encoder → two conv blocks → dropout(0.5) → GAP → linear.

    The paper: "the UNET encoder, followed by two convolutional blocks. A dropout layer with
    probability of 50% was added, followed by a GAP and a softmax layer". Each block here is
    conv3×3-BN-ReLU (``head_channels`` wide, default: the encoder's output width); softmax is
    left to the loss, so ``forward`` gives logits.

    **Freezing.** The paper freezes "the first 16 layers of this encoder", a Keras count. Its
    UNET recipe (He-normal init, Adam 1e-4, binary cross-entropy, dropout 0.5) is that of the
    common Keras UNET implementation, whose ``model.layers`` begin with input, conv1 ×2, pool1,
    conv2 ×2, pool2, conv3 ×2, pool3, conv4 ×2, drop4, pool4, conv5 ×2 (a ``Conv2D`` carries
    its ReLU, so it is one layer): those 16 are the **whole encoder**. ``frozen_layers``
    counts in those Keras units (:meth:`UNetEncoder.keras_layers`): a unit here is a conv-BN-
    ReLU block (its batch norm, an addition of this project, goes with its convolution), a
    max-pool, or a weightless entry (the Input, the Dropouts). So the default 16 freezes all
    10 encoder convolutions; 7 (input, conv1 ×2, pool1, conv2 ×2, pool2) freezes levels 1-2
    only; ``-1`` freezes every unit, ``0`` none. Frozen parameters get ``requires_grad=False``
    and frozen BatchNorm layers stay in eval mode (running statistics unchanged) after
    ``train()``. ``docs/fidelity.md`` has the mapping as a table.
    """

    __jit_unused_properties__ = ["cam_layer"]
    # the frozen BatchNorm layers (kept in eval mode by ``train()``) are Python-side only
    __jit_ignored_attributes__ = ["_frozen_bn"]

    def __init__(
        self,
        num_classes: int = 4,
        in_channels: int = 3,
        base_width: int = 64,
        depth: int = 4,
        batch_norm: bool = True,
        head_channels: int | None = None,
        dropout: float = 0.5,
        frozen_layers: int = 16,
    ) -> None:
        super().__init__()
        self.num_classes = num_classes
        self.size_divisor = 2**depth
        self.encoder = UNetEncoder(in_channels, base_width, depth, batch_norm)
        width = head_channels or self.encoder.out_channels
        self.blocks = nn.Sequential(
            ConvBNReLU(self.encoder.out_channels, width, batch_norm),
            ConvBNReLU(width, width, batch_norm),
        )
        self.dropout = nn.Dropout(dropout)
        self.pool = nn.AdaptiveAvgPool2d(1)
        self.fc = nn.Linear(width, num_classes)
        init_he_normal(self)
        self.frozen_layers = 0
        self._frozen_bn = []
        self.freeze_layers(frozen_layers)

    @property
    def cam_layer(self) -> nn.Module:
        """Grad-CAM's layer: the last convolutional block (its ReLU output)."""
        return self.blocks[-1]

    def freeze_layers(self, n: int) -> None:
        """Freeze the encoder's first ``n`` Keras layers (``-1``: all) and unfreeze the rest."""
        units = self.encoder.keras_layers()
        if n == -1:
            n = len(units)
        if not 0 <= n <= len(units):
            raise ConfigError(
                f"frozen_layers must be between 0 and {len(units)} (Keras layers of the "
                f"encoder, or -1 for the whole encoder), got {n}"
            )
        frozen_bn: list[nn.Module] = []
        for i, (_, module) in enumerate(units):
            if module is None:
                continue
            for p in module.parameters():
                p.requires_grad_(i >= n)
            if i < n:
                frozen_bn += [m for m in module.modules() if isinstance(m, nn.BatchNorm2d)]
        self.frozen_layers = n
        # A plain list (not a ModuleList) so the state dict and TorchScript ignore it.
        self._frozen_bn = frozen_bn
        self.train(self.training)

    def train(self, mode: bool = True) -> UNetClassifier:
        """``nn.Module.train`` but frozen BatchNorm layers stay in eval mode (smp habit)."""
        super().train(mode)
        for bn in self._frozen_bn:
            bn.eval()
        return self

    def forward(self, x: Tensor) -> Tensor:
        _check_size(x, self.size_divisor)
        x = self.encoder(x)[-1]
        x = self.dropout(self.blocks(x))
        return self.fc(self.pool(x).flatten(1))


def load_encoder_from_unet(
    classifier: UNetClassifier, unet_state_dict: Mapping[str, Tensor] | nn.Module
) -> UNetClassifier:
    """Copy a trained :class:`UNet`'s encoder weights (``encoder.*`` keys) into ``classifier``.

    Both must have been built with the same ``in_channels``, ``base_width``, ``depth`` and
    ``batch_norm``; any difference is a one-line :class:`ConfigError`. Freezing is unchanged.
    """
    if isinstance(unet_state_dict, nn.Module):
        unet_state_dict = unet_state_dict.state_dict()
    prefix = "encoder."
    encoder_state = {
        k[len(prefix) :]: v for k, v in unet_state_dict.items() if k.startswith(prefix)
    }
    if not encoder_state:
        raise ConfigError("the UNET state dict has no 'encoder.*' keys; is it a walkintent unet?")
    load_weights_into(classifier.encoder, encoder_state, "the UNET encoder state dict")
    return classifier


def _load_path_weights(model: nn.Module, weights: Weights, name: str) -> None:
    choice = parse_weights(weights)
    if choice == "imagenet":
        raise ConfigError(f"there are no ImageNet weights for {name}; use 'none' or a path")
    if isinstance(choice, Path):
        load_weights_into(model, load_state_dict_file(choice), str(choice))


@register_model()
def unet(
    num_classes: int = 1,
    in_channels: int = 3,
    weights: Weights = "none",
    *,
    base_width: int = 64,
    depth: int = 4,
    batch_norm: bool = True,
) -> UNet:
    """Approach 3, step 1: leg segmentation. ``num_classes`` is the number of output channels
    (1: binary logits, use with ``BCEWithLogitsLoss``)."""
    model = UNet(in_channels, num_classes, base_width, depth, batch_norm)
    _load_path_weights(model, weights, "unet")
    return model


@register_model()
def unet_classifier(
    num_classes: int = 4,
    in_channels: int = 3,
    weights: Weights = "none",
    *,
    base_width: int = 64,
    depth: int = 4,
    batch_norm: bool = True,
    head_channels: int | None = None,
    dropout: float = 0.5,
    frozen_layers: int = 16,
    unet_weights: str | Path | None = None,
) -> UNetClassifier:
    """Approach 3, step 2: the intention classifier on a UNET encoder.

    ``unet_weights``: a trained :func:`unet`'s state dict whose encoder initialises this one
    (applied before ``weights``, a full classifier state dict, if both are given).
    """
    model = UNetClassifier(
        num_classes,
        in_channels,
        base_width,
        depth,
        batch_norm,
        head_channels,
        dropout,
        frozen_layers,
    )
    if unet_weights is not None:
        path = Path(unet_weights).expanduser()
        load_encoder_from_unet(model, load_state_dict_file(path))
    _load_path_weights(model, weights, "unet_classifier")
    return model
