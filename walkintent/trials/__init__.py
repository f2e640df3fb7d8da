"""Whole-trial evaluation of the online decoder: per-transition delays against the ground truth."""

from walkintent.trials.delays import (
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
