"""Per-transition delays on hand-written 15 Hz decision streams."""

from __future__ import annotations

import math

import numpy as np
import pytest

from walkintent.data.schema import TRANSITIONS
from walkintent.replay import (
    DELAY_BUDGET_S,
    ground_truth_transitions,
    onset_transitions,
    transition_delays,
    within_budget,
)
from walkintent.replay.delays import detection_indices, false_switches, within_window

HZ = 15.0
# Ground truth: stop 0-14, walk 15-44, turn right 45-59, walk 60-89, stop 90-104.
# Transition times: walk 1.0 s, turn 3.0 s, walk after turn 4.0 s, stop 6.0 s.
GT_TIMES = {"walk": 1.0, "turn": 3.0, "walk_after_turn": 4.0, "stop": 6.0}


def stream(*runs: tuple[int, int]) -> np.ndarray:
    """Labels from ``(class, length)`` runs."""
    return np.concatenate([np.full(n, c, dtype=np.int64) for c, n in runs])


LABELS = stream((0, 15), (1, 30), (2, 15), (1, 30), (0, 15))
TIMES = np.arange(LABELS.size) / HZ


def gt() -> dict[str, tuple[float, int]]:
    return ground_truth_transitions(LABELS, TIMES)


def delays_of(decisions: np.ndarray) -> dict[str, float | None]:
    return transition_delays(decisions, TIMES, gt())


def assert_delays(got: dict[str, float | None], expected: dict[str, float | None]) -> None:
    assert list(got) == list(expected)
    for name, d in expected.items():
        assert got[name] == (None if d is None else pytest.approx(d, abs=1e-9)), name


def test_ground_truth_transitions_of_a_clean_circuit() -> None:
    found = gt()
    assert list(found) == list(TRANSITIONS)
    for name, (t, _) in found.items():
        assert t == pytest.approx(GT_TIMES[name])
    assert [c for _, c in found.values()] == [1, 2, 1, 0]


def test_exact_detection_has_zero_delays() -> None:
    assert_delays(delays_of(LABELS), dict.fromkeys(TRANSITIONS, 0.0))


def test_late_by_three_decisions_is_0_2_s() -> None:
    late = np.concatenate([LABELS[:1].repeat(3), LABELS[:-3]])
    assert_delays(delays_of(late), dict.fromkeys(TRANSITIONS, 3 / HZ))
    assert 3 / HZ == pytest.approx(0.2)


def test_early_stop_is_negative() -> None:
    early = stream((0, 15), (1, 30), (2, 15), (1, 25), (0, 20))  # stop from decision 85
    assert_delays(
        delays_of(early), {"walk": 0.0, "turn": 0.0, "walk_after_turn": 0.0, "stop": 85 / HZ - 6.0}
    )


def test_first_decision_counts_as_a_run_start() -> None:
    walking = stream((1, 45), (2, 15), (1, 30), (0, 15))  # "walk" from the first decision
    assert delays_of(walking)["walk"] == pytest.approx(-1.0)


def test_missed_turn_then_rule_for_walk_after_turn() -> None:
    # No turn decision; a wrong stop 52-62, then walk again from decision 63 (4.2 s).
    missed = stream((0, 15), (1, 37), (0, 11), (1, 27), (0, 15))
    # turn: no run of 2. walk_after_turn: lo = the GT turn (3.0 s, not detected), hi = the GT
    # stop (6.0 s): the walk run starting at 4.2 s is the first start inside -> 0.2 s.
    assert_delays(
        delays_of(missed), {"walk": 0.0, "turn": None, "walk_after_turn": 0.2, "stop": 0.0}
    )


def test_stale_walk_past_the_turn_is_not_a_detection() -> None:
    stale = stream((0, 15), (1, 75), (0, 15))  # the walk before the turn never stops
    assert_delays(
        delays_of(stale), {"walk": 0.0, "turn": None, "walk_after_turn": None, "stop": 0.0}
    )


def test_window_starts_at_the_previous_detection() -> None:
    # Turn detected on time; a wrong stop at 61-62 (4.07 s), walk detected at 63 (4.2 s).
    # The stop search starts after that detection, so the stray stop is not the stop's onset.
    decisions = stream((0, 15), (1, 30), (2, 16), (0, 2), (1, 27), (0, 15))
    assert_delays(
        delays_of(decisions), {"walk": 0.0, "turn": 0.0, "walk_after_turn": 0.2, "stop": 0.0}
    )


def test_ground_truth_with_one_frame_glitches_finds_the_four_transitions() -> None:
    labels = LABELS.copy()
    labels[30] = 0  # a stop glitch inside the walk before the turn
    labels[46] = 1  # a flicker just after the turn's start
    labels[70] = 3  # a turn-left glitch inside the walk after the turn
    labels[97] = 1  # a walk glitch inside the final stop
    found = ground_truth_transitions(labels, TIMES)
    assert list(found) == list(TRANSITIONS)
    for name, (t, _) in found.items():
        assert t == pytest.approx(GT_TIMES[name]), name
    assert [c for _, c in found.values()] == [1, 2, 1, 0]


def test_missing_phases_are_absent_not_invented() -> None:
    no_turn = stream((0, 15), (1, 60), (0, 15))
    assert list(ground_truth_transitions(no_turn, np.arange(90) / HZ)) == ["walk"]
    no_initial_stop = stream((1, 30), (3, 15), (1, 30), (0, 15))
    found = ground_truth_transitions(no_initial_stop, np.arange(90) / HZ)
    assert list(found) == ["turn", "walk_after_turn", "stop"]
    assert found["turn"][1] == 3
    # A transition absent from the ground truth is absent from the delays too.
    assert list(transition_delays(no_initial_stop, np.arange(90) / HZ, found)) == list(found)


def test_within_budget_counts_missing_as_failures() -> None:
    delays = {"walk": 0.2, "turn": None, "walk_after_turn": 0.7, "stop": -0.3}
    assert within_budget(delays) == pytest.approx(2 / 4)
    assert within_budget(delays, budget_s=1.0) == pytest.approx(3 / 4)
    assert within_budget({"walk": DELAY_BUDGET_S}) == 1.0  # the budget itself is within
    assert DELAY_BUDGET_S == 0.64
    assert math.isnan(within_budget({}))


def test_within_window_refuses_detections_earlier_than_the_budget() -> None:
    delays = {"walk": -0.7, "turn": -0.6, "walk_after_turn": DELAY_BUDGET_S, "stop": None}
    assert within_window(delays) == pytest.approx(2 / 4)  # -0.7 is out, -0.6 and +0.64 in
    assert within_budget(delays) == pytest.approx(3 / 4)  # any early one counts there
    assert within_window({"walk": -DELAY_BUDGET_S}) == 1.0  # the bound itself is within
    assert within_window({"walk": 0.65}) == 0.0
    assert within_window(delays, budget_s=1.0) == pytest.approx(3 / 4)
    assert math.isnan(within_window({}))
    # from decision streams: the stop 9 decisions early (-0.6 s) is within, 11 early is not
    for early, inside in ((9, True), (11, False)):
        decisions = stream((0, 15), (1, 30), (2, 15), (1, 30 - early), (0, 15 + early))
        delays = delays_of(decisions)
        assert delays["stop"] == pytest.approx(-early / HZ)
        assert within_window(delays) == (1.0 if inside else 3 / 4)
        assert within_budget(delays) == 1.0


def switches_of(decisions: np.ndarray) -> int:
    return false_switches(decisions, LABELS, TIMES, gt())


def test_false_switches_of_hand_made_streams() -> None:
    assert switches_of(LABELS) == 0
    # late by three decisions: every change happens where the labels already changed
    assert switches_of(np.concatenate([LABELS[:1].repeat(3), LABELS[:-3]])) == 0
    # an early stop (decision 85, labels still walk) is the stop's detection, not a false switch
    early = stream((0, 15), (1, 30), (2, 15), (1, 25), (0, 20))
    assert detection_indices(early, TIMES, gt())["stop"] == 85
    assert switches_of(early) == 0
    # an early turn too
    assert switches_of(stream((0, 15), (1, 28), (2, 17), (1, 30), (0, 15))) == 0
    # a flicker to turn left inside the first walk: one false switch; back to walk: none
    flicker = LABELS.copy()
    flicker[30:32] = 3
    assert switches_of(flicker) == 1
    # a second flicker, to turn right inside the walk after the turn: two
    flicker[70] = 2
    assert switches_of(flicker) == 2
    # a flicker to stop there instead is, by the delay rule, the stop's (early) detection:
    # not a false switch, but 1.33 s early, so outside the window
    flicker[70] = 0
    assert delays_of(flicker)["stop"] == pytest.approx(70 / HZ - 6.0)
    assert switches_of(flicker) == 1 and within_window(delays_of(flicker)) == 3 / 4
    flicker[70] = 2
    # the wrong turn direction first, then the right one: only the wrong one counts
    wrong_turn = stream((0, 15), (1, 30), (3, 3), (2, 12), (1, 30), (0, 15))
    assert switches_of(wrong_turn) == 1
    # a stray stop right after the turn (labels walk), then the walk detected 0.2 s late
    stray = stream((0, 15), (1, 30), (2, 16), (0, 2), (1, 27), (0, 15))
    assert switches_of(stray) == 1
    # the first decision is no change, even when it is wrong
    assert switches_of(stream((1, 45), (2, 15), (1, 30), (0, 15))) == 0
    # the transitions default to the ground truth of the targets
    assert false_switches(flicker, LABELS, TIMES) == 2
    with pytest.raises(ValueError, match="targets"):
        false_switches(LABELS, LABELS[:-1], TIMES)


def test_onset_transitions_from_camera_frames() -> None:
    onsets = {"walk": 30, "turn": 90, "walk_after_turn": 120, "stop": 180}
    found = onset_transitions(onsets, fps=30.0, turn_class=2)
    assert found == {
        "walk": (1.0, 1),
        "turn": (3.0, 2),
        "walk_after_turn": (4.0, 1),
        "stop": (6.0, 0),
    }
    assert onset_transitions(onsets, 30.0, ground_truth={"turn": (3.1, 3)})["turn"] == (3.0, 3)
    assert_delays(transition_delays(LABELS, TIMES, found), dict.fromkeys(TRANSITIONS, 0.0))
    with pytest.raises(ValueError, match="turn"):
        onset_transitions(onsets, 30.0)
