"""What a split of a dataset contains, computed from the labels alone (no frame is read).

It calls the same planning functions as the frame cache, so its counts are exactly the lengths
and class counts of the datasets the DataModule builds.
"""

from __future__ import annotations

from typing import Any

from walkintent.data.cache import PrepParams
from walkintent.data.format import Recordings, TrialRecording
from walkintent.data.schema import CLASSES
from walkintent.data.sequences import (
    TrialPlan,
    participant_positions,
    plan_trial,
    windows_per_sequence,
)
from walkintent.data.splits import PAPER_SPLIT, SPLIT_NAMES, Split


def trial_positions(recordings: Recordings) -> dict[str, int]:
    """trial_id → 0-based position among its participant's trials (the alternation index)."""
    return participant_positions([(t.meta.trial_id, t.meta.participant) for t in recordings.trials])


def split_trials(recordings: Recordings, split: Split) -> dict[str, list[TrialRecording]]:
    """The trials of each split, in trial_id order (checks the split's ids exist)."""
    split.check(recordings.participant_ids())
    return {part: recordings.trials_of(split.ids(part)) for part in SPLIT_NAMES}


def plan_recordings(
    recordings: Recordings, trials: list[TrialRecording], params: PrepParams
) -> list[TrialPlan]:
    positions = trial_positions(recordings)
    return [
        plan_trial(
            t.joy,
            t.vel,
            t.fps,
            positions[t.meta.trial_id],
            target_fps=params.target_fps,
            seq_len=params.seq_len,
        )
        for t in trials
    ]


def summarize(
    recordings: Recordings, split: Split | None = None, params: PrepParams | None = None
) -> dict[str, Any]:
    """Windows per class and split, trials per split and the number of skipped sequences."""
    split = split or PAPER_SPLIT
    params = params or PrepParams()
    per_seq = windows_per_sequence(params.seq_len, params.window)
    parts = split_trials(recordings, split)
    classification: dict[str, dict[str, int]] = {}
    skipped = 0
    for part in SPLIT_NAMES:
        counts = dict.fromkeys(CLASSES, 0)
        for plan in plan_recordings(recordings, parts[part], params):
            skipped += len(plan.skipped)
            for seq in plan.sequences:
                counts[CLASSES[seq.label]] += per_seq
        counts["total"] = sum(counts.values())
        classification[part] = counts
    return {
        "classification": classification,
        "trials": {part: len(parts[part]) for part in SPLIT_NAMES},
        "skipped_sequences": skipped,
    }
