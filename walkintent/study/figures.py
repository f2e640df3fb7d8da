"""The report stage's trial figures: trials A and B of the selected cell's simulation, their
delays and their Grad-CAM sequences, made from the finished simulation alone.

Nothing here trains or simulates: the trials are chosen among the simulation's ``trials.csv``
(:func:`walkintent.study.trials.choose_trials`), their decisions read from ``decisions.csv`` and
the Grad-CAMs computed with the selected run's best classifier on those windows
(:func:`walkintent.focus.sequences.trial_cam_figure`). A figure newer than the simulation's
``summary.json`` is kept, so rerunning a finished study redoes nothing; a figure that cannot
be made (no ``decisions.csv``, the recordings moved) becomes a note in the report, not an
error.
"""

from __future__ import annotations

import csv
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

from walkintent.errors import WalkIntentError
from walkintent.focus.sequences import trial_cam_figure
from walkintent.focus.spans import read_trial_decisions
from walkintent.study.results import CellResult
from walkintent.study.trials import ChosenTrial, TrialSpec, choose_trials

__all__ = ["FIGURES", "TrialFigures", "trial_figures"]

#: The study folder's subfolder of figures made by the report stage.
FIGURES = "figures"

Echo = Callable[[str], None]


@dataclass
class TrialFigures:
    """The trials shown, their Grad-CAM figures by label, and what the report should say."""

    chosen: list[ChosenTrial] = field(default_factory=list)
    cams: dict[str, Path] = field(default_factory=dict)
    notes: list[str] = field(default_factory=list)


def _rows(trials_csv: Path) -> list[dict[str, str]]:
    if not trials_csv.is_file():
        return []
    with trials_csv.open(newline="", encoding="utf-8") as handle:
        return list(csv.DictReader(handle))


def _current(png: Path, summary: Path) -> bool:
    return png.is_file() and summary.is_file() and png.stat().st_mtime >= summary.stat().st_mtime


def trial_figures(
    out: Path,
    best: CellResult | None,
    replay_dir: Path,
    specs: Sequence[TrialSpec],
    *,
    data_dir: str | Path | None = None,
    say: Echo = print,
    max_frames: int = 8,
) -> TrialFigures:
    """Choose the trials of ``specs`` in ``replay_dir`` and make (or keep) their Grad-CAM figures
    under ``<out>/figures/``; see the module doc."""
    found = TrialFigures()
    summary = replay_dir / "summary.json"
    if best is None or not summary.is_file():
        return found
    found.chosen = choose_trials(_rows(replay_dir / "trials.csv"), specs)
    found.notes = [c.note for c in found.chosen]
    for c in found.chosen:
        png = out / FIGURES / f"gradcam-trial-{c.spec.label}.png"
        if _current(png, summary):
            found.cams[c.spec.label] = png
            continue
        decisions = read_trial_decisions(replay_dir / "decisions.csv", c.trial_id)
        if decisions is None:
            found.notes.append(
                f"No Grad-CAM sequence for trial {c.spec.label}: the simulation's decisions.csv "
                f"has no decision of {c.trial_id}."
            )
            continue
        title = f"Trial {c.spec.label}: {c.trial_id} ({best.cell.name})"
        try:
            found.cams[c.spec.label] = trial_cam_figure(
                best.run_dir, decisions, png, title=title, data_dir=data_dir, max_frames=max_frames
            )
        except WalkIntentError as exc:  # ConfigError included: the data moved, another dataset
            found.notes.append(f"No Grad-CAM sequence for trial {c.spec.label}: {exc}")
            continue
        say(f"trial {c.spec.label} ({c.trial_id}): Grad-CAM sequences -> {png}")
    return found
