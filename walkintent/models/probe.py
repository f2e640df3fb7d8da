"""A small CNN that probes what an input form carries (``walkintent data inputs``).

Not one of the paper's networks: it is trained from scratch in seconds on small images, the same
network and schedule for every input (one frame, ADD, DIF), so that the difference between their
validation accuracies says what the input adds over a still image.
"""

from __future__ import annotations

from torch import nn

from walkintent.errors import ConfigError
from walkintent.models.registry import register_model


def _block(cin: int, cout: int) -> nn.Sequential:
    return nn.Sequential(
        nn.Conv2d(cin, cout, 3, padding=1, bias=False), nn.BatchNorm2d(cout), nn.ReLU(inplace=True)
    )


@register_model()
def probe_cnn(
    num_classes: int = 4, in_channels: int = 3, weights: str = "none", width: int = 16
) -> nn.Sequential:
    """Three conv-BN-ReLU blocks (``width``, 2x, 4x channels; max-pool after the first two),
    global average pooling and a linear layer.  Always randomly initialised (``weights`` must be
    "none"): a probe of the data, not of ImageNet."""
    if weights not in (None, "none"):
        raise ConfigError(f"probe_cnn has no pretrained weights (got weights={weights!r})")
    return nn.Sequential(
        nn.BatchNorm2d(in_channels),
        _block(in_channels, width),
        nn.MaxPool2d(2),
        _block(width, 2 * width),
        nn.MaxPool2d(2),
        _block(2 * width, 4 * width),
        nn.AdaptiveAvgPool2d(1),
        nn.Flatten(),
        nn.Linear(4 * width, num_classes),
    )
