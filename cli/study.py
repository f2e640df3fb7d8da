"""``walkintent study`` and ``walkintent cv``: the paper's grid of runs, and one cell's
leave-one-participant-out cross-validation."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer
from walkintent_cli.errors import user_errors
from walkintent_cli.options import (
    Approach,
    Crop,
    DataOption,
    InputForm,
    Model,
    Overrides,
    Preset,
    Quiet,
)

StudyOverrides = Annotated[
    list[str] | None,
    typer.Option(
        "--set",
        help="Dotted config override for every run, e.g. trainer.max_epochs=30 (a study applies "
        "it to the approaches whose config has the key).",
    ),
]


@user_errors
def study(
    data: DataOption = None,
    preset: Preset = None,
    out: Annotated[
        Path | None, typer.Option(help="Study folder (default: runs/study-<preset>).")
    ] = None,
    overrides: StudyOverrides = None,
    only: Annotated[
        list[str] | None,
        typer.Option(
            help="Run only the cells whose name matches this glob, e.g. 'a2-*' or "
            "'a1-*-dif-*,a3-*' (repeatable; see --list; with --beyond also 'a4-*').",
        ),
    ] = None,
    simulate: Annotated[
        bool,
        typer.Option(
            "--simulate/--no-simulate", help="Simulate the test trials with the selected cell."
        ),
    ] = True,
    focus_max_images: Annotated[
        int | None,
        typer.Option(min=1, help="Evaluate each cell's focus on at most this many images."),
    ] = None,
    beyond: Annotated[
        bool,
        typer.Option(
            "--beyond",
            help="After the grid, train the approach-4 cell(s) beyond the paper (the grid's "
            "approach-2 network as encoder, DIF, no crop, started from the study's approach-2 "
            "run), simulate them with the filter rule and compare them with the selected cell.",
        ),
    ] = False,
    trial: Annotated[
        list[str] | None,
        typer.Option(
            "--trial",
            help="A representative trial of the simulation, LABEL=PARTICIPANT,TURN,SPEED "
            "(repeatable; default the paper's A=11,left,0.5 and B=15,right,1): its delays and "
            "Grad-CAM sequences go into the report.",
        ),
    ] = None,
    list_cells: Annotated[
        bool,
        typer.Option(
            "--list",
            help="Print the grid's cells (and approach 4's with --beyond) and their state, "
            "then exit.",
        ),
    ] = False,
    quiet: Quiet = False,
) -> None:
    """Train the paper's grid (approaches 1-3 x DIF/ADD x crop), evaluate each run's focus on
    validation and test, simulate the best cell's test trials and write the paper's tables,
    trials A and B's delays and Grad-CAM sequences, the paper's published figures beside the
    study's and report.md.

    Rerunning skips finished cells and resumes interrupted ones; the tables and figures are
    remade from the finished cells without training. --beyond adds approach 4, which never
    takes part in the selection or the paper's tables.
    """
    # one import of the study facade: any module of walkintent.study loads the package, and with
    # it the training stack, so the listing costs no less than the study
    from walkintent.run.folder import RunFolder
    from walkintent.run.options import default_preset
    from walkintent.study import (
        beyond_cells,
        default_study_dir,
        parse_trial_spec,
        run_dir_of,
        run_study,
        select_cells,
        study_grid,
    )

    if list_cells:
        chosen = preset or default_preset()
        folder = out if out is not None else default_study_dir(chosen)
        cells = study_grid(chosen) + (beyond_cells(chosen) if beyond else [])
        for cell in select_cells(cells, only):
            typer.echo(f"{cell.name}  {RunFolder(run_dir_of(folder, cell)).state()}")
        return

    specs = [parse_trial_spec(text) for text in trial] if trial else None
    result = run_study(
        data_dir=data,
        preset=preset,
        out=out,
        overrides=list(overrides or []),
        only=list(only or []),
        simulate=simulate,
        focus_max_images=focus_max_images,
        progress=not quiet,
        echo=typer.echo,
        beyond=beyond,
        trials=specs,
    )
    best = "none" if result.best is None else result.best.cell.name
    extra = f" (+{len(result.beyond)} beyond the paper)" if result.beyond else ""
    typer.echo(f"{len(result.results)} cells finished{extra}; selected: {best}; -> {result.report}")


@user_errors
def cv(
    approach: Approach = 2,
    model: Model = None,
    input_form: InputForm = None,
    crop: Crop = None,
    preset: Preset = None,
    data: DataOption = None,
    out: Annotated[Path | None, typer.Option(help="CV folder (default: runs/cv-<cell>).")] = None,
    overrides: Overrides = None,
    folds: Annotated[
        str | None,
        typer.Option(help="Held-out participants to run, e.g. '1,2,3' (default: every one)."),
    ] = None,
    val_rule: Annotated[
        str,
        typer.Option(
            help="Validation participant of a fold: next (the next id, cyclically) or previous."
        ),
    ] = "next",
    quiet: Quiet = False,
) -> None:
    """Leave-one-participant-out cross-validation of one cell: each participant is the test
    set once; writes folds.csv, cv.json and cv.md (mean ± std over folds).

    Rerunning skips finished folds and resumes interrupted ones.
    """
    from walkintent.run.options import FitOptions
    from walkintent.study import run_cv

    result = run_cv(
        FitOptions(
            approach=approach,
            preset=preset,
            model=model,
            input_form=input_form,
            crop=crop,
            overrides=list(overrides or []),
        ),
        data_dir=data,
        out=out,
        folds=folds,
        val_rule=val_rule,
        progress=not quiet,
        echo=typer.echo,
    )
    if not result["test"]:
        typer.echo("no fold has finished")
        return
    shown = ", ".join(
        f"{k} {100 * v['mean']:.2f} ± {100 * v['std']:.2f} %"
        for k, v in result["test"].items()
        if k != "wrong_pct"
    )
    typer.echo(f"{result['cell']}: {len(result['folds'])} folds, test {shown} -> {result['out']}")
