"""The network's input side: its default and the one minimum the config, the datasets and the
preprocessing contract all check.

A window is resized (aspect kept, centred padding) to a square of ``image_size`` pixels
(:func:`walkintent.data.inputs.make_input`). The minimum is the smallest side every approach's
networks run at: approach 3's UNET halves the image four times and concatenates each skip
connection back, which needs a multiple of 16 (2**4) pixels (it says so); every window backbone
(ResNets, MobileNets, the probe CNN) runs at 16 too, except VGG-16, whose five poolings need 32
(torch refuses a smaller input); ``tests/test_image_size.py`` measures both. It imports nothing
heavy, so the config checks the same figure as the layers below it.
"""

from __future__ import annotations

from walkintent.errors import ConfigError

__all__ = ["DEFAULT_IMAGE_SIZE", "MIN_IMAGE_SIZE", "check_image_size"]

#: The paper's resolution (the ImageNet backbones' native one).
DEFAULT_IMAGE_SIZE = 224
#: The smallest ``image_size`` (see the module doc).
MIN_IMAGE_SIZE = 16


def check_image_size(size: int, key: str = "image_size") -> int:
    """``size`` as an int; a :class:`ConfigError` naming ``key`` when it is below the minimum."""
    if isinstance(size, bool) or int(size) != size or size < MIN_IMAGE_SIZE:
        raise ConfigError(f"{key} must be an integer >= {MIN_IMAGE_SIZE}, got {size!r}")
    return int(size)
