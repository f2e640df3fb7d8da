"""Which classes a split's sequences cover, and why a class has none.

A split without a class trains (or tests) a model that never sees it: with 5 % dropped frames
and no bridging, every straight-walk sequence of a dataset can fall to the gaps, and a
4-class network would silently learn 3 classes.  So a split in which a class has no sequence
is an error naming the class, the trials that could have given one and why they did not
(phase missing, segment too short, lost to gaps); ``data.allow_missing_classes`` allows it.

The counts of sequences each class lost to gaps (``data summary``, ``data check``) come from
the same :class:`~walkintent.data.sequences.SkippedSequence` records.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

from walkintent.data.format import TrialRecording
from walkintent.data.schema import CLASSES
from walkintent.data.sequences import SkippedSequence
from walkintent.errors import ConfigError

#: Trials named in a missing-class error (the rest are counted).
MAX_NAMED_TRIALS = 4

_CAUSE_TEXT = {
    "missing": "has no {phase} phase",
    "short": "{phase} segment too short ({length} of {seq_len} frames)",
    "gaps": (
        "{phase} lost to gaps (longest gap-free stretch {length} of {seq_len} frames in a "
        "{segment}-tick segment)"
    ),
}


@dataclass(frozen=True)
class TrialSequences:
    """What one trial of a split gave: the classes of its sequences and its skipped phases."""

    trial_id: str
    turn_class: int
    labels: tuple[int, ...]
    skipped: tuple[SkippedSequence, ...]

    @classmethod
    def of(cls, trial: TrialRecording, labels: Sequence[int], skipped: Sequence[SkippedSequence]):
        return cls(
            trial.meta.trial_id,
            trial.meta.circuit.turn_class,
            tuple(int(v) for v in labels),
            tuple(skipped),
        )


def lost_to_gaps(trials: Sequence[TrialSequences]) -> dict[str, int]:
    """Per class, the candidate sequences that gaps too long to bridge took away."""
    counts = dict.fromkeys(CLASSES, 0)
    for t in trials:
        for s in t.skipped:
            if s.cause == "gaps":
                counts[CLASSES[s.label(t.turn_class)]] += 1
    return counts


def missing_classes(trials: Sequence[TrialSequences]) -> list[int]:
    """Class indices with no sequence in these trials, in class order."""
    present = {label for t in trials for label in t.labels}
    return [c for c in range(len(CLASSES)) if c not in present]


def missing_class_message(
    part: str, participants: Sequence[int], trials: Sequence[TrialSequences], seq_len: int
) -> str | None:
    """One line naming each class the split lacks, the trials and the causes; None when every
    class has a sequence."""
    missing = missing_classes(trials)
    if not missing:
        return None
    ids = ", ".join(map(str, participants)) or "none"
    pieces = []
    gaps = False
    for c in missing:
        reasons = [
            f"{t.trial_id} "
            + _CAUSE_TEXT[s.cause].format(
                phase=s.phase, length=s.length, seq_len=seq_len, segment=s.segment
            )
            for t in trials
            for s in t.skipped
            if s.label(t.turn_class) == c
        ]
        gaps = gaps or any(
            s.cause == "gaps" for t in trials for s in t.skipped if s.label(t.turn_class) == c
        )
        if not reasons:
            why = "no trial of the split contributes this phase"
        else:
            more = len(reasons) - MAX_NAMED_TRIALS
            why = "; ".join(reasons[:MAX_NAMED_TRIALS]) + (f"; and {more} more" if more > 0 else "")
        pieces.append(f"no {CLASSES[c]} sequence ({why})")
    bridge = "bridge longer gaps with --set data.bridge_ticks=N, or " if gaps else ""
    return (
        f"the {part} split (participants {ids}) has {', '.join(pieces)}; {bridge}allow it "
        "with --set data.allow_missing_classes=true"
    )


def check_classes(
    part: str,
    participants: Sequence[int],
    trials: Sequence[TrialSequences],
    seq_len: int,
    allow: bool,
) -> str | None:
    """Raise ConfigError when the split lacks a class (unless ``allow``); returns the message
    (for a warning) when it lacks one and ``allow`` is set."""
    message = missing_class_message(part, participants, trials, seq_len)
    if message is not None and not allow:
        raise ConfigError(message)
    return message
