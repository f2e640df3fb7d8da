"""Decision rules: what turns each window's softmax into the accepted class, as objects.

A rule has a ``name``, ``decide(probabilities, time_s) -> int`` (called once per window, in
time order), ``reset()`` (a new stream) and ``config() -> dict`` (its parameters, for
``summary.json``).  Rules register like models (:func:`register_rule`, as
:func:`walkintent.models.register_model`), and :func:`decision_rule` builds one by name:

* ``"paper"``: the paper's post-processing, :class:`~walkintent.online.PostProcessor`
  (argmax, then a change only after the accepted action lasted ``min_duration_s`` = 2 s, never
  turn right ↔ turn left), unchanged;
* ``"filter"``: the probabilistic online filter,
  :class:`~walkintent.online.filter.ProbabilisticFilter` (an HMM
  forward filter with the circuit's grammar; parameters
  :class:`~walkintent.online.filter.FilterParams`);
* ``"none"``: the raw argmax of every window.

Which rule and which parameters (:func:`resolve_rule`): a run's config has a typed ``online``
section (:class:`walkintent.config.OnlineConfig`: ``rule``, the paper rule's
``min_duration_s`` and ``forbidden``, the filter's ``online.filter.*``) that gives the default
rule and every rule's parameters; a model file alone has the schema's defaults. Each rule
names, at registration, the key of each of its parameters in that section, so one override
language sets them all: ``--set online.filter.dwell_s=1.5``. A rule named explicitly
(``--rule``) wins over the config's. The deprecated ``--rule-param key=value``
(:func:`parse_rule_params`) is translated into the same ``online.<key>`` overrides
(:func:`rule_param_overrides`).
"""

from __future__ import annotations

import dataclasses
import typing
from collections.abc import Callable, Mapping, Sequence
from typing import Any, ClassVar, Protocol, TypeVar, runtime_checkable

import numpy as np

from walkintent import vocab
from walkintent.config import OnlineConfig, get_dotted, online_config
from walkintent.errors import ConfigError
from walkintent.online.filter import FilterParams, ProbabilisticFilter
from walkintent.online.postprocess import PostProcessor
from walkintent.vocab import RULES  # the rule names the config accepts

__all__ = [
    "RULES",
    "DecisionRule",
    "RawArgmax",
    "decision_rule",
    "list_rules",
    "parse_rule_params",
    "register_rule",
    "resolve_rule",
    "rule_config",
    "rule_decide",
    "rule_defaults",
    "rule_name",
    "rule_param_overrides",
    "rule_params",
]


@runtime_checkable
class DecisionRule(Protocol):
    """What :class:`~walkintent.online.StreamingDecoder` calls once per window."""

    name: ClassVar[str]

    def decide(self, probabilities: Sequence[float] | np.ndarray, time_s: float) -> int: ...

    def reset(self) -> None: ...

    def config(self) -> dict[str, Any]: ...


class RawArgmax:
    """The ``none`` rule: every window's argmax, as it is."""

    name: ClassVar[str] = "none"

    def decide(self, probabilities: Sequence[float] | np.ndarray, time_s: float) -> int:
        return int(np.argmax(np.asarray(probabilities)))

    def reset(self) -> None:
        pass

    def config(self) -> dict[str, Any]:
        return {}

    def __repr__(self) -> str:
        return "RawArgmax()"


BuilderT = TypeVar("BuilderT", bound=Callable[..., DecisionRule])


@dataclasses.dataclass(frozen=True)
class _Registered:
    build: Callable[..., DecisionRule]
    #: Each keyword parameter's key in the config's ``online`` section (``"filter.dwell_s"``).
    keys: Mapping[str, str]


_RULES: dict[str, _Registered] = {}


def register_rule(
    name: str, keys: Mapping[str, str] | None = None
) -> Callable[[BuilderT], BuilderT]:
    """Register a rule builder (keyword parameters → a :class:`DecisionRule`) under ``name``.

    ``keys`` maps each parameter the config sets to its key in the ``online`` section (its
    default comes from there, and ``--set online.<key>=…`` sets it); a parameter left out is
    the builder's to default. The name joins :data:`walkintent.vocab.RULES`, so the config
    accepts ``online.rule: <name>``. A second registration of a name is refused
    (``ValueError``), as for models: the same config must not build different rules depending
    on import order.
    """

    def decorator(fn: BuilderT) -> BuilderT:
        if name in _RULES:
            raise ValueError(f"a decision rule named {name!r} is already registered")
        _RULES[name] = _Registered(fn, dict(keys or {}))
        vocab.RULES.add(name)
        return fn

    return decorator


def list_rules() -> list[str]:
    """The registered rule names, in registration order (paper, filter, none first)."""
    return list(_RULES)


def _registered(name: str) -> _Registered:
    try:
        return _RULES[name]
    except KeyError:
        known = ", ".join(_RULES)
        raise ConfigError(f"unknown decision rule {name!r}; choose one of {known}") from None


@register_rule("paper", {"min_duration_s": "min_duration_s", "forbidden": "forbidden"})
def paper_rule(**params: Any) -> PostProcessor:
    """The paper's post-processing (:class:`~walkintent.online.PostProcessor`)."""
    return PostProcessor(**params)


@register_rule("filter", {f.name: f"filter.{f.name}" for f in dataclasses.fields(FilterParams)})
def filter_rule(**params: Any) -> ProbabilisticFilter:
    """The probabilistic online filter, its parameters the config's ``online.filter``."""
    return ProbabilisticFilter(FilterParams(**params))


@register_rule("none")
def raw_argmax(**params: Any) -> RawArgmax:
    """Every window's argmax."""
    if params:
        raise ConfigError(f"decision rule 'none' takes no parameters, got {sorted(params)}")
    return RawArgmax()


def decision_rule(name: str, **params: Any) -> DecisionRule:
    """The rule registered as ``name`` (see :func:`list_rules`) with its keyword parameters."""
    registered = _registered(name)
    try:
        return registered.build(**params)
    except TypeError as e:  # an unknown keyword
        raise ConfigError(f"decision rule {name!r}: {e}") from None


def rule_decide(rule: Any, probabilities: np.ndarray, time_s: float) -> int:
    """``rule.decide(probabilities, time_s)``; an older object with only ``step(raw_class,
    time_s)`` (a post-processor) is given the argmax."""
    decide = getattr(rule, "decide", None)
    if decide is not None:
        return int(decide(probabilities, time_s))
    return int(rule.step(int(np.argmax(probabilities)), time_s))


def rule_name(rule: Any) -> str:
    """The rule's name (``"custom"`` for an object without one)."""
    return str(getattr(rule, "name", "custom"))


def rule_config(rule: Any) -> dict[str, Any]:
    """The rule's parameters (``{}`` for an object that does not report them)."""
    config = getattr(rule, "config", None)
    return dict(config()) if callable(config) else {}


def _typed(online: Mapping[str, Any] | OnlineConfig | None) -> OnlineConfig:
    return online if isinstance(online, OnlineConfig) else online_config(online)


def rule_params(
    name: str, online: Mapping[str, Any] | OnlineConfig | None = None
) -> dict[str, Any]:
    """The keyword parameters of rule ``name`` from a run's ``online`` section (a mapping or an
    ``OnlineConfig``; None: the schema's defaults). A None value is left out: the builder's
    own default (the paper's turn right ↔ turn left for ``forbidden``)."""
    section = dataclasses.asdict(_typed(online))
    out = {}
    for param, key in _registered(name).keys.items():
        value = get_dotted(section, key)
        if value is not None:
            out[param] = value
    return out


def rule_defaults(
    online: Mapping[str, Any] | OnlineConfig | None = None,
) -> dict[str, dict[str, Any]]:
    """Every registered rule's parameters from a run's ``online`` section (:func:`rule_params`),
    as :func:`decision_rule` takes them."""
    typed = _typed(online)
    return {name: rule_params(name, typed) for name in _RULES}


def parse_rule_params(items: Sequence[str] | None) -> dict[str, str]:
    """``["dwell_s=1.5", ...]`` (repeatable ``--rule-param``) as ``{"dwell_s": "1.5"}``; the
    values stay strings until :func:`resolve_rule` knows the rule (the last of a key wins)."""
    out: dict[str, str] = {}
    for item in items or ():
        key, sep, value = item.partition("=")
        key, value = key.strip(), value.strip()
        if not sep or not key or not value:
            raise ConfigError(f"--rule-param {item!r}: write it as key=value, e.g. dwell_s=1.5")
        out[key] = value
    return out


_READ_HINTS = {
    float: "not a number",
    int: "not an integer",
    "floats": "write comma-separated numbers (or none)",
    "pairs": "write class pairs as 2-3,3-2 (or none)",
}


def _field_type(key: str) -> Any:
    """The schema's type of the dotted ``online.…`` key (``list[float] | None``)."""
    node: Any = OnlineConfig
    for part in key.split(".")[1:]:
        node = typing.get_type_hints(node)[part]
    return node


def _read(rule: str, param: str, key: str, text: str) -> Any:
    """A ``--rule-param`` string as the config field ``key`` takes it: a number, or the comma
    forms of a list (``0.4,0.3,0.15,0.15``; class pairs ``2-3,3-2``; ``none``)."""
    kind = _field_type(key)
    optional = type(None) in typing.get_args(kind)
    if optional:
        kind = next(a for a in typing.get_args(kind) if a is not type(None))
    if typing.get_origin(kind) is list:
        kind = "pairs" if typing.get_origin(typing.get_args(kind)[0]) is list else "floats"
    none = text.lower() in ("none", "null")
    try:
        if kind == "pairs":
            pairs = [] if none else [v.split("-") for v in text.split(",")]
            return [[int(a), int(b)] for a, b in pairs]
        if kind == "floats":
            return None if none else [float(v) for v in text.split(",")]
        return None if none and optional else kind(text)
    except ValueError:  # also a pair that is not two numbers
        hint = _READ_HINTS.get(kind, "not valid")
        raise ConfigError(f"decision rule {rule!r} parameter {param}={text!r}: {hint}") from None


def rule_param_overrides(name: str, params: Mapping[str, Any] | None) -> list[tuple[str, Any]]:
    """Rule ``name``'s parameters (``{"dwell_s": "1.5"}``, as ``--rule-param`` gives them) as
    the ``online.<key>`` overrides they stand for (``online.filter.dwell_s``); a string value
    is read as that field's type. An unknown parameter is a :class:`ConfigError` naming it."""
    keys = _registered(name).keys
    out: list[tuple[str, Any]] = []
    for param, value in (params or {}).items():
        if param not in keys:
            takes = f"its parameters: {', '.join(keys)}" if keys else "it takes none"
            raise ConfigError(f"decision rule {name!r} has no parameter {param!r} ({takes})")
        key = f"online.{keys[param]}"
        out.append((key, _read(name, param, key, value) if isinstance(value, str) else value))
    return out


def resolve_rule(
    rule: str | None,
    online: Mapping[str, Any] | OnlineConfig | None = None,
    overrides: Mapping[str, Any] | None = None,
    min_duration_s: float | None = None,
) -> tuple[str, dict[str, Any]]:
    """The rule's name and parameters: ``rule``, else the config's ``online.rule``; its
    parameters from ``online`` (:func:`rule_params`) after ``min_duration_s``
    (``--min-duration``: the paper rule's, an error for another rule) and then ``overrides``
    (the rule's parameters, as from ``--rule-param``: :func:`rule_param_overrides`), each an
    ``online.<key>`` override checked by the config. An unknown rule or parameter, or a value
    that is not of its type, is a :class:`ConfigError` naming it."""
    section = _typed(online)
    name = rule if rule is not None else section.rule
    items: list[tuple[str, Any]] = []
    if min_duration_s is not None:
        if "min_duration_s" not in _registered(name).keys:
            raise ConfigError(
                f"--min-duration is the paper rule's minimum duration; the rule is {name!r} "
                "(set its parameters with --set online.<key>=value)"
            )
        items.append((f"online.{_registered(name).keys['min_duration_s']}", min_duration_s))
    items += rule_param_overrides(name, overrides)
    if items:
        section = online_config(section, dict(items))
    return name, rule_params(name, section)
