"""Approaches 1 and 2 (and lighter variants): torchvision backbones with the shared head.

Every builder has the signature ``(num_classes=4, in_channels=3, weights="none", *,
attention=False, reduction=16)``; the ``*_ca`` names are the same builders with
``attention=True`` (approach 2: channel-wise attention after the last convolutional stage).
"""

from __future__ import annotations

from collections import OrderedDict
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from torch import nn
from torchvision import models as tvm

from walkintent.models.classifier import BackboneClassifier
from walkintent.models.registry import register_model
from walkintent.models.weights import (
    Weights,
    imagenet_cache_file,
    load_imagenet_state_dict,
    load_state_dict_file,
    load_weights_into,
    parse_weights,
    replace_input_conv,
)

__all__ = [
    "mobilenet_v3_small",
    "mobilenet_v3_small_ca",
    "resnet18",
    "resnet18_ca",
    "resnet50",
    "resnet50_ca",
    "vgg16_bn",
]


@dataclass(frozen=True)
class _Backbone:
    """How to turn one torchvision network into (features, width, Grad-CAM layer)."""

    build: Callable[..., nn.Module]
    imagenet: tvm.WeightsEnum
    first_conv: str  # dotted path of the first convolution in the torchvision model
    trunk: Callable[[nn.Module], nn.Module]
    num_features: int
    cam_layer: str  # dotted path inside ``BackboneClassifier`` (used when attention is off)


def _resnet_trunk(net: nn.Module) -> nn.Module:
    # Named like torchvision's attributes so checkpoints read "features.layer4.2.conv3.weight".
    names = ("conv1", "bn1", "relu", "maxpool", "layer1", "layer2", "layer3", "layer4")
    return nn.Sequential(OrderedDict((n, getattr(net, n)) for n in names))


_VGG_LAST_ACT = 42  # index of the ReLU after VGG16-BN's last conv (features.40) and BN (.41)


def _vgg_trunk(net: nn.Module) -> nn.Module:
    features = net.features  # type: ignore[union-attr]
    if not isinstance(features[_VGG_LAST_ACT], nn.ReLU):  # torchvision changed its layout
        raise RuntimeError("unexpected torchvision VGG16-BN layout")
    features[_VGG_LAST_ACT] = nn.Tanh()  # the paper: tanh after the last convolution
    return features


def _mobilenet_trunk(net: nn.Module) -> nn.Module:
    return net.features  # type: ignore[return-value]


_BACKBONES: dict[str, _Backbone] = {
    "vgg16_bn": _Backbone(
        tvm.vgg16_bn,
        tvm.VGG16_BN_Weights.IMAGENET1K_V1,
        "features.0",
        _vgg_trunk,
        512,
        f"features.{_VGG_LAST_ACT}",
    ),
    "resnet50": _Backbone(
        tvm.resnet50,
        tvm.ResNet50_Weights.IMAGENET1K_V1,
        "conv1",
        _resnet_trunk,
        2048,
        "features.layer4",
    ),
    "resnet18": _Backbone(
        tvm.resnet18,
        tvm.ResNet18_Weights.IMAGENET1K_V1,
        "conv1",
        _resnet_trunk,
        512,
        "features.layer4",
    ),
    "mobilenet_v3_small": _Backbone(
        tvm.mobilenet_v3_small,
        tvm.MobileNet_V3_Small_Weights.IMAGENET1K_V1,
        "features.0.0",
        _mobilenet_trunk,
        576,
        "features.12",
    ),
}


def _build(
    backbone: str,
    num_classes: int,
    in_channels: int,
    weights: Weights,
    attention: bool,
    reduction: int,
) -> BackboneClassifier:
    spec = _BACKBONES[backbone]
    choice = parse_weights(weights)
    net = spec.build(weights=None)  # never let torchvision fetch anything
    if choice == "imagenet":
        source = str(imagenet_cache_file(spec.imagenet))
        load_weights_into(net, load_imagenet_state_dict(spec.imagenet, backbone), source)
    if in_channels != 3:
        net.set_submodule(
            spec.first_conv, replace_input_conv(net.get_submodule(spec.first_conv), in_channels)
        )
    model = BackboneClassifier(
        spec.trunk(net),
        spec.num_features,
        num_classes,
        attention=attention,
        reduction=reduction,
        cam_layer_name=spec.cam_layer,
    )
    if isinstance(choice, Path):
        load_weights_into(model, load_state_dict_file(choice), str(choice))
    return model


def _register(backbone: str, attention: bool, doc: str) -> Callable[..., BackboneClassifier]:
    """Register ``backbone`` (``backbone + "_ca"`` when ``attention``) as a builder with the
    module's signature, written once here instead of once per network and variant;
    ``attention`` is only the default, as torchvision's and timm's variants are."""

    def builder(
        num_classes: int = 4,
        in_channels: int = 3,
        weights: Weights = "none",
        *,
        attention: bool = attention,
        reduction: int = 16,
    ) -> BackboneClassifier:
        return _build(backbone, num_classes, in_channels, weights, attention, reduction)

    builder.__name__ = builder.__qualname__ = f"{backbone}_ca" if attention else backbone
    builder.__doc__ = doc
    return register_model()(builder)


vgg16_bn = _register(
    "vgg16_bn",
    attention=False,
    doc="""Approach 1: VGG16-BN convolutional part (no FC layers, last max-pool kept as Keras'
    ``include_top=False``), tanh instead of ReLU after the last conv, GAP, linear.

    Grad-CAM layer: the tanh after the last conv+BN (``features.42``), i.e. the last
    convolution's activated maps before the final max-pool (twice the resolution).
    ImageNet: ``vgg16_bn-6c64b313.pth``.
    """,
)
resnet50 = _register(
    "resnet50",
    attention=False,
    doc="""Approach 1: ResNet-50 (He et al.) up to ``layer4``, GAP, linear. Grad-CAM: ``layer4``.
    ImageNet: torchvision's IMAGENET1K_V1 (``resnet50-0676ba61.pth``).""",
)
resnet50_ca = _register(
    "resnet50",
    attention=True,
    doc="""Approach 2: :func:`resnet50` with channel-wise attention after ``layer4``.
    Grad-CAM: the attention block's output.""",
)
resnet18 = _register(
    "resnet18",
    attention=False,
    doc="""A lighter approach 1 for the walker's computer (ImageNet: ``resnet18-f37072fd.pth``).""",
)
resnet18_ca = _register(
    "resnet18",
    attention=True,
    doc=""":func:`resnet18` with channel-wise attention after ``layer4``.""",
)
mobilenet_v3_small = _register(
    "mobilenet_v3_small",
    attention=False,
    doc="""MobileNetV3-Small features (576 channels), GAP, linear; torchvision's 1024-wide hidden
    FC layer is dropped so the head is the same as the other approaches'.
    Grad-CAM: the last conv block (``features.12``).
    ImageNet: ``mobilenet_v3_small-047dcff4.pth``.""",
)
mobilenet_v3_small_ca = _register(
    "mobilenet_v3_small",
    attention=True,
    doc=""":func:`mobilenet_v3_small` with channel-wise attention after the last conv block.""",
)
