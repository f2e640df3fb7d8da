"""Per-transition delays of the post-processed online decisions against the ground truth.

A circuit has four transitions, in order (:data:`walkintent.data.schema.TRANSITIONS`): ``walk``
(stop → walk), ``turn`` (walk → turn right 2 / turn left 3), ``walk_after_turn`` (turn → walk)
and ``stop`` (walk → stop). A transitions dict maps each name found to ``(time_s, new_class)``.

**Ground truth from labels** (:func:`ground_truth_transitions`). Real labels have short
glitches, so each circuit phase is anchored on its *longest* run, in circuit order: the turn is
the longest turn-class run; the walk before it, the longest walk run before the turn; the initial
stop, the longest stop run before that walk; the walk after, the longest walk run after the turn;
the final stop, the longest stop run after that walk. Between two consecutive anchors the
transition is placed at the decision that splits the labels in between with the fewest
disagreements (labels before the split that are not the old class, plus labels from it on that
are not the new one; earliest on ties), so a glitch inside a phase moves no transition. A
transition with a missing anchor is absent (never invented); without any turn label only
``walk`` is placed. (:func:`walkintent.data.sequences.circuit_phases` takes the *nearest* walks
to the turn, which a glitch inside a walk would cut short, so only ``label_runs`` is reused.)

**Delay rule** (:func:`transition_delays`). Take the ground-truth transitions present, in circuit
order; transition ``k`` goes to class ``c`` at ground-truth time ``t_k``. Its detection is the
first *start of a run* of ``c`` in the decisions (a decision equal to ``c`` whose previous
decision differs, or the stream's very first decision) with start time strictly inside
``(lo_k, hi_k)``, where ``lo_k`` is the detection time of transition ``k - 1`` if it was
detected, else its ground-truth time (the trial start, inclusive, for the first transition), and
``hi_k`` is the ground-truth time of transition ``k + 1`` (the trial end, inclusive, for the
last). ``delay = start time - t_k`` seconds (negative: early). No such run: the delay is
``None`` (a missed transition, reported, not dropped). So a walk that started before the turn and
simply continues past the turn's end is not a detection of the walk after the turn.

The budget (:data:`DELAY_BUDGET_S`, 0.64 s) is the paper's mean duration of one healthy step at
1 m/s. :func:`within_budget` counts every detection no later than the budget, however early;
:func:`within_window` only those inside ``[-budget, +budget]`` (a decision 2 s before the real
change is a guess, not an early detection).

**False switches** (:func:`false_switches`): the accepted changes that are neither correct nor a
detection. See its docstring for the exact rule.

**Over many trials** (:func:`delay_summary`): per transition type the median and mean delay,
detected and missed counts and the shares within the budget and the window; the report and the
scoring of every rule share it.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from walkintent.data.schema import STOP, TRANSITIONS, TURN_LEFT, TURN_RIGHT, WALK
from walkintent.data.sequences import Run, label_runs

__all__ = [
    "DELAY_BUDGET_S",
    "delay_summary",
    "detection_indices",
    "false_switches",
    "ground_truth_transitions",
    "onset_transitions",
    "transition_delays",
    "within_budget",
    "within_window",
]

#: The paper's delay budget: the mean duration of one healthy step at 1 m/s, seconds.
DELAY_BUDGET_S = 0.64

#: ``name -> (time_s, new_class)`` of the transitions found.
Transitions = dict[str, tuple[float, int]]

#: Class of the phase each transition enters (the turn's is the trial's direction).
_ENTERS = {"walk": WALK, "walk_after_turn": WALK, "stop": STOP}


def _as_arrays(
    labels: Sequence[int] | np.ndarray, times_s: Sequence[float] | np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """1-D int64 labels and float64 times of equal length, times in order."""
    labels = np.asarray(labels, dtype=np.int64).reshape(-1)
    times = np.asarray(times_s, dtype=np.float64).reshape(-1)
    if labels.shape != times.shape:
        raise ValueError(f"{labels.size} labels but {times.size} times")
    if np.any(np.diff(times) < 0):
        raise ValueError("decision times must not go back")
    return labels, times


def _longest(runs: list[Run], classes: tuple[int, ...], lo: int, hi: int) -> int | None:
    """Index of the longest run of ``classes`` among ``runs[lo:hi]`` (earliest on ties)."""
    found = [i for i in range(lo, hi) if runs[i].label in classes]
    return max(found, key=lambda i: (runs[i].length, -i), default=None)


def _circuit_anchors(runs: list[Run]) -> list[Run | None]:
    """The longest run of each phase, in order: stop, walk, turn, walk, stop (None: missing)."""
    turn = _longest(runs, (TURN_RIGHT, TURN_LEFT), 0, len(runs))
    if turn is None:
        walk = _longest(runs, (WALK,), 0, len(runs))
        stop = None if walk is None else _longest(runs, (STOP,), 0, walk)
        indices = [stop, walk, None, None, None]
    else:
        before = _longest(runs, (WALK,), 0, turn)
        after = _longest(runs, (WALK,), turn + 1, len(runs))
        indices = [
            None if before is None else _longest(runs, (STOP,), 0, before),
            before,
            turn,
            after,
            None if after is None else _longest(runs, (STOP,), after + 1, len(runs)),
        ]
    return [None if i is None else runs[i] for i in indices]


def _split(labels: np.ndarray, old: Run, new: Run) -> int:
    """Index in ``[old.end, new.start]`` where old turns into new with the fewest disagreements."""
    gap = labels[old.end : new.start]
    not_old_before = np.concatenate([[0], np.cumsum(gap != old.label)])
    not_new_after = np.concatenate([np.cumsum((gap != new.label)[::-1])[::-1], [0]])
    return old.end + int(np.argmin(not_old_before + not_new_after))


def ground_truth_transitions(
    labels: Sequence[int] | np.ndarray, times_s: Sequence[float] | np.ndarray
) -> Transitions:
    """The circuit's transitions in a per-decision label sequence (see the module docstring)."""
    labels, times = _as_arrays(labels, times_s)
    anchors = _circuit_anchors(label_runs(labels))
    out: Transitions = {}
    for name, old, new in zip(TRANSITIONS, anchors[:-1], anchors[1:], strict=True):
        if old is not None and new is not None:
            out[name] = (float(times[_split(labels, old, new)]), new.label)
    return out


def onset_transitions(
    true_onsets: Mapping[str, int],
    fps: float,
    *,
    turn_class: int | None = None,
    ground_truth: Mapping[str, tuple[float, int]] | None = None,
) -> Transitions:
    """A synthetic trial's ``TrialMeta.true_onsets`` (camera frames) as a transitions dict.

    ``time_s = frame / fps`` (the decisions' clock, ``camera_frames / fps``). The turn's class is
    ``turn_class`` (e.g. ``meta.circuit.turn_class``) or else that of ``ground_truth["turn"]``.
    """
    if fps <= 0:
        raise ValueError(f"fps must be positive, got {fps}")
    if turn_class is None and ground_truth is not None and "turn" in ground_truth:
        turn_class = ground_truth["turn"][1]
    enters = dict(_ENTERS)
    if "turn" in true_onsets:
        if turn_class not in (TURN_RIGHT, TURN_LEFT):
            raise ValueError("unknown turn class: pass turn_class (2 or 3) or ground_truth")
        enters["turn"] = int(turn_class)
    return {
        name: (true_onsets[name] / fps, enters[name]) for name in TRANSITIONS if name in true_onsets
    }


def _run_starts(decisions: np.ndarray) -> np.ndarray:
    """Indices where a run begins: the first decision and every change."""
    if decisions.size == 0:
        return np.zeros(0, dtype=np.int64)
    return np.concatenate([[0], np.flatnonzero(decisions[1:] != decisions[:-1]) + 1])


def _first_start(
    decisions: np.ndarray, times: np.ndarray, cls: int, lo: float, hi: float
) -> int | None:
    """Index of the first run start of ``cls`` with time strictly inside ``(lo, hi)``, or None."""
    starts = _run_starts(decisions)
    starts = starts[decisions[starts] == cls]
    t = times[starts]
    inside = starts[(t > lo) & (t < hi)]
    return int(inside[0]) if inside.size else None


def detection_indices(
    decisions: Sequence[int] | np.ndarray,
    times_s: Sequence[float] | np.ndarray,
    transitions: Mapping[str, tuple[float, int]],
) -> dict[str, int | None]:
    """Index of the decision (a run start) that detects each ground-truth transition present,
    in circuit order, by the delay rule of the module doc; None when missed."""
    decisions, times = _as_arrays(decisions, times_s)
    names = [n for n in TRANSITIONS if n in transitions]
    found: dict[str, int | None] = {}
    lo = -np.inf  # the trial start, inclusive
    for k, name in enumerate(names):
        t_k, cls = transitions[name]
        hi = transitions[names[k + 1]][0] if k + 1 < len(names) else np.inf
        index = _first_start(decisions, times, int(cls), lo, hi)
        found[name] = index
        lo = float(t_k) if index is None else float(times[index])
    return found


def transition_delays(
    decisions: Sequence[int] | np.ndarray,
    times_s: Sequence[float] | np.ndarray,
    transitions: Mapping[str, tuple[float, int]],
) -> dict[str, float | None]:
    """Delay (s) of each ground-truth transition present, in circuit order; None when missed.

    ``decisions`` are the post-processed online decisions and ``times_s`` their times.
    """
    decisions, times = _as_arrays(decisions, times_s)
    found = detection_indices(decisions, times, transitions)
    return {
        name: None if i is None else float(times[i]) - float(transitions[name][0])
        for name, i in found.items()
    }


def false_switches(
    decisions: Sequence[int] | np.ndarray,
    target: Sequence[int] | np.ndarray,
    times_s: Sequence[float] | np.ndarray,
    transitions: Mapping[str, tuple[float, int]] | None = None,
) -> int:
    """How many accepted changes of one trial went wrong: the false switches.

    A decision ``i >= 1`` with ``decisions[i] != decisions[i - 1]`` (a run start after the
    first decision) is a false switch when both

    * ``decisions[i] != target[i]``: the new class is not the ground truth at that decision, and
    * ``i`` is not the detection of a ground-truth transition (:func:`detection_indices` with
      ``transitions``, default :func:`ground_truth_transitions` of ``target``), so an early
      detection (before the labels change) is not counted.

    So a flicker to a wrong class is one false switch and the change back to the correct class
    is none; a late detection is none (the labels already changed). The first decision is not a
    change. Why: IA/IP reward the right class on average, but every wrong change is a command
    the walker would act on.
    """
    decisions, times = _as_arrays(decisions, times_s)
    target = np.asarray(target, dtype=np.int64).reshape(-1)
    if target.shape != decisions.shape:
        raise ValueError(f"{decisions.size} decisions but {target.size} targets")
    if transitions is None:
        transitions = ground_truth_transitions(target, times)
    detections = {i for i in detection_indices(decisions, times, transitions).values()}
    changes = _run_starts(decisions)[1:]
    return sum(1 for i in changes.tolist() if decisions[i] != target[i] and i not in detections)


def within_budget(delays: Mapping[str, float | None], budget_s: float = DELAY_BUDGET_S) -> float:
    """Share of the transitions detected with ``delay <= budget_s`` (early ones count; missed
    ones do not); NaN when there is no transition."""
    if not delays:
        return float("nan")
    ok = sum(1 for d in delays.values() if d is not None and d <= budget_s)
    return ok / len(delays)


def within_window(delays: Mapping[str, float | None], budget_s: float = DELAY_BUDGET_S) -> float:
    """Share of the transitions detected with ``-budget_s <= delay <= budget_s`` (a detection
    earlier than the budget is not within; missed ones are not); NaN when there is none.

    The bounds have a 1e-9 s tolerance, so a delay of exactly ±``budget_s`` computed from
    float times counts."""
    if not delays:
        return float("nan")
    ok = sum(1 for d in delays.values() if d is not None and abs(d) <= budget_s + 1e-9)
    return ok / len(delays)


def delay_summary(
    delays: Sequence[dict[str, float | None]], budget_s: float = DELAY_BUDGET_S
) -> dict[str, Any]:
    """Per transition: median/mean delay of the detected, detected/missed counts, the share
    within the budget (delay <= budget) and within the window (|delay| <= budget); plus both
    shares over all transitions and ``missed`` (missed ones count as not within)."""
    out: dict[str, Any] = {}
    total = within = in_window = missed = 0
    for name in TRANSITIONS:
        present = [d[name] for d in delays if name in d]
        found = np.array([v for v in present if v is not None], dtype=np.float64)
        ok = int((found <= budget_s + 1e-9).sum())
        window = int((np.abs(found) <= budget_s + 1e-9).sum())
        total += len(present)
        within += ok
        in_window += window
        missed += len(present) - int(found.size)
        out[name] = {
            "median_s": float(np.median(found)) if found.size else None,
            "mean_s": float(found.mean()) if found.size else None,
            "detected": int(found.size),
            "missed": len(present) - int(found.size),
            "within_budget": ok / len(present) if present else None,
            "within_window": window / len(present) if present else None,
        }
    return {
        "transitions": out,
        "within_budget": within / total if total else None,
        "within_window": in_window / total if total else None,
        "missed": missed,
    }
