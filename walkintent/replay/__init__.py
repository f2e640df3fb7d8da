"""Whole-trial replays through the online decoder (``walkintent simulate-trials``): per-transition
delays against the ground truth. The synthetic recordings themselves come from
:mod:`walkintent.synthetic`."""

from walkintent.replay.delays import (
    DELAY_BUDGET_S,
    ground_truth_transitions,
    onset_transitions,
    transition_delays,
    within_budget,
)

__all__ = [
    "DELAY_BUDGET_S",
    "ground_truth_transitions",
    "onset_transitions",
    "transition_delays",
    "within_budget",
]
