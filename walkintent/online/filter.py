"""A probabilistic online decision rule: a causal HMM forward filter over the four classes.

The paper's rule (:mod:`walkintent.online.postprocess`) accepts a change only after the
accepted action has lasted 2 s and never lets turn right follow turn left: one brief wrong
decision right after a real change is *locked in* for 2 s, and a wrong turn direction blocks
the right one.  This rule instead keeps a belief over the current class and updates it with
every window's probabilities, so evidence accumulates and an isolated wrong window is
outvoted by the prior instead of being accepted.

Model (hidden state ``s_t`` ∈ {stop, walk, turn_right, turn_left}, one step per decision):

* **Transitions** ``A[i, j] = P(s_t = j | s_{t-1} = i)``: the circuit's grammar.  With
  ``q = 1 / (dwell_s · rate_hz)`` the per-window switch probability,
  ``A[i, i] = 1 - q`` and ``A[i, j] = q / n_i`` for each of the ``n_i`` classes ``j`` allowed
  after ``i``; a forbidden pair (turn right ↔ turn left) has ``A[i, j] = 0``.  The time spent
  in a class is then geometric with mean ``dwell_s`` seconds: the duration prior that replaces
  the paper's hard 2 s lock.  When the decision times skip windows (dropped frames) the step
  is ``A^k`` with ``k = round(Δt · rate_hz)`` (at least 1).
* **Emissions**: the network's softmax ``p_t`` is a posterior, not a likelihood.  By Bayes
  ``P(x_t | s_t = j) ∝ p_t(j) / π(j)`` with ``π`` the class prior of the training set
  (``class_prior``; ``None`` = uniform, the paper's balanced training set, so ``p_t`` is used
  directly).  The result is mixed with the uniform distribution,
  ``e_t(j) = (1 - ε) · p̃_t(j) + ε / K`` with ``p̃_t`` the prior-corrected vector renormalised
  and ``ε = emission_floor``: no single window can give a likelihood ratio above
  ``((1 - ε) + ε/K) / (ε/K)`` (37 for the default ε = 0.1), so one over-confident wrong
  window cannot beat a self-transition prior ratio of ``(1 - q) / (q / n)`` (87 for the
  defaults) and is never accepted, while two or three consistent windows are.
* **Forward recursion** (causal, normalised each step): ``α_1 ∝ π_0 ⊙ e_1`` with ``π_0``
  uniform, ``α_t ∝ (α_{t-1} A) ⊙ e_t``; ``α_t(j) = P(s_t = j | x_1..x_t)``.
* **Decision**: the argmax of ``α_t`` among the classes allowed after the previous decision
  (so a decision never jumps turn right ↔ turn left directly, even when the filter's mass
  moved through walk within one window).  With ``switch_threshold`` > 0 (hysteresis) the
  decision changes only when the new class's posterior is at least that value, else the
  previous decision is kept; and when the most likely class cannot follow the decision
  directly (turn left decided, turn right most likely) and its posterior reaches the
  threshold, the decision steps to the class between them (stop or walk, whichever is the more
  likely), whatever that class's own posterior.  Why: the intermediate class rarely holds half
  of the posterior, so without that step the threshold would hold a wrong turn direction for
  the whole turn, a missed turn instead of a corrected one.  The first decision is the argmax
  of ``α_1``.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import asdict
from typing import Any, ClassVar

import numpy as np

from walkintent.config import FilterConfig
from walkintent.errors import ConfigError
from walkintent.online.postprocess import PAPER_FORBIDDEN

__all__ = [
    "FilterParams",
    "ProbabilisticFilter",
    "forbidden_pairs",
    "switch_probability",
    "transition_matrix",
]


#: The filter's parameters: the config's ``online.filter`` section, declared and checked there
#: only (``--set online.filter.dwell_s=1.5`` sets one); ``forbidden`` None is the paper's
#: turn right <-> turn left.
FilterParams = FilterConfig


def forbidden_pairs(params: FilterParams) -> tuple[tuple[int, int], ...]:
    """The impossible direct changes (previous class, next class) of ``params``."""
    if params.forbidden is None:
        return PAPER_FORBIDDEN
    return tuple((int(a), int(b)) for a, b in params.forbidden)


def switch_probability(params: FilterParams) -> float:
    """``q``: the probability of leaving the current class at the next window."""
    return 1.0 / (params.dwell_s * params.rate_hz)


def transition_matrix(params: FilterParams) -> np.ndarray:
    """``A[i, j] = P(s_t = j | s_{t-1} = i)``, ``float64 [K, K]``, rows summing to 1."""
    k, q = params.num_classes, switch_probability(params)
    forbidden = set(forbidden_pairs(params))
    a = np.zeros((k, k))
    for i in range(k):
        allowed = [j for j in range(k) if j != i and (i, j) not in forbidden]
        a[i, i] = 1.0 if not allowed else 1.0 - q
        for j in allowed:
            a[i, j] = q / len(allowed)
    return a


class ProbabilisticFilter:
    """The decision rule: ``label = rule.decide(probabilities, time_s)``; ``reset()`` per trial."""

    name: ClassVar[str] = "filter"

    def __init__(self, params: FilterParams | None = None, **kwargs: Any) -> None:
        if params is not None and kwargs:
            raise ConfigError("give the filter FilterParams or keyword parameters, not both")
        self.params = params if params is not None else FilterParams(**kwargs)
        self.transition = transition_matrix(self.params)
        self.forbidden = forbidden_pairs(self.params)
        k = self.params.num_classes
        self._allowed = np.ones((k, k), dtype=bool)
        for a, b in self.forbidden:
            self._allowed[a, b] = False
        prior = self.params.class_prior
        self._inv_prior = None if prior is None else 1.0 / np.asarray(prior, dtype=np.float64)
        self.reset()

    def reset(self) -> None:
        """Forget the stream (a new trial): the belief returns to uniform."""
        self._belief: np.ndarray | None = None
        self._current: int | None = None
        self._last_time_s: float | None = None

    @property
    def current(self) -> int | None:
        """The decided class (``None`` before the first window)."""
        return self._current

    @property
    def posterior(self) -> np.ndarray | None:
        """``α_t``: the filtered posterior after the last window (``None`` before the first)."""
        return None if self._belief is None else self._belief.copy()

    def config(self) -> dict[str, Any]:
        """The parameters, JSON-ready (for summary.json)."""
        d = asdict(self.params)
        d["forbidden"] = [list(p) for p in self.forbidden]
        return d

    def emission(self, probabilities: Sequence[float] | np.ndarray) -> np.ndarray:
        """``e_t``: the window's likelihood vector (see the module doc), summing to 1."""
        p = np.asarray(probabilities, dtype=np.float64).reshape(-1)
        k = self.params.num_classes
        if p.size != k:
            raise ValueError(f"the filter expects {k} probabilities, got {p.size}")
        if not np.all(np.isfinite(p)) or np.any(p < 0):
            raise ValueError(f"probabilities must be finite and >= 0, got {p.tolist()}")
        if self._inv_prior is not None:
            p = p * self._inv_prior
        total = p.sum()
        p = p / total if total > 0 else np.full(k, 1.0 / k)
        eps = self.params.emission_floor
        return (1.0 - eps) * p + eps / k

    def update(self, probabilities: Sequence[float] | np.ndarray, time_s: float) -> np.ndarray:
        """One forward step; returns ``α_t`` (a copy)."""
        time_s = float(time_s)
        if self._last_time_s is not None and time_s < self._last_time_s:
            raise ValueError(
                f"decision times must not go back ({time_s} after {self._last_time_s})"
            )
        e = self.emission(probabilities)
        if self._belief is None:
            alpha = e / e.sum()  # uniform initial distribution
        else:
            steps = 1
            if self._last_time_s is not None:
                steps = max(1, int(round((time_s - self._last_time_s) * self.params.rate_hz)))
            a = self.transition if steps == 1 else np.linalg.matrix_power(self.transition, steps)
            alpha = (self._belief @ a) * e
            alpha /= alpha.sum()
        self._belief, self._last_time_s = alpha, time_s
        return alpha.copy()

    def decide(self, probabilities: Sequence[float] | np.ndarray, time_s: float) -> int:
        """The decided class after the window whose softmax is ``probabilities``."""
        alpha = self.update(probabilities, time_s)
        if self._current is None:
            self._current = int(np.argmax(alpha))
            return self._current
        threshold = self.params.switch_threshold
        if threshold <= 0:
            masked = np.where(self._allowed[self._current], alpha, -1.0)
            self._current = int(np.argmax(masked))
            return self._current
        best = int(np.argmax(alpha))
        if alpha[best] < threshold or best == self._current:
            return self._current
        if self._allowed[self._current, best]:
            self._current = best
        else:
            self._current = self._step_toward(best, alpha)
        return self._current

    def _step_toward(self, target: int, alpha: np.ndarray) -> int:
        """The most likely class that may follow the current decision and precede ``target``
        (the current decision when there is none: a grammar without a path)."""
        current = self._current
        assert current is not None
        between = [
            k
            for k in range(len(alpha))
            if k not in (current, target) and self._allowed[current, k] and self._allowed[k, target]
        ]
        return max(between, key=lambda k: alpha[k]) if between else current

    def __repr__(self) -> str:
        return f"ProbabilisticFilter({self.params!r})"
