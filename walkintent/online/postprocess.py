"""The paper's post-processing of online decisions: a minimum action duration and no TR ↔ TL.

The raw decision of each new window is noisy at action changes (on-off flicker).  The paper
accepts a change of action only when the previously *accepted* action has lasted at least a
minimum duration (2 s: at least two whole steps at every speed of the study), and never lets a
turn right follow a turn left directly (or the reverse).  A change that passes both tests is
accepted at once, on the very decision that proposes it, so a correct prediction is never
delayed; a change that fails is dropped (the accepted action continues) and proposed again by
the next raw decision that still differs.

A window whose probabilities have no unique maximum (the kinematic decoder's "no measurement",
the uniform distribution, :class:`walkintent.models.KinematicDecoder`) proposes the accepted
action, so an outage of the depth camera never becomes a command.  The paper does not say
what a tie means; ``argmax`` would pick the lowest class index (stop).

Durations are measured on the decisions' own timestamps, so dropped frames or a camera that
runs slower than 15 Hz do not change the rule.  The first decision of a stream is accepted as
it is.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from typing import Any, ClassVar

import numpy as np

from walkintent.data.schema import TURN_LEFT, TURN_RIGHT
from walkintent.errors import ConfigError

#: Direct changes the paper forbids: (accepted action, proposed action).
PAPER_FORBIDDEN: tuple[tuple[int, int], ...] = ((TURN_RIGHT, TURN_LEFT), (TURN_LEFT, TURN_RIGHT))
#: The paper's minimum action duration, seconds.
PAPER_MIN_DURATION_S = 2.0


@dataclass
class PostProcessor:
    """Stateful form of the rule, for streams: ``accepted = pp.step(raw_class, time_s)``.

    ``min_duration_s = 0`` and ``forbidden = ()`` turn the rule off (output = input).

    As a decision rule (:mod:`walkintent.online.rules`, name ``"paper"``) it is called as
    ``rule.decide(probabilities, time_s)``, which is ``step(argmax(probabilities), time_s)``.
    """

    name: ClassVar[str] = "paper"

    min_duration_s: float = PAPER_MIN_DURATION_S
    forbidden: Sequence[tuple[int, int]] = PAPER_FORBIDDEN
    _current: int | None = field(default=None, init=False, repr=False)
    _since_s: float = field(default=0.0, init=False, repr=False)
    _last_time_s: float | None = field(default=None, init=False, repr=False)

    def __post_init__(self) -> None:
        if not self.min_duration_s >= 0:
            raise ConfigError(
                f"post-processing min_duration_s must be >= 0, got {self.min_duration_s}"
            )
        self.forbidden = tuple((int(a), int(b)) for a, b in self.forbidden)

    @property
    def current(self) -> int | None:
        """The accepted action (``None`` before the first decision)."""
        return self._current

    def reset(self) -> None:
        """Forget the stream (a new trial)."""
        self._current, self._since_s, self._last_time_s = None, 0.0, None

    def step(self, raw_class: int, time_s: float) -> int:
        """The accepted action after the raw decision ``raw_class`` at ``time_s`` seconds."""
        raw_class, time_s = int(raw_class), float(time_s)
        if self._last_time_s is not None and time_s < self._last_time_s:
            raise ValueError(
                f"decision times must not go back ({time_s} after {self._last_time_s})"
            )
        self._last_time_s = time_s
        if self._current is None:
            self._current, self._since_s = raw_class, time_s
        elif raw_class != self._current and self._allows(raw_class, time_s):
            self._current, self._since_s = raw_class, time_s
        return self._current

    def decide(self, probabilities: Sequence[float] | np.ndarray, time_s: float) -> int:
        """The decision-rule interface: :meth:`step` on the argmax of ``probabilities``; with
        no unique maximum (no evidence), on the accepted action."""
        p = np.asarray(probabilities).reshape(-1)
        best = int(np.argmax(p))
        if self._current is not None and np.count_nonzero(p == p[best]) > 1:
            best = self._current
        return self.step(best, time_s)

    def config(self) -> dict[str, Any]:
        """The parameters, JSON-ready (for summary.json)."""
        forbidden = [list(pair) for pair in self.forbidden]
        return {"min_duration_s": self.min_duration_s, "forbidden": forbidden}

    def _allows(self, proposed: int, time_s: float) -> bool:
        # a tiny tolerance so that 30 decisions at exactly 15 Hz count as 2 s despite float sums
        lasted = time_s - self._since_s >= self.min_duration_s - 1e-9
        return lasted and (self._current, proposed) not in self.forbidden


def postprocess(
    raw: Iterable[int] | np.ndarray,
    times_s: Iterable[float] | np.ndarray,
    min_duration_s: float = PAPER_MIN_DURATION_S,
    forbidden: Sequence[tuple[int, int]] = PAPER_FORBIDDEN,
) -> np.ndarray:
    """The accepted action of every decision of one stream (``int64 [N]``), see the module doc."""
    raw = np.asarray(raw, dtype=np.int64).reshape(-1)
    times = np.asarray(times_s, dtype=np.float64).reshape(-1)
    if raw.shape != times.shape:
        raise ValueError(f"{raw.size} decisions but {times.size} times")
    pp = PostProcessor(min_duration_s, forbidden)
    return np.array([pp.step(c, t) for c, t in zip(raw, times, strict=True)], dtype=np.int64)
