"""Loading initial weights without ever touching the network.

``weights`` is one of:

* ``"none"``: random initialisation;
* ``"imagenet"``: torchvision's ImageNet weights, read **only** from torchvision's local cache
  (``torch.hub.get_dir()/checkpoints/<file>``, i.e. ``$TORCH_HOME/hub/checkpoints`` or
  ``~/.cache/torch/hub/checkpoints``). The walker's computer and the lab's cluster have no
  network, so a missing file is a one-line :class:`ConfigError` naming the file, where to put it
  and where to get it, rather than a download attempt or a traceback;
* a path to a state dict saved from the *same* walkintent model (``torch.save(m.state_dict())``),
  loaded with ``torch.load(..., weights_only=True)``.
"""

from __future__ import annotations

import math
import os
from collections.abc import Mapping
from pathlib import Path
from urllib.parse import urlparse

import torch
from torch import Tensor, nn
from torchvision.models import WeightsEnum

from walkintent.errors import ConfigError

__all__ = [
    "Weights",
    "adapt_input_conv",
    "imagenet_cache_file",
    "load_imagenet_state_dict",
    "load_state_dict_file",
    "load_weights_into",
    "parse_weights",
    "replace_input_conv",
]

Weights = str | Path


def parse_weights(weights: Weights) -> str | Path:
    """Normalise ``weights`` to ``"none"``, ``"imagenet"`` or a :class:`Path`."""
    if isinstance(weights, Path):
        return weights
    if not isinstance(weights, str):
        raise ConfigError(f"weights must be 'none', 'imagenet' or a path, got {weights!r}")
    lowered = weights.strip().lower()
    if lowered in ("none", "imagenet"):
        return lowered
    if lowered in ("", "null", "random"):
        return "none"
    return Path(weights).expanduser()


def imagenet_cache_file(tv_weights: WeightsEnum) -> Path:
    """Where torchvision keeps (and would download) ``tv_weights``: ``<hub dir>/checkpoints``."""
    filename = os.path.basename(urlparse(tv_weights.url).path)
    return Path(torch.hub.get_dir()) / "checkpoints" / filename


def load_imagenet_state_dict(tv_weights: WeightsEnum, model_name: str) -> dict[str, Tensor]:
    """Read torchvision's cached ImageNet state dict; never download.

    The file's existence is checked before anything else, so no torchvision/torch.hub function
    that could start a download is ever called.
    """
    path = imagenet_cache_file(tv_weights)
    if not path.is_file():
        raise ConfigError(
            f"ImageNet weights for {model_name} are not in torchvision's cache: place "
            f"{path.name} (from {tv_weights.url}) in {path.parent}/ or pass weights=<path to a "
            "state dict>; walkintent never downloads weights"
        )
    return _torch_load(path)


def load_state_dict_file(path: Path) -> dict[str, Tensor]:
    """Read a state dict from ``path`` (``weights_only=True``), with one-line errors."""
    if not path.is_file():
        raise ConfigError(
            f"weights file {path} does not exist (weights must be 'none', "
            "'imagenet' or the path to a saved state dict)"
        )
    state = _torch_load(path)
    if not isinstance(state, Mapping) or not all(isinstance(v, Tensor) for v in state.values()):
        raise ConfigError(
            f"{path}: not a state dict (a mapping of names to tensors); save one "
            "with torch.save(model.state_dict(), path)"
        )
    return dict(state)


def _torch_load(path: Path) -> dict[str, Tensor]:
    try:
        return torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:  # unpickling errors come in many types; all mean a bad file
        first_line = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise ConfigError(f"{path}: cannot be read as a state dict ({first_line})") from exc


def load_weights_into(model: nn.Module, state_dict: Mapping[str, Tensor], source: str) -> None:
    """``model.load_state_dict(state_dict)`` strictly, with an error that says what differs.

    ``load_state_dict`` raises a multi-line ``RuntimeError`` (and even with ``strict=False`` on a
    shape mismatch); this checks keys and shapes first and reports the first few differences.
    """
    own = model.state_dict()
    missing = [k for k in own if k not in state_dict]
    unexpected = [k for k in state_dict if k not in own]
    mismatched = [
        f"{k} {tuple(state_dict[k].shape)} vs {tuple(v.shape)}"
        for k, v in own.items()
        if k in state_dict and state_dict[k].shape != v.shape
    ]
    problems = []
    for label, items in (
        ("missing", missing),
        ("unexpected", unexpected),
        ("shape mismatch (file vs model)", mismatched),
    ):
        if items:
            shown = ", ".join(items[:3]) + (f" and {len(items) - 3} more" if len(items) > 3 else "")
            problems.append(f"{len(items)} {label}: {shown}")
    if problems:
        raise ConfigError(
            f"{source} does not match this model ({'; '.join(problems)}); was it "
            "saved from the same model name with the same options?"
        )
    model.load_state_dict(state_dict)


def adapt_input_conv(weight: Tensor, in_channels: int) -> Tensor:
    """Adapt a pretrained RGB first-conv kernel ``[O, 3, k, k]`` to ``in_channels`` inputs.

    timm's ``adapt_input_conv`` rule: for 1 channel the RGB kernels are summed (a grey image
    then gives the response an RGB image of equal channels would give); for more channels the
    RGB kernels are repeated cyclically and scaled by ``3 / in_channels`` so that the output's
    magnitude stays that of the pretrained network.
    """
    if in_channels == weight.shape[1]:
        return weight.clone()
    if in_channels == 1:
        return weight.sum(dim=1, keepdim=True)
    repeats = math.ceil(in_channels / weight.shape[1])
    tiled = weight.repeat(1, repeats, 1, 1)[:, :in_channels]
    return tiled * (weight.shape[1] / in_channels)


def replace_input_conv(conv: nn.Conv2d, in_channels: int) -> nn.Conv2d:
    """A copy of ``conv`` taking ``in_channels`` inputs, its kernel adapted by
    :func:`adapt_input_conv` (so pretrained weights survive a change of input channels)."""
    if conv.in_channels == in_channels:
        return conv
    new = nn.Conv2d(
        in_channels,
        conv.out_channels,
        kernel_size=conv.kernel_size,  # type: ignore[arg-type]
        stride=conv.stride,  # type: ignore[arg-type]
        padding=conv.padding,  # type: ignore[arg-type]
        dilation=conv.dilation,  # type: ignore[arg-type]
        groups=conv.groups,
        bias=conv.bias is not None,
    )
    with torch.no_grad():
        new.weight.copy_(adapt_input_conv(conv.weight, in_channels))
        if conv.bias is not None and new.bias is not None:
            new.bias.copy_(conv.bias)
    return new
