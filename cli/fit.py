"""``walkintent fit`` and ``walkintent test``: train an approach, re-evaluate a run."""

from __future__ import annotations

import json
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
    RunDataOption,
)

from walkintent.errors import WalkIntentError


@user_errors
def fit(
    approach: Approach = 2,
    config: Annotated[
        Path | None,
        typer.Option(help="A config YAML to use instead of configs/approach<N>.yaml."),
    ] = None,
    preset: Preset = None,
    model: Model = None,
    input_form: InputForm = None,
    crop: Crop = None,
    overrides: Overrides = None,
    data: DataOption = None,
    out: Annotated[Path | None, typer.Option(help="Run folder (default: runs/<name>).")] = None,
    name: Annotated[str | None, typer.Option(help="Run name (default: approach<N>).")] = None,
    seed: Annotated[
        int | None, typer.Option(help="Seed for splits, augmentation, training.")
    ] = None,
    val: Annotated[str | None, typer.Option(help="Validation participants, e.g. '5'.")] = None,
    test: Annotated[str | None, typer.Option(help="Test participants, e.g. '8,11,15'.")] = None,
    resume: Annotated[
        bool, typer.Option("--resume", help="Continue an interrupted run from its last checkpoint.")
    ] = False,
    force: Annotated[bool, typer.Option("--force", help="Replace an existing run folder.")] = False,
    accelerator: Annotated[
        str | None, typer.Option(help="Lightning accelerator: cpu, gpu, auto.")
    ] = None,
    devices: Annotated[
        str | None, typer.Option(help="Lightning devices, e.g. 2 or auto (DDP when > 1).")
    ] = None,
    num_nodes: Annotated[
        int | None, typer.Option(help="Lightning num_nodes (multi-node DDP).")
    ] = None,
    strategy: Annotated[
        str | None, typer.Option(help="Lightning strategy, e.g. ddp, ddp_spawn, auto.")
    ] = None,
    focus_every: Annotated[
        int | None,
        typer.Option(
            min=0,
            help="Log the validation Grad-CAM focus (val/focus_dice, val/focus_iou) every N "
            "epochs (0 = never; config focus.*).",
        ),
    ] = None,
    quiet: Quiet = False,
) -> None:
    """Train an approach, pick its best checkpoint, test it and export it."""
    from walkintent.run.options import FitOptions, fit_from_options

    result = fit_from_options(
        FitOptions(
            approach=approach,
            config=config,
            preset=preset,
            model=model,
            input_form=input_form,
            crop=crop,
            overrides=list(overrides or []),
            seed=seed,
            name=name,
            val=val,
            test=test,
            accelerator=accelerator,
            devices=devices,
            num_nodes=num_nodes,
            strategy=strategy,
            focus_every=focus_every,
        ),
        data_dir=data,
        out=out,
        resume=resume,
        force=force,
        progress=not quiet,
    )
    metrics = result.metrics
    test_m, val_m = metrics["test"], metrics["val"]
    typer.echo(
        f"{result.run_dir}: test acc {test_m['acc']:.4f}, f1 {test_m['f1']:.4f} "
        f"(val f1 {val_m['f1']:.4f}); training {metrics['train_time_s']:.0f} s"
    )


@user_errors
def test(
    run_dir: Annotated[Path, typer.Argument(help="A run folder written by walkintent fit.")],
    data: RunDataOption = None,
    quiet: Quiet = False,
) -> None:
    """Re-evaluate a run's best checkpoint on the test participants (prints JSON)."""
    from walkintent.run.fit import evaluate_run

    typer.echo(json.dumps(evaluate_run(run_dir, data_dir=data, progress=not quiet), indent=2))


@user_errors
def export(
    run_dir: Annotated[Path, typer.Argument(help="A run folder written by walkintent fit.")],
    formats: Annotated[
        str,
        typer.Option(
            help="Comma-separated: torchscript, export (model.pt2), onnx, onnx-int8 "
            "(model.int8.onnx: quantised from model.onnx, made too when missing)."
        ),
    ] = "torchscript,export,onnx",
    calibration: Annotated[
        int | None,
        typer.Option(
            min=1,
            help="onnx-int8: class-balanced training windows to calibrate on (default: the "
            "run config's export.int8_calibration, 256).",
        ),
    ] = None,
    int8_tolerance: Annotated[
        float | None,
        typer.Option(
            min=0.0,
            help="onnx-int8: largest accepted drop of test accuracy or F1, points (default: "
            "export.int8_tolerance, 0.5).",
        ),
    ] = None,
    data: RunDataOption = None,
) -> None:
    """Export a run's best network as model.ts / model.pt2 / model.onnx (/ model.int8.onnx),
    each verified (int8: against fp32 on the test split, kept only within the tolerance)."""
    from walkintent.export.int8 import int8_summary
    from walkintent.run.export import export_run_formats

    chosen = [f.strip() for f in formats.split(",") if f.strip()]
    results = export_run_formats(
        run_dir, chosen, calibration=calibration, tolerance_points=int8_tolerance, data_dir=data
    )
    refused = ""
    for name, info in results.items():
        if "refused" in info:
            refused = info["refused"]
        elif "skipped" in info:
            typer.echo(f"{name}: skipped ({info['skipped']})")
        elif "agreement" in info:
            typer.echo(f"{name}: {info['path']} ({int8_summary(info)})")
        else:
            typer.echo(f"{name}: {info['path']} (max abs diff vs eager {info['max_abs_diff']:.2e})")
    if refused:
        raise WalkIntentError(refused)
