"""What a study folder holds, read back from disk: the finished cells' figures.

A cell counts as finished when its run folder has ``metrics.json`` (written by ``fit``) and
``focus.json`` (written by ``evaluate_focus`` on validation); ``focus-test/focus.json`` (the same
on the test split, :data:`FOCUS_TEST`) is read when there (a cell finished before the study
computed it has none until the study runs again); the tables and the best-cell choice use only
finished cells, so a study run in parts with ``--only`` adds up to one set of tables.

Beyond the paper, an approach-4 cell counts as finished with ``metrics.json`` alone (it computes
no Grad-CAM focus, :func:`finished_beyond`), and :func:`best_cell` never considers one.
"""

from __future__ import annotations

import csv
import json
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from walkintent.run.folder import RunFolder
from walkintent.study.grid import APPROACHES, Cell
from walkintent.study.selection import Candidate, select_best

__all__ = [
    "FOCUS_TEST",
    "CellResult",
    "best_cell",
    "finished_beyond",
    "finished_cells",
    "logged_at_best",
    "run_dir_of",
]

RUNS = "runs"

#: The folder of a cell's run that holds its test-split focus (``focus.json``, ``focus.png``).
FOCUS_TEST = "focus-test"


def run_dir_of(out: Path, cell: Cell) -> Path:
    return out / RUNS / cell.name


@dataclass
class CellResult:
    cell: Cell
    run_dir: Path
    metrics: dict[str, Any]
    focus: dict[str, Any]
    #: The same focus figures on the test split ({} when not computed).
    focus_test: dict[str, Any] = field(default_factory=dict)

    @property
    def val_f1(self) -> float:
        return float(self.metrics["val"]["f1"])

    @property
    def focus_dice(self) -> float | None:
        value = self.focus.get("dice_mean")
        return None if value is None else float(value)


def _read_json(path: Path) -> dict[str, Any] | None:
    return json.loads(path.read_text(encoding="utf-8")) if path.is_file() else None


def logged_at_best(log_csv: Path, column: str, monitor: str, mode: str) -> float | None:
    """``column`` of the training log's epoch whose ``monitor`` was best (``mode`` min/max; the
    first such epoch, as ``ModelCheckpoint`` keeps it): the best checkpoint's validation loss of
    a run whose ``metrics.json`` has none. None without the log or the columns."""
    if not log_csv.is_file():
        return None
    with log_csv.open(newline="", encoding="utf-8") as handle:
        rows = [r for r in csv.DictReader(handle) if r.get(monitor) and r.get(column)]
    if not rows:
        return None
    sign = 1.0 if mode == "min" else -1.0
    best = min(rows, key=lambda r: sign * float(r[monitor]))  # min() keeps the first of ties
    return float(best[column])


def _with_logged_losses(run: RunFolder, metrics: dict[str, Any]) -> dict[str, Any]:
    """``metrics`` with ``val.loss`` (and the segmentation stage's) from the training logs
    where ``metrics.json`` has none (runs written before ``fit`` recorded it)."""
    val = metrics.get("val")
    if isinstance(val, dict) and "loss" not in val:
        loss = logged_at_best(run.path / "logs" / "metrics.csv", "val/loss", "val/f1", "max")
        if loss is not None:
            val["loss"] = loss
    seg_val = (metrics.get("segmentation") or {}).get("val")
    if isinstance(seg_val, dict) and "loss" not in seg_val:
        log = run.stage().path / "logs" / "metrics.csv"
        loss = logged_at_best(log, "val/loss", "val/loss", "min")
        if loss is not None:
            seg_val["loss"] = loss
    return metrics


def finished_cells(out: Path, cells: Sequence[Cell]) -> list[CellResult]:
    """The finished cells among ``cells``, in their order."""
    results = []
    for cell in cells:
        run = RunFolder(run_dir_of(out, cell))
        focus = _read_json(run.focus_file)
        if run.state() == "finished" and focus is not None:
            focus_test = _read_json(run.path / FOCUS_TEST / "focus.json") or {}
            metrics = _with_logged_losses(run, run.metrics())
            results.append(CellResult(cell, run.path, metrics, focus, focus_test))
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
