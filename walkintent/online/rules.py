"""Decision rules: what turns each window's softmax into the accepted class, as objects.

A rule has a ``name``, ``decide(probabilities, time_s) -> int`` (called once per window, in
time order), ``reset()`` (a new stream) and ``config() -> dict`` (its parameters, for
``summary.json``).  :func:`decision_rule` builds one by name:

* ``"paper"``: the paper's post-processing, :class:`~walkintent.online.PostProcessor`
  (argmax, then a change only after the accepted action lasted ``min_duration_s`` = 2 s, never
  turn right ↔ turn left), unchanged;
* ``"none"``: the raw argmax of every window;
* ``"filter"``: the probabilistic online filter,
  :class:`~walkintent.online.filter.ProbabilisticFilter` (an HMM
  forward filter with the circuit's grammar; parameters
  :class:`~walkintent.online.filter.FilterParams`).

Which rule and which parameters (:func:`resolve_rule`): a run's config has an ``online``
section (``walkintent.config.OnlineConfig``: ``rule``, the paper rule's ``min_duration_s``, the
filter's ``dwell_s``, ``emission_floor``, ``switch_threshold``, ``class_prior``) that gives the
default rule and every rule's default parameters; a model file alone has the schema's defaults.
A rule named explicitly (``--rule``) wins over the config's, and single parameters are
overridden on top (``--rule-param key=value``, :func:`parse_rule_params`).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any, ClassVar, Protocol, runtime_checkable

import numpy as np

from walkintent.errors import ConfigError
from walkintent.online.filter import FilterParams, ProbabilisticFilter
from walkintent.online.postprocess import PostProcessor
from walkintent.vocab import RULES  # the rule names decision_rule knows

__all__ = [
    "RULES",
    "RULE_PARAMETERS",
    "DecisionRule",
    "RawArgmax",
    "decision_rule",
    "online_section",
    "parse_rule_params",
    "resolve_rule",
    "rule_config",
    "rule_decide",
    "rule_defaults",
    "rule_name",
]


#: The parameters each rule takes, and how a ``key=value`` string of each is read: ``float``,
#: ``int``, ``floats`` (comma-separated, or ``none``), ``pairs`` (``2-3,3-2``, or ``none``).
RULE_PARAMETERS: dict[str, dict[str, str]] = {
    "paper": {"min_duration_s": "float", "forbidden": "pairs"},
    "filter": {
        "dwell_s": "float",
        "rate_hz": "float",
        "emission_floor": "float",
        "switch_threshold": "float",
        "class_prior": "floats",
        "forbidden": "pairs",
        "num_classes": "int",
    },
    "none": {},
}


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


def decision_rule(name: str, **params: Any) -> DecisionRule:
    """The rule called ``name`` (one of :data:`RULES`) with its keyword parameters."""
    try:
        if name == "paper":
            return PostProcessor(**params)
        if name == "filter":
            return ProbabilisticFilter(FilterParams(**params))
    except TypeError as e:  # an unknown keyword
        raise ConfigError(f"decision rule {name!r}: {e}") from None
    if name == "none":
        if params:
            raise ConfigError(f"decision rule 'none' takes no parameters, got {sorted(params)}")
        return RawArgmax()
    raise ConfigError(f"unknown decision rule {name!r}; choose one of {', '.join(RULES)}")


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


def _online_mapping(online: Mapping[str, Any] | Any | None) -> dict[str, Any]:
    """The ``online`` config section as a plain dict (None: the schema's defaults)."""
    from walkintent.config import OnlineConfig

    if online is None:
        online = OnlineConfig()
    if dataclasses.is_dataclass(online) and not isinstance(online, type):
        return dataclasses.asdict(online)
    return dict(online)


def rule_defaults(online: Mapping[str, Any] | Any | None = None) -> dict[str, dict[str, Any]]:
    """Every rule's default parameters from a run's ``online`` config section (a mapping or an
    ``OnlineConfig``; None: the schema's defaults), as :func:`decision_rule` takes them."""
    section = _online_mapping(online)
    filt = dict(section.get("filter") or {})
    prior = filt.get("class_prior")
    filt["class_prior"] = None if prior is None else tuple(float(v) for v in prior)
    return {
        "paper": {"min_duration_s": float(section.get("min_duration_s", 2.0))},
        "filter": filt,
        "none": {},
    }


def online_section(source: str | Path) -> dict[str, Any] | None:
    """The ``online`` section of a run folder's config (validated); None for a model file or
    an export folder, which carry no config."""
    from walkintent.run_folder import RunFolder

    source = Path(source)
    if not (source.is_dir() and RunFolder.is_run(source)):
        return None
    return dict(RunFolder(source).config().get("online") or {})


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
    "float": "not a number",
    "int": "not an integer",
    "floats": "write comma-separated numbers (or none)",
    "pairs": "write class pairs as 2-3,3-2 (or none)",
}


def _read(rule: str, key: str, kind: str, text: str) -> Any:
    """One ``key=value`` string as the parameter's type (``kind``, see RULE_PARAMETERS)."""
    none = text.lower() in ("none", "null")
    try:
        if kind == "float":
            return float(text)
        if kind == "int":
            return int(text)
        if kind == "floats":
            return None if none else tuple(float(v) for v in text.split(","))
        if none:  # pairs
            return ()
        pairs = [v.split("-") for v in text.split(",")]
        return tuple((int(a), int(b)) for a, b in pairs)
    except ValueError:  # also a pair that is not two numbers
        raise ConfigError(
            f"decision rule {rule!r} parameter {key}={text!r}: {_READ_HINTS[kind]}"
        ) from None


def resolve_rule(
    rule: str | None,
    online: Mapping[str, Any] | Any | None = None,
    overrides: Mapping[str, Any] | None = None,
    min_duration_s: float | None = None,
) -> tuple[str, dict[str, Any]]:
    """The rule's name and parameters: ``rule``, else the config's ``online.rule``; its
    defaults from ``online`` (:func:`rule_defaults`), then ``min_duration_s`` (``--min-duration``:
    the paper rule's, an error for another rule), then ``overrides`` on top (a string value, as
    from ``--rule-param``, is read as the parameter's type). An unknown rule or parameter, or a
    value that is not of its type, is a :class:`ConfigError` naming it."""
    section = _online_mapping(online)
    name = rule if rule is not None else str(section.get("rule", "paper"))
    if name not in RULES:
        raise ConfigError(f"unknown decision rule {name!r}; choose one of {', '.join(RULES)}")
    params = dict(rule_defaults(section)[name])
    if min_duration_s is not None:
        if name != "paper":
            raise ConfigError(
                f"--min-duration is the paper rule's minimum duration; the rule is {name!r} "
                "(set its parameters with --rule-param key=value)"
            )
        params["min_duration_s"] = min_duration_s
    known = RULE_PARAMETERS[name]
    for key, value in (overrides or {}).items():
        if key not in known:
            takes = f"its parameters: {', '.join(known)}" if known else "it takes none"
            raise ConfigError(f"decision rule {name!r} has no parameter {key!r} ({takes})")
        params[key] = _read(name, key, known[key], value) if isinstance(value, str) else value
    return name, params
