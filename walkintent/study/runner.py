"""``run_study``: train the paper's grid, evaluate focus, simulate the best cell, write the tables.

Two stages, one function each: :func:`train_cells` trains (or resumes, or skips) the chosen
cells with their focus; :func:`make_report` selects, simulates and writes the tables, figures
and report from the finished cells' folders alone. ``run_study`` (the CLI's ``study``) runs both.

Everything lands in one folder (default ``runs/study-<preset>``)::

    <out>/
      study.json         preset, dataset, overrides, finished cells, the selected cell (a record
                         of the last invocation; the cells' own folders are the state)
      runs/<cell>/       one ``walkintent fit`` run per cell, plus focus.json / focus.png
                         (validation) and focus-test/ (the same on the test split)
      replay/            ``walkintent simulate-trials`` of the selected cell (batched replay;
                         the simulations of one invocation share a ReplayCache)
      replay-<cell>/     the same of the paper's selected cell (approach 2, ADD, crop) when it
                         is not the selected one, and of each beyond-the-paper cell (a study
                         folder of an older version holds simulation/ and simulation-<cell>/
                         instead: they are found and reused, :mod:`walkintent.replay.folder`)
      figures/           the Grad-CAM sequences of trials A and B (gradcam-trial-<label>.png)
      tables/*.md|csv    the paper's tables (walkintent.study.tables) with trials.md (the
                         delays of trials A and B), the paper's published figures beside the
                         study's (paper_*.md, walkintent.study.compare), and beyond.md /
                         beyond_windows.md with ``--beyond``
      report.md          how it was produced, the tables, links to every figure

Rerunning is cheap: a finished cell (``metrics.json`` and ``focus.json``) is skipped (its test
focus computed if it has none yet), an interrupted one resumed from its last checkpoint (see
:mod:`walkintent.study.runs`), and the simulation is redone only when the selected cell changed
or was retrained. The tables, the comparison with the paper and the trial figures are the
report stage's: made from the finished cells and simulation on every run, without training
(:mod:`walkintent.study.figures`).

The representative trials are the paper's A and B (participant 11 turning left at 0.5 m/s,
participant 15 turning right at 1 m/s) unless ``trials`` names others
(:mod:`walkintent.study.trials`); a dataset without them shows the nearest, with a note.

Two cells are simulated when they differ: the study's selected cell (the rule of
:mod:`walkintent.study.selection`) and the cell at the place of the paper's selected one
(approach 2, ADD, crop: :func:`walkintent.study.paper.selected_cell_place`). Both are in the
``simulation`` and ``rules`` tables; only the paper's cell stands beside the paper's online range
and trials A and B (its Grad-CAM figures, ``trials``, ``paper_online``, ``paper_trials``). When
it has not finished, the selected cell stands there instead, its rows marked as another cell.

With ``beyond=True`` the approach-4 cells (:func:`walkintent.study.grid.beyond_cells`) run after
the grid's, by the same machinery but without focus (approach 4 computes none); each starts
from the study's own finished approach-2 run of its network and input form
(``temporal.init_from``), is simulated with its config's rule (the filter) and is compared with
the selected cell per decision rule. They never take part in the selection or the paper's
tables. Finished approach-4 cells keep their tables and report section on a rerun without
``--beyond`` (nothing of theirs is trained or simulated then).
"""

from __future__ import annotations

import json
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import lightning as L

from walkintent import atomic
from walkintent.config import ExperimentConfig, experiment_config
from walkintent.data.api import load_recordings
from walkintent.errors import ConfigError
from walkintent.focus import evaluate_focus
from walkintent.replay.folder import replay_folder
from walkintent.replay.run import ReplayCache, run_replay
from walkintent.run.folder import RunFolder
from walkintent.run.options import default_preset
from walkintent.run.recipe import resolve_data
from walkintent.study.compare import (
    cell_comparisons,
    headline_table,
    online_comparisons,
    paper_tables,
    trial_comparisons,
)
from walkintent.study.figures import TrialFigures, trial_figures
from walkintent.study.grid import (
    APPROACHES,
    BEYOND_APPROACH,
    Cell,
    beyond_cells,
    cell_config,
    encoder_cell,
    override_scope,
    select_cells,
    study_grid,
)
from walkintent.study.markdown import Table, write_table
from walkintent.study.paper import load_paper_results, selected_cell_place
from walkintent.study.report import environment, write_report
from walkintent.study.results import (
    FOCUS_TEST,
    CellResult,
    best_cell,
    finished_beyond,
    finished_cells,
    run_dir_of,
)
from walkintent.study.runs import RunOutcome, check_same_config, ensure_run
from walkintent.study.selection import F1_TIE
from walkintent.study.tables import trial_delays_table, write_beyond_tables, write_study_tables
from walkintent.study.trials import TrialSpec, paper_trials

__all__ = ["StudyResult", "default_study_dir", "make_report", "run_study", "train_cells"]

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
    #: Beyond the paper: the finished approach-4 cells and their simulation summaries by name.
    beyond: list[CellResult] = field(default_factory=list)
    beyond_simulations: dict[str, dict[str, Any]] = field(default_factory=dict)
    #: Trials A and B of the simulation and their Grad-CAM figures.
    trials: TrialFigures = field(default_factory=TrialFigures)
    #: The paper's selected cell (approach 2, ADD, crop) when it is not ``best``, and its
    #: simulation summary: what stands beside the paper's online figures and trials.
    papers: CellResult | None = None
    papers_simulation: dict[str, Any] | None = None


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


@dataclass(frozen=True)
class _Training:
    """What every cell of a study is trained with: its dataset, progress bars and callbacks."""

    data_dir: str | Path | None
    progress: bool
    callbacks: Sequence[L.Callback]


def _train(
    run: RunFolder, state: str, config: dict[str, Any], training: _Training, say: Echo
) -> tuple[RunOutcome, float]:
    """Say how a cell's training starts (afresh, again, or resumed), train it to the end; the
    outcome and its training minutes."""
    stopped_early = state in ("failed", "interrupted") and not run.checkpoints()
    say(STARTED_AGAIN if stopped_early else STARTING[state])
    outcome = ensure_run(
        config,
        run.path,
        data_dir=training.data_dir,
        progress=training.progress,
        callbacks=training.callbacks,
    )
    return outcome, float(outcome.metrics.get("train_time_s", 0.0)) / 60


def _run_cell(
    cell: Cell,
    config: dict[str, Any],
    run_dir: Path,
    training: _Training,
    *,
    focus_max_images: int | None,
    say: Echo,
) -> None:
    """Train (or resume, or skip) one cell, then evaluate its focus when that is not current."""
    data_dir = training.data_dir
    run = RunFolder(run_dir)
    state = run.state()
    focus_file = run.focus_file
    test_dir = run_dir / FOCUS_TEST
    if state == "finished" and _newer(focus_file, run.metrics_file):
        check_same_config(run_dir, config)
        dice = 100 * json.loads(focus_file.read_text(encoding="utf-8"))["dice_mean"]
        if _newer(test_dir / "focus.json", run.metrics_file):
            say(f"skipped (finished: {_f1(run.metrics())}, focus Dice {dice:.2f} %)")
            return
        test = evaluate_focus(run_dir, split="test", data_dir=data_dir,
                              max_images=focus_max_images, out=test_dir)  # fmt: skip
        say(
            f"skipped training (finished: {_f1(run.metrics())}, focus Dice {dice:.2f} %); "
            f"test focus Dice {100 * test['dice_mean']:.2f} %"
        )
        return
    outcome, minutes = _train(run, state, config, training, say)
    focus = evaluate_focus(run_dir, split="val", data_dir=data_dir, max_images=focus_max_images)
    test = evaluate_focus(run_dir, split="test", data_dir=data_dir, max_images=focus_max_images,
                          out=test_dir)  # fmt: skip
    dice = f"focus Dice {100 * focus['dice_mean']:.2f} % (test {100 * test['dice_mean']:.2f} %)"
    say(f"finished: {_f1(outcome.metrics)}, {dice}, training {minutes:.1f} min")


def _run_beyond_cell(
    cell: Cell,
    config: dict[str, Any],
    run_dir: Path,
    training: _Training,
    *,
    encoder_dir: Path,
    say: Echo,
) -> None:
    """Train (or resume, or skip) one approach-4 cell; no focus (approach 4 computes none)."""
    run = RunFolder(run_dir)
    state = run.state()
    if state == "finished":
        check_same_config(run_dir, config)
        say(f"skipped (finished: window-level {_f1(run.metrics())} over whole trials)")
        if _newer(RunFolder(encoder_dir).metrics_file, run.metrics_file):
            say(
                f"note: {encoder_dir.name} was trained again after this run, whose encoder "
                f"started from the earlier one; delete {run_dir} to retrain it from the new one"
            )
        return
    outcome, minutes = _train(run, state, config, training, say)
    figures = f"window-level {_f1(outcome.metrics)} over whole trials"
    say(f"finished: {figures}, training {minutes:.1f} min")


def _check_encoders(out: Path, chosen: Sequence[Cell]) -> None:
    """Every chosen approach-4 cell's approach-2 cell is finished or chosen (it runs first)."""
    names = {c.name for c in chosen}
    for cell in chosen:
        if cell.approach != BEYOND_APPROACH:
            continue
        encoder = encoder_cell(cell)
        if encoder.name in names or RunFolder(run_dir_of(out, encoder)).state() == "finished":
            continue
        raise ConfigError(
            f"{cell.name} starts from this study's {encoder.name} run, which has not finished: "
            f"run that cell first, or both (--only '{encoder.name},{cell.name}')"
        )


def _replay_cell(
    best: CellResult,
    replay_dir: Path,
    *,
    data_dir: str | Path | None,
    run: bool,
    say: Echo,
    cache: ReplayCache | None = None,
    ceiling: bool = False,
) -> dict[str, Any] | None:
    """A cell's simulation summary (the selected cell's, or a beyond cell's): reused when it is
    of that very run, else (when ``run``) simulated afresh by the batched replay; ``cache``:
    what the study's simulations share (the recordings, the prepared inputs); ``ceiling``: with
    the kinematic ceiling (synthetic data with the generator's truth)."""
    summary_file = replay_dir / "summary.json"
    if summary_file.is_file():
        summary = json.loads(summary_file.read_text(encoding="utf-8"))
        same_run = Path(summary.get("source", "")).resolve() == best.run_dir.resolve()
        if same_run and _newer(summary_file, RunFolder(best.run_dir).metrics_file):
            say(f"simulation of {best.cell.name}: skipped (done)")
            return summary
    if not run:
        return None
    say(f"simulation of {best.cell.name}: started (every test trial, batched replay)")
    summary = run_replay(
        best.run_dir.resolve(),
        data_dir=data_dir,
        out=replay_dir,
        force=True,
        cache=cache,
        ceiling=ceiling,
    )
    replay = summary.get("replay") or {}
    speed = (
        f"; replay {replay['wall_s']:.0f} s, {replay['real_time_factor']:.1f}x real time"
        if "wall_s" in replay
        else ""
    )
    say(f"simulation of {best.cell.name}: finished (IA {100 * summary['ia']:.2f} %{speed})")
    return summary


def _provenance(
    preset: str, data: str, overrides: Sequence[str], config: ExperimentConfig, data_dir: Any
) -> dict[str, Any]:
    _, split = resolve_data(config.split, data_dir)
    return {
        "preset": preset,
        "data": data,
        "overrides": list(overrides),
        "seed": config.seed,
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
    beyond: bool = False,
    trials: Sequence[TrialSpec] | None = None,
) -> StudyResult:
    """Run the cells of the grid that ``only`` selects (all by default), then the selection,
    the simulation, the tables and the report over every finished cell (see the module doc):
    :func:`train_cells`, then :func:`make_report`.

    ``beyond`` adds the approach-4 cells after the grid's (``only`` selects among both);
    ``callbacks`` are given to every ``fit`` (e.g. custom logging); ``trials``: the
    representative trials (default the paper's A and B, :func:`paper_trials`).
    """
    preset = preset or default_preset()
    out = Path(out) if out is not None else default_study_dir(preset)
    info = train_cells(
        out,
        preset,
        data_dir=data_dir,
        overrides=overrides,
        only=only,
        focus_max_images=focus_max_images,
        progress=progress,
        echo=echo,
        callbacks=callbacks,
        beyond=beyond,
    )
    return make_report(
        out, preset, info, data_dir=data_dir, simulate=simulate, echo=echo, beyond=beyond,
        trials=trials,
    )  # fmt: skip


def train_cells(
    out: Path,
    preset: str,
    *,
    data_dir: str | Path | None = None,
    overrides: Sequence[str] = (),
    only: Sequence[str] | None = None,
    focus_max_images: int | None = None,
    progress: bool = True,
    echo: Echo = print,
    callbacks: Sequence[L.Callback] = (),
    beyond: bool = False,
) -> dict[str, Any]:
    """Train (or resume, or skip) the cells of ``preset``'s grid that ``only`` selects, each
    with its focus, in ``out``; returns the provenance record written to ``study.json``
    (:func:`make_report` completes it). ``beyond`` adds the approach-4 cells."""
    grid = study_grid(preset)
    beyond_extra = beyond_cells(preset)
    approaches = (*APPROACHES, BEYOND_APPROACH) if beyond else APPROACHES
    chosen = select_cells([*grid, *beyond_extra] if beyond else grid, only)
    overrides = list(overrides)
    scope = override_scope(preset, overrides, approaches)
    data = str(load_recordings(data_dir, progress=progress).root.resolve())
    _check_study_folder(out, preset, data)
    _check_encoders(out, chosen)
    for text, accepted in scope.items():
        if len(accepted) < len(approaches):
            echo(f"--set {text}: approach {', '.join(map(str, accepted))} only")

    def config_of(cell: Cell) -> dict[str, Any]:
        init_from = None
        if cell.approach == BEYOND_APPROACH:
            init_from = run_dir_of(out, encoder_cell(cell)).resolve()
        return cell_config(cell, preset, overrides, approaches=approaches, init_from=init_from)

    configs = {cell.name: config_of(cell) for cell in chosen}
    first = experiment_config(configs[chosen[0].name])
    info = _provenance(preset, data, overrides, first, data_dir)
    atomic.write_json(out / "study.json", info)

    training = _Training(data_dir, progress, callbacks)
    for i, cell in enumerate(chosen, start=1):
        prefix = f"[{i}/{len(chosen)}] {cell.name}: "
        if cell.approach == BEYOND_APPROACH:
            _run_beyond_cell(
                cell,
                configs[cell.name],
                run_dir_of(out, cell),
                training,
                encoder_dir=run_dir_of(out, encoder_cell(cell)),
                say=lambda line, prefix=prefix: echo(prefix + line),
            )
            continue
        _run_cell(
            cell,
            configs[cell.name],
            run_dir_of(out, cell),
            training,
            focus_max_images=focus_max_images,
            say=lambda line, prefix=prefix: echo(prefix + line),
        )
    return info


def make_report(
    out: Path,
    preset: str,
    info: dict[str, Any],
    *,
    data_dir: str | Path | None = None,
    simulate: bool = True,
    echo: Echo = print,
    beyond: bool = False,
    trials: Sequence[TrialSpec] | None = None,
) -> StudyResult:
    """The report stage over every finished cell in ``out``, nothing trained: the selection,
    the simulation of the selected cell and of the paper's (reused when current; made afresh
    only when ``simulate``), the tables, the comparison with the paper, the trial figures and
    ``report.md``. ``info`` is the provenance record of :func:`train_cells`, completed and
    written to ``study.json``; ``beyond`` simulates the finished approach-4 cells too."""
    grid = study_grid(preset)
    beyond_extra = beyond_cells(preset)
    results = finished_cells(out, grid)
    best = best_cell(results)
    replay_dir = replay_folder(out)
    summary = None
    replays = ReplayCache()  # the simulations below share the recordings and prepared inputs
    if best is not None:
        summary = _replay_cell(best, replay_dir, data_dir=data_dir, run=simulate, say=echo,
                            cache=replays)  # fmt: skip
    simulation = (best.cell.name, summary) if best is not None and summary is not None else None
    # the paper's selected cell (approach 2, ADD, crop) is simulated too: only its simulation
    # stands beside the paper's online range and trials A and B
    papers = _papers_cell(results, best)
    papers_dir = None if papers is None else replay_folder(out, f"-{papers.cell.name}")
    papers_summary = None
    if papers is not None and papers_dir is not None:
        papers_summary = _replay_cell(
            papers, papers_dir, data_dir=data_dir, run=simulate, say=echo, cache=replays
        )
    beside, beside_dir, beside_summary = best, replay_dir, summary
    if papers is not None and papers_summary is not None:
        beside, beside_dir, beside_summary = papers, papers_dir, papers_summary
    shown = trial_figures(
        out, beside, beside_dir, paper_trials() if trials is None else trials,
        data_dir=data_dir, say=echo,
    )  # fmt: skip
    extra, paper = _paper_tables(grid, results, beside, beside_summary, shown)
    simulated = _simulated_cells(best, summary, papers, papers_summary)
    tables = write_study_tables(results, out / "tables", simulated, extra)

    beyond_results = finished_beyond(out, beyond_extra)
    beyond_sims: dict[str, dict[str, Any]] = {}
    for r in beyond_results:
        sim = replay_folder(out, f"-{r.cell.name}")
        found = _replay_cell(
            r, sim, data_dir=data_dir, run=simulate and beyond, say=echo, cache=replays,
            ceiling=True,
        )  # fmt: skip
        if found is not None:
            beyond_sims[r.cell.name] = found
    compared = [simulation] if simulation is not None and beyond_sims else []
    beyond_tables = write_beyond_tables(
        beyond_results, out / "tables", [*compared, *beyond_sims.items()] if beyond_sims else []
    )
    info.update(
        finished=[r.cell.name for r in results],
        best=None if best is None else best.cell.name,
        beside_paper=None if beside is None or beside_summary is None else beside.cell.name,
        rule=f"max val F1; ties within {F1_TIE:g} -> max focus Dice -> grid order",
        beyond=[r.cell.name for r in beyond_results],
    )
    atomic.write_json(out / "study.json", info)
    paper_written = {
        stem: (*write_table(table, out / "tables", stem), table) for stem, table in paper.items()
    }
    report = write_report(
        out,
        info=info,
        grid=grid,
        results=results,
        best=best,
        tables=tables,
        replay_dir=replay_dir,
        papers=None if papers_summary is None else papers,
        papers_dir=papers_dir,
        trials_cell=None if beside is None else beside.cell.name,
        beyond_cells=beyond_extra if beyond or beyond_results else [],
        beyond=beyond_results,
        beyond_tables=beyond_tables,
        trials=shown,
        paper_tables=paper_written,
    )
    return StudyResult(
        out,
        results,
        best,
        summary,
        {**tables, **paper_written, **beyond_tables},
        report,
        beyond_results,
        beyond_sims,
        shown,
        papers,
        papers_summary,
    )


def _papers_cell(results: Sequence[CellResult], best: CellResult | None) -> CellResult | None:
    """The finished cell at the place of the paper's selected cell, when it is not ``best``
    (None when it has not finished, or is the best: then one simulation serves both)."""
    place = selected_cell_place([r.cell for r in results])
    found = next((r for r in results if r.cell == place), None)
    if found is None or (best is not None and found.cell == best.cell):
        return None
    return found


def _simulated_cells(
    best: CellResult | None,
    summary: dict[str, Any] | None,
    papers: CellResult | None,
    papers_summary: dict[str, Any] | None,
) -> list[tuple[str, str, dict[str, Any]]]:
    """The simulations for the tables, each with its role: the study's selected cell, then the
    paper's cell when it is another."""
    out = []
    if best is not None and summary is not None:
        role = "the study's selected cell"
        if selected_cell_place([best.cell]) is not None:
            role += ", also the paper's"
        out.append((best.cell.name, role, summary))
    if papers is not None and papers_summary is not None:
        out.append((papers.cell.name, "the paper's selected cell", papers_summary))
    return out


def _paper_tables(
    grid: Sequence[Cell],
    results: Sequence[CellResult],
    compared: CellResult | None,
    summary: dict[str, Any] | None,
    shown: TrialFigures,
) -> tuple[dict[str, Table], dict[str, Table]]:
    """The report stage's extra paper-layout table (``trials``) and the comparisons with the
    paper's published figures (``paper_headline`` first, then ``paper_<section>``);
    ``compared`` and ``summary``: the simulated cell put beside the paper's online figures and
    trials (the paper's selected cell when it was simulated, else the study's)."""
    published = load_paper_results()
    extra: dict[str, Table] = {}
    comparisons = cell_comparisons(grid, results, published)
    if compared is not None and summary is not None:
        name = compared.cell.name
        comparisons += online_comparisons(name, summary, published, compared.cell)
        if shown.chosen:
            published_trials = list(published.trials.values())
            extra["trials"] = trial_delays_table(name, shown.chosen, published_trials)
            comparisons += trial_comparisons(name, shown.chosen, published, compared.cell)
    paper = {"paper_headline": headline_table(comparisons, published), **paper_tables(comparisons)}
    return extra, paper
