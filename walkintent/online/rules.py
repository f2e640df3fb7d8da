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
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any, ClassVar, Protocol, runtime_checkable

import numpy as np

from walkintent.errors import ConfigError
from walkintent.online.filter import FilterParams, ProbabilisticFilter
from walkintent.online.postprocess import PostProcessor

__all__ = [
    "RULES",
    "DecisionRule",
    "RawArgmax",
    "decision_rule",
    "rule_config",
    "rule_decide",
    "rule_name",
]

#: The rule names :func:`decision_rule` knows.
RULES: tuple[str, ...] = ("paper", "filter", "none")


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
