"""YAML experiment configs with presets and dotted command-line overrides.

A config is a nested mapping loaded from ``configs/<name>.yaml``. Its optional ``presets`` member
maps a preset name to dotted overrides (``{"trainer.max_epochs": 3}``); the chosen preset is
applied first, then the user's ``--set key=value`` overrides, so the command line always wins.
Values of ``--set`` are parsed as YAML scalars (``3`` is an int, ``1e-3`` a float, ``[1, 2]`` a
list, ``none``/``null`` None).
"""

from __future__ import annotations

import copy
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any

import yaml

from walkintent.errors import ConfigError

CONFIG_DIR = Path(__file__).resolve().parent.parent / "configs"


def config_path(name: str | Path) -> Path:
    """A config file: a path as given, or a name under the project's ``configs/`` folder."""
    path = Path(name)
    if path.suffix in (".yaml", ".yml"):
        if not path.is_file():
            raise ConfigError(f"{path}: config file does not exist")
        return path
    candidate = CONFIG_DIR / f"{name}.yaml"
    if not candidate.is_file():
        known = sorted(p.stem for p in CONFIG_DIR.glob("*.yaml"))
        raise ConfigError(f"unknown config {name!r}; known: {', '.join(known)}")
    return candidate


def load_yaml(path: Path) -> dict[str, Any]:
    try:
        data = yaml.safe_load(path.read_text(encoding="utf-8"))
    except yaml.YAMLError as exc:
        first = str(exc).splitlines()[0]
        raise ConfigError(f"{path}: not valid YAML ({first})") from None
    if not isinstance(data, dict):
        raise ConfigError(f"{path}: must hold a mapping at the top level")
    return data


def parse_override(text: str) -> tuple[str, Any]:
    """``"trainer.max_epochs=30"`` → ``("trainer.max_epochs", 30)``."""
    key, sep, raw = text.partition("=")
    key = key.strip()
    if not sep or not key or any(not part for part in key.split(".")):
        raise ConfigError(f"override {text!r} must look like section.key=value")
    try:
        value = yaml.safe_load(raw) if raw.strip() else None
    except yaml.YAMLError:
        raise ConfigError(f"override {text!r}: value is not valid YAML") from None
    if isinstance(value, str) and value.lower() == "none":
        value = None
    return key, value


def set_dotted(config: dict[str, Any], key: str, value: Any, *, strict: bool = True) -> None:
    """Set ``a.b.c`` in a nested dict; with ``strict`` the key must already exist."""
    parts = key.split(".")
    node: Any = config
    for i, part in enumerate(parts[:-1]):
        if not isinstance(node, dict) or part not in node or not isinstance(node[part], dict):
            where = ".".join(parts[: i + 1])
            raise ConfigError(f"unknown config section {where!r} in override {key!r}")
        node = node[part]
    if strict and parts[-1] not in node:
        known = ", ".join(f"{'.'.join(parts[:-1] + [k])}" for k in sorted(node))
        raise ConfigError(f"unknown config key {key!r} (known here: {known})")
    node[parts[-1]] = value


def get_dotted(config: Mapping[str, Any], key: str) -> Any:
    node: Any = config
    for part in key.split("."):
        if not isinstance(node, Mapping) or part not in node:
            raise ConfigError(f"config has no key {key!r}")
        node = node[part]
    return node


def apply_overrides(
    config: Mapping[str, Any], overrides: Mapping[str, Any] | Iterable[str]
) -> dict[str, Any]:
    """A copy of ``config`` with dotted overrides applied (a mapping or ``key=value`` strings)."""
    result = copy.deepcopy(dict(config))
    items = overrides.items() if isinstance(overrides, Mapping) else map(parse_override, overrides)
    for key, value in items:
        set_dotted(result, key, value)
    return result


def merge(base: Mapping[str, Any], override: Mapping[str, Any]) -> dict[str, Any]:
    """Deep merge: mappings merge key by key, anything else in ``override`` replaces."""
    result = copy.deepcopy(dict(base))
    for key, value in override.items():
        if isinstance(value, Mapping) and isinstance(result.get(key), Mapping):
            result[key] = merge(result[key], value)
        else:
            result[key] = copy.deepcopy(value)
    return result


def _load_with_parents(path: Path, seen: tuple[Path, ...] = ()) -> dict[str, Any]:
    """A config with its ``extends: <name>`` chain merged in (the child wins)."""
    if path in seen:
        raise ConfigError(f"{path}: 'extends' forms a cycle")
    raw = load_yaml(path)
    parent = raw.pop("extends", None)
    if parent is None:
        return raw
    base = _load_with_parents(config_path(str(parent)), (*seen, path))
    presets = merge(base.pop("presets", {}) or {}, raw.pop("presets", {}) or {})
    merged = merge(base, raw)
    if presets:
        merged["presets"] = presets
    return merged


def load_config(
    name: str | Path, *, preset: str | None = None, overrides: Iterable[str] = ()
) -> dict[str, Any]:
    """Load a config, apply ``preset`` then ``overrides``; the result has no ``presets`` key."""
    path = config_path(name)
    raw = _load_with_parents(path)
    presets = raw.pop("presets", {}) or {}
    if preset is not None:
        if preset not in presets:
            known = ", ".join(sorted(presets)) or "none"
            raise ConfigError(f"{path}: unknown preset {preset!r} (known: {known})")
        raw = apply_overrides(raw, presets[preset] or {})
    raw = apply_overrides(raw, list(overrides))
    raw["preset"] = preset
    return raw
