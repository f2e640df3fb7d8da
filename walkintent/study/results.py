"""What a study folder holds, read back from disk: the finished cells' figures.

A cell counts as finished when its run folder has ``metrics.json`` (written by ``fit``) and
``focus.json`` (written by ``evaluate_focus``); the tables and the best-cell choice use only
finished cells, so a study run in parts with ``--only`` adds up to one set of tables.

Beyond the paper, an approach-4 cell counts as finished with ``metrics.json`` alone (it computes
no Grad-CAM focus, :func:`finished_beyond`), and :func:`best_cell` never considers one.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from walkintent.run_folder import RunFolder
from walkintent.study.grid import APPROACHES, Cell
from walkintent.study.selection import Candidate, select_best

__all__ = ["CellResult", "best_cell", "finished_beyond", "finished_cells", "run_dir_of"]

RUNS = "runs"


def run_dir_of(out: Path, cell: Cell) -> Path:
    return out / RUNS / cell.name


@dataclass
class CellResult:
    cell: Cell
    run_dir: Path
    metrics: dict[str, Any]
    focus: dict[str, Any]

    @property
    def val_f1(self) -> float:
        return float(self.metrics["val"]["f1"])

    @property
    def focus_dice(self) -> float | None:
        value = self.focus.get("dice_mean")
        return None if value is None else float(value)


def _read_json(path: Path) -> dict[str, Any] | None:
    return json.loads(path.read_text(encoding="utf-8")) if path.is_file() else None


def finished_cells(out: Path, cells: Sequence[Cell]) -> list[CellResult]:
    """The finished cells among ``cells``, in their order."""
    results = []
    for cell in cells:
        run = RunFolder(run_dir_of(out, cell))
        focus = _read_json(run.focus_file)
        if run.state() == "finished" and focus is not None:
            results.append(CellResult(cell, run.path, run.metrics(), focus))
    return results


def finished_beyond(out: Path, cells: Sequence[Cell]) -> list[CellResult]:
    """The finished beyond-the-paper cells among ``cells`` (``focus`` empty: none is computed)."""
    results = []
    for cell in cells:
        run = RunFolder(run_dir_of(out, cell))
        if run.state() == "finished":
            results.append(CellResult(cell, run.path, run.metrics(), {}))
    return results


def best_cell(results: Sequence[CellResult]) -> CellResult | None:
    """The finished cell :func:`walkintent.study.selection.select_best` picks among the paper's
    approaches (an approach-4 cell's window-level figures over whole trials do not compare with
    the others' balanced sequences, so it never takes part)."""
    paper = [r for r in results if r.cell.approach in APPROACHES]
    candidates = [Candidate(r.cell.name, r.val_f1, r.focus_dice) for r in paper]
    chosen = select_best(candidates)
    return None if chosen is None else next(r for r in paper if r.cell.name == chosen.name)
