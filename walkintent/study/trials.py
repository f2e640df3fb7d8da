"""The representative trials of a study's simulation: the paper's trials A and B, found by name.

The paper shows two trials: "trial A) participant 11 performs a TL at 0.5m/s (lowest gait
speed); trial B) participant 15 performs a TR at 1m/s (fastest gait speed)". A
:class:`TrialSpec` says that much (label, participant, turn, speed; ``walkintent study
--trial A=11,left,0.5``), and :func:`choose_trials` finds it among the simulated trials
(``trials.csv``). Several matches (the circuit's radius and the light are not named): the first
by trial id, said in the note. No match (another dataset: a user's recordings, the synthetic
data): the nearest trial, preferring the same participant, then the same turn, then the
closest speed, and a note that says what differs, so the report shows a trial and says why its
figures do not compare with the paper's, rather than failing.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

from walkintent.errors import ConfigError
from walkintent.study.paper import load_paper_results

__all__ = ["ChosenTrial", "TrialSpec", "choose_trials", "paper_trials", "parse_trial_spec"]

TURNS = ("left", "right")


@dataclass(frozen=True)
class TrialSpec:
    """Which trial a label stands for: participant, turn direction and speed (m/s)."""

    label: str
    participant: int
    turn: str
    speed_mps: float

    def describe(self) -> str:
        return f"participant {self.participant}, turn {self.turn} at {self.speed_mps:g} m/s"


@dataclass(frozen=True)
class ChosenTrial:
    """The simulated trial shown for ``spec``: its ``trials.csv`` row, whether it is exactly the
    specified one, and what the report should say about it."""

    spec: TrialSpec
    row: dict[str, str]
    exact: bool
    note: str

    @property
    def trial_id(self) -> str:
        return self.row["trial_id"]


def paper_trials() -> tuple[TrialSpec, ...]:
    """The paper's trials A and B (from the shipped ``paper_results.yaml``)."""
    trials = load_paper_results().trials.values()
    return tuple(TrialSpec(t.label, t.participant, t.turn, t.speed_mps) for t in trials)


def parse_trial_spec(text: str) -> TrialSpec:
    """``A=11,left,0.5`` -> ``TrialSpec("A", 11, "left", 0.5)``."""
    label, sep, rest = text.partition("=")
    parts = [p.strip() for p in rest.split(",")]
    if not sep or not label.strip() or len(parts) != 3:
        raise ConfigError(
            f"--trial {text!r}: expected LABEL=PARTICIPANT,TURN,SPEED (e.g. A=11,left,0.5)"
        )
    try:
        participant, speed = int(parts[0]), float(parts[2])
    except ValueError:
        raise ConfigError(
            f"--trial {text!r}: the participant must be an integer and the speed a number"
        ) from None
    if parts[1] not in TURNS:
        raise ConfigError(f"--trial {text!r}: the turn must be left or right, not {parts[1]!r}")
    return TrialSpec(label.strip(), participant, parts[1], speed)


def _turn(row: dict[str, str]) -> str:
    return row.get("circuit", "").split("-", 1)[0]


def _speed(row: dict[str, str]) -> float:
    try:
        return float(row.get("speed_mps") or "nan")
    except ValueError:
        return float("nan")


def _participant(row: dict[str, str]) -> int | None:
    value = row.get("participant", "")
    return int(value) if value.strip().lstrip("-").isdigit() else None


def _matches(spec: TrialSpec, row: dict[str, str]) -> tuple[bool, bool, bool]:
    return (
        _participant(row) == spec.participant,
        _turn(row) == spec.turn,
        abs(_speed(row) - spec.speed_mps) < 1e-6,
    )


def _rank(spec: TrialSpec, row: dict[str, str]) -> tuple[bool, bool, float, str]:
    same_person, same_turn, _ = _matches(spec, row)
    gap = abs(_speed(row) - spec.speed_mps)
    return (not same_person, not same_turn, gap if gap == gap else float("inf"), row["trial_id"])


def _describe(row: dict[str, str]) -> str:
    return f"participant {row.get('participant', '?')}, turn {_turn(row) or '?'} at " \
           f"{row.get('speed_mps', '?')} m/s"  # fmt: skip


def choose_trials(rows: Sequence[dict[str, str]], specs: Sequence[TrialSpec]) -> list[ChosenTrial]:
    """The trial shown for each spec, in order (none when there is no row at all; a fallback
    takes a trial no earlier spec took while there is one)."""
    chosen: list[ChosenTrial] = []
    taken: set[str] = set()
    for spec in specs:
        exact = sorted((r for r in rows if all(_matches(spec, r))), key=lambda r: r["trial_id"])
        if exact:
            row = exact[0]
            note = f"Trial {spec.label}: {row['trial_id']}, {spec.describe()} (as the paper's)"
            if len(exact) > 1:
                others = ", ".join(r["trial_id"] for r in exact[1:])
                note += f"; {len(exact)} trials match, the first by id is shown (also: {others})"
            chosen.append(ChosenTrial(spec, row, True, note + "."))
            taken.add(row["trial_id"])
            continue
        pool = [r for r in rows if r["trial_id"] not in taken] or list(rows)
        if not pool:
            continue
        row = min(pool, key=lambda r: _rank(spec, r))
        note = (
            f"Trial {spec.label}: the simulated trials have no {spec.describe()}; shown instead "
            f"is the nearest, {row['trial_id']} ({_describe(row)}), whose figures do not "
            "compare with the paper's."
        )
        chosen.append(ChosenTrial(spec, row, False, note))
        taken.add(row["trial_id"])
    return chosen
