"""Data files shipped inside the package, read with :mod:`importlib.resources`.

The experiment configs are package data: ``walkintent/configs/*.yaml`` (the top-level
``configs/`` folder of the repository is a symlink to it, for people browsing the source). They
are found through the import system, never through the source tree's layout, so the same code
reads them from an editable install, a wheel installed into ``site-packages`` or a zip.

A :class:`~importlib.resources.abc.Traversable` is not always a file on disk: read it with
``read_text``/``open``, or use :func:`importlib.resources.as_file` where a real path is needed.
"""

from __future__ import annotations

from importlib.resources import files
from typing import TYPE_CHECKING

from walkintent.errors import ConfigError

if TYPE_CHECKING:
    from importlib.resources.abc import Traversable

CONFIG_SUFFIX = ".yaml"


def config_dir() -> Traversable:
    """The folder of the shipped configs (``walkintent/configs`` in the installed package)."""
    return files("walkintent") / "configs"


def config_names() -> list[str]:
    """The shipped configs' names (``base``, ``approach1``, ...), sorted."""
    return sorted(
        entry.name[: -len(CONFIG_SUFFIX)]
        for entry in config_dir().iterdir()
        if entry.name.endswith(CONFIG_SUFFIX) and entry.is_file()
    )


def read_config_text(name: str) -> str:
    """The text of the shipped config ``name`` (``approach2`` or ``approach2.yaml``).

    Raises :class:`~walkintent.errors.ConfigError` naming the known configs when there is none
    of that name.
    """
    stem = name[: -len(CONFIG_SUFFIX)] if name.endswith(CONFIG_SUFFIX) else name
    known = config_names()
    if stem not in known:  # also refuses paths ("../x", "a/b"): only the shipped names
        raise ConfigError(f"unknown config {name!r}; known: {', '.join(known)}")
    return (config_dir() / f"{stem}{CONFIG_SUFFIX}").read_text(encoding="utf-8")
