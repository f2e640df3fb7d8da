"""A name → builder registry, as torchvision's ``models/_api.py`` and timm's ``create_model``.

Configs and the CLI refer to networks by name (``model: resnet50_ca``); the registry turns that
name into a builder call, so adding a network never touches the training code.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, TypeVar

from torch import nn

from walkintent.errors import ConfigError

__all__ = ["get_model", "get_model_builder", "list_models", "register_model"]

BuilderT = TypeVar("BuilderT", bound=Callable[..., nn.Module])

_MODELS: dict[str, Callable[..., nn.Module]] = {}


def register_model(name: str | None = None) -> Callable[[BuilderT], BuilderT]:
    """Register a builder under ``name`` (default: the function's name); duplicates are refused.

    A silent overwrite would make the same config build different networks depending on import
    order, so a second registration of a name raises ``ValueError`` (a programming error).
    """

    def decorator(fn: BuilderT) -> BuilderT:
        key = name if name is not None else fn.__name__
        if key in _MODELS:
            raise ValueError(f"a model named {key!r} is already registered")
        _MODELS[key] = fn
        return fn

    return decorator


def list_models() -> list[str]:
    """The registered names, sorted."""
    return sorted(_MODELS)


def get_model_builder(name: str) -> Callable[..., nn.Module]:
    """The builder registered as ``name``; an unknown name is a one-line :class:`ConfigError`."""
    try:
        return _MODELS[name]
    except KeyError:
        known = ", ".join(list_models())
        raise ConfigError(f"unknown model {name!r}; known models: {known}") from None


def get_model(name: str, **kwargs: Any) -> nn.Module:
    """Build the model registered as ``name``.

    Arguments that are ``None`` are dropped (timm habit), so an unset config field keeps the
    builder's own default instead of overriding it with ``None``.
    """
    builder = get_model_builder(name)
    return builder(**{k: v for k, v in kwargs.items() if v is not None})
