"""``run_study``: train the paper's grid, evaluate focus, simulate the best cell, write the tables.

Everything lands in one folder (default ``runs/study-<preset>``)::

    <out>/
      study.json         preset, dataset, overrides, finished cells, the selected cell (a record
                         of the last invocation; the cells' own folders are the state)
      runs/<cell>/       one ``walkintent fit`` run per cell, plus focus.json / focus.png
      simulation/        ``walkintent simulate-trials`` of the selected cell
      tables/*.md|csv    the paper's tables (walkintent.study.tables)
      report.md          how it was produced, the tables, links to every figure

Rerunning is cheap: a finished cell (``metrics.json`` and ``focus.json``) is skipped, an
interrupted one resumed from its last checkpoint (see :mod:`walkintent.study.runs`), and the
simulation is redone only when the selected cell changed or was retrained.
"""

from __future__ import annotations

import json
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import lightning as L

from walkintent import atomic
from walkintent.errors import ConfigError
from walkintent.focus import evaluate_focus
from walkintent.replay.run import run_simulation
from walkintent.run_folder import RunFolder
from walkintent.study.grid import Cell, cell_config, override_scope, select_cells, study_grid
from walkintent.study.markdown import Table
from walkintent.study.report import environment, write_report
from walkintent.study.results import CellResult, best_cell, finished_cells, run_dir_of
from walkintent.study.runs import check_same_config, ensure_run
from walkintent.study.selection import F1_TIE
from walkintent.study.tables import write_study_tables

__all__ = ["StudyResult", "default_study_dir", "run_study"]

Echo = Callable[[str], None]

#: The progress line of a cell that is not skipped, by the state its folder was found in.
STARTING = {
    "new": "started",
    "interrupted": "resuming an interrupted run",
    "finished": "trained already; evaluating its focus",
    "failed": "resuming a run that failed",
    "running": "another process is training it",
}
STARTED_AGAIN = "started again (it stopped before its first checkpoint)"


@dataclass
class StudyResult:
    out: Path
    results: list[CellResult]
    best: CellResult | None
    simulation: dict[str, Any] | None
    tables: dict[str, tuple[Path, Path, Table]]
    report: Path


def default_study_dir(preset: str) -> Path:
    return Path("runs") / f"study-{preset}"


def _newer(path: Path, than: Path) -> bool:
    return path.is_file() and than.is_file() and path.stat().st_mtime >= than.stat().st_mtime


def _check_study_folder(out: Path, preset: str, data: str) -> None:
    """A study folder belongs to one preset and one dataset: refuse to mix them."""
    record = out / "study.json"
    if not record.is_file():
        return
    previous = json.loads(record.read_text(encoding="utf-8"))
    for key, now in (("preset", preset), ("data", data)):
        if previous.get(key) not in (None, now):
            raise ConfigError(
                f"{out} holds a study with {key} {previous[key]!r}, not {now!r}; use another --out"
            )


def _f1(metrics: dict[str, Any]) -> str:
    return f"val F1 {100 * float(metrics['val']['f1']):.2f} %"


def _run_cell(
    cell: Cell,
    config: dict[str, Any],
    run_dir: Path,
    *,
    data_dir: str | Path | None,
    focus_max_images: int | None,
    progress: bool,
    callbacks: Sequence[L.Callback],
    say: Echo,
) -> None:
    """Train (or resume, or skip) one cell, then evaluate its focus when that is not current."""
    run = RunFolder(run_dir)
    state = run.state()
    focus_file = run.focus_file
    if state == "finished" and _newer(focus_file, run.metrics_file):
        check_same_config(run_dir, config)
        dice = 100 * json.loads(focus_file.read_text(encoding="utf-8"))["dice_mean"]
        say(f"skipped (finished: {_f1(run.metrics())}, focus Dice {dice:.2f} %)")
        return
    stopped_early = state in ("failed", "interrupted") and not run.checkpoints()
    say(STARTED_AGAIN if stopped_early else STARTING[state])
    outcome = ensure_run(config, run_dir, data_dir=data_dir, progress=progress, callbacks=callbacks)
    focus = evaluate_focus(run_dir, split="val", data_dir=data_dir, max_images=focus_max_images)
    dice = 100 * focus["dice_mean"]
    minutes = float(outcome.metrics.get("train_time_s", 0.0)) / 60
    say(f"finished: {_f1(outcome.metrics)}, focus Dice {dice:.2f} %, training {minutes:.1f} min")


def _simulate(
    best: CellResult, sim_dir: Path, *, data_dir: str | Path | None, run: bool, say: Echo
) -> dict[str, Any] | None:
    """The selected cell's simulation summary: reused when it is of that very run, else (when
    ``run``) simulated afresh."""
    summary_file = sim_dir / "summary.json"
    if summary_file.is_file():
        summary = json.loads(summary_file.read_text(encoding="utf-8"))
        same_run = Path(summary.get("source", "")).resolve() == best.run_dir.resolve()
        if same_run and _newer(summary_file, RunFolder(best.run_dir).metrics_file):
            say(f"simulation of {best.cell.name}: skipped (done)")
            return summary
    if not run:
        return None
    say(f"simulation of {best.cell.name}: started (every test trial, decision by decision)")
    summary = run_simulation(best.run_dir.resolve(), data_dir=data_dir, out=sim_dir, force=True)
    say(f"simulation of {best.cell.name}: finished (IA {100 * summary['ia']:.2f} %)")
    return summary


def _provenance(
    preset: str, data: str, overrides: Sequence[str], config: dict[str, Any], data_dir: Any
) -> dict[str, Any]:
    from walkintent.recipe import resolve_data

    _, split = resolve_data(config, data_dir)
    return {
        "preset": preset,
        "data": data,
        "overrides": list(overrides),
        "seed": config.get("seed"),
        "split": {k: list(split.ids(k)) for k in ("train", "val", "test")},
        "environment": environment(),
    }


def run_study(
    *,
    data_dir: str | Path | None = None,
    preset: str | None = None,
    out: str | Path | None = None,
    overrides: Sequence[str] = (),
    only: Sequence[str] | None = None,
    simulate: bool = True,
    focus_max_images: int | None = None,
    progress: bool = True,
    echo: Echo = print,
    callbacks: Sequence[L.Callback] = (),
) -> StudyResult:
    """Run the cells of the grid that ``only`` selects (all by default), then the selection,
    the simulation, the tables and the report over every finished cell (see the module doc).

    ``callbacks`` are given to every ``fit`` (e.g. custom logging).
    """
    from walkintent.data.api import load_recordings
    from walkintent.experiment import default_preset

    preset = preset or default_preset()
    grid = study_grid(preset)
    chosen = select_cells(grid, only)
    overrides = list(overrides)
    scope = override_scope(preset, overrides)
    out = Path(out) if out is not None else default_study_dir(preset)
    data = str(load_recordings(data_dir, progress=progress).root.resolve())
    _check_study_folder(out, preset, data)
    for text, approaches in scope.items():
        if len(approaches) < 3:
            echo(f"--set {text}: approach {', '.join(map(str, approaches))} only")
    configs = {cell.name: cell_config(cell, preset, overrides) for cell in chosen}
    info = _provenance(preset, data, overrides, configs[chosen[0].name], data_dir)
    atomic.write_json(out / "study.json", info)

    for i, cell in enumerate(chosen, start=1):
        prefix = f"[{i}/{len(chosen)}] {cell.name}: "
        _run_cell(
            cell,
            configs[cell.name],
            run_dir_of(out, cell),
            data_dir=data_dir,
            focus_max_images=focus_max_images,
            progress=progress,
            callbacks=callbacks,
            say=lambda line, prefix=prefix: echo(prefix + line),
        )

    results = finished_cells(out, grid)
    best = best_cell(results)
    sim_dir = out / "simulation"
    summary = None
    if best is not None:
        summary = _simulate(best, sim_dir, data_dir=data_dir, run=simulate, say=echo)
    simulation = (best.cell.name, summary) if best is not None and summary is not None else None
    tables = write_study_tables(results, out / "tables", simulation)
    info.update(
        finished=[r.cell.name for r in results],
        best=None if best is None else best.cell.name,
        rule=f"max val F1; ties within {F1_TIE:g} -> max focus Dice -> grid order",
    )
    atomic.write_json(out / "study.json", info)
    report = write_report(
        out, info=info, grid=grid, results=results, best=best, tables=tables, sim_dir=sim_dir
    )
    return StudyResult(out, results, best, summary, tables, report)
