"""Networks for the walking-intention approaches, built by name through a registry.

>>> from walkintent.models import get_model, list_models
>>> model = get_model("resnet50_ca", num_classes=4, weights="none")

Importing this package registers every builder (``backbones``, ``kinematic``, ``probe``,
``temporal`` and ``unet``).
"""

from walkintent.models import (  # noqa: F401  (registers the builders)
    backbones,
    kinematic,
    probe,
    temporal,
    unet,
)
from walkintent.models.attention import ChannelAttention
from walkintent.models.backbones import (
    mobilenet_v3_small,
    mobilenet_v3_small_ca,
    resnet18,
    resnet18_ca,
    resnet50,
    resnet50_ca,
    vgg16_bn,
)
from walkintent.models.classifier import BackboneClassifier
from walkintent.models.kinematic import KinematicDecoder, kinematic_decoder
from walkintent.models.registry import get_model, get_model_builder, list_models, register_model
from walkintent.models.temporal import (
    StatefulModel,
    TemporalDecoder,
    TemporalStep,
    temporal_decoder,
)
from walkintent.models.unet import (
    UNet,
    UNetClassifier,
    UNetEncoder,
    load_encoder_from_unet,
    unet_classifier,
)
from walkintent.models.unet import unet as unet_model
from walkintent.models.weights import adapt_input_conv, imagenet_cache_file

__all__ = [
    "ChannelAttention",
    "BackboneClassifier",
    "KinematicDecoder",
    "StatefulModel",
    "TemporalDecoder",
    "TemporalStep",
    "UNet",
    "UNetClassifier",
    "UNetEncoder",
    "adapt_input_conv",
    "get_model",
    "get_model_builder",
    "imagenet_cache_file",
    "kinematic_decoder",
    "list_models",
    "load_encoder_from_unet",
    "mobilenet_v3_small",
    "mobilenet_v3_small_ca",
    "register_model",
    "resnet18",
    "resnet18_ca",
    "resnet50",
    "resnet50_ca",
    "unet_classifier",
    "unet_model",
    "temporal_decoder",
    "vgg16_bn",
]
