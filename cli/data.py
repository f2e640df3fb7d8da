"""``walkintent data …``: look at a dataset before training on it."""

from __future__ import annotations

import functools
import json
from collections.abc import Callable, Iterable
from pathlib import Path
from typing import Annotated, TypeVar

import typer
from walkintent_cli.errors import user_errors
from walkintent_cli.options import AsJson, DataArgument, Quiet, Threads

from walkintent.atomic import write_json

app = typer.Typer(help="Inspect datasets.", no_args_is_help=True)

T = TypeVar("T")

#: ``--val`` of the commands that split a dataset as fit does (summary, inputs).
Val = Annotated[
    str | None, typer.Option(help="Validation participants, e.g. '5' (default: the paper's).")
]


def _bar(description: str, show: bool) -> Callable[[Iterable[T]], Iterable[T]] | None:
    """A transient progress bar over a command's items, or None when it must not draw one
    (``--quiet``, ``--json``)."""
    if not show:
        return None
    from rich.progress import track  # imported when a bar is drawn, not for --help

    return functools.partial(track, description=description, transient=True)


@app.command("summary")
@user_errors
def summary(
    data_dir: DataArgument = None,
    as_json: AsJson = False,
    val: Val = None,
    test: Annotated[
        str | None,
        typer.Option(help="Test participants, e.g. '8,11,15'; train is everyone else."),
    ] = None,
    masks: Annotated[
        str,
        typer.Option(
            help="Mask source of the segmentation set to count: 'depth' (computed from depth, "
            "cached; the first run takes minutes on a full dataset), 'silhouette' (synthetic "
            "data) or 'none' (classification counts only, no frame read)."
        ),
    ] = "depth",
    tolerance_s: Annotated[
        float | None,
        typer.Option(
            "--tolerance-s",
            help="Trials with timestamps: the 15 Hz selection tolerance, as fit's "
            "data.timestamp_tolerance_s (default: one camera period).",
        ),
    ] = None,
    bridge_ticks: Annotated[
        int | None,
        typer.Option(
            "--bridge-ticks",
            min=0,
            help="Trials with timestamps: the longest gap bridged, in 15 Hz ticks, as fit's "
            "data.bridge_ticks (default: 2).",
        ),
    ] = None,
    mask_rejection: Annotated[
        str,
        typer.Option(
            help="What a rejected mask frame removes from the segmentation set: 'sequence' (its "
            "whole 40-frame sequence, as the paper counts) or 'window' (the windows containing "
            "it); config data.mask_rejection."
        ),
    ] = "sequence",
    quiet: Quiet = False,
) -> None:
    """Count images per split and class, trials per split, and the segmentation set."""
    from walkintent.data.summary import summarize_dataset

    source = None if masks == "none" else masks
    root, result = summarize_dataset(
        data_dir,
        val=val,
        test=test,
        tolerance_s=tolerance_s,
        bridge_ticks=bridge_ticks,
        masks=source,
        mask_rejection=mask_rejection,
        load_progress=not quiet,
        mask_progress=_bar(
            f"{source} masks", show=not quiet and not as_json and source is not None
        ),
    )
    if as_json:
        typer.echo(json.dumps(result, indent=2))
        return
    _print_table(root, result)


@app.command("inputs")
@user_errors
def inputs(
    data_dir: DataArgument = None,
    crop: Annotated[
        bool, typer.Option("--crop/--no-crop", help="Crop to the dataset's ROI first.")
    ] = False,
    size: Annotated[int, typer.Option(min=8, help="Probe image size, px.")] = 32,
    quick: Annotated[
        bool,
        typer.Option(
            "--quick", help="At most 2400 train / 800 val windows, 4 epochs (else all, 8)."
        ),
    ] = False,
    seed: Annotated[int, typer.Option(help="Seed of the window sample and the probe.")] = 0,
    val: Val = None,
    test: Annotated[
        str | None,
        typer.Option(help="Test participants, e.g. '8,11,15' (never read); train is the rest."),
    ] = None,
    out: Annotated[Path | None, typer.Option(help="Folder for inputs.json and inputs.png.")] = None,
    threads: Threads = None,
    as_json: AsJson = False,
    quiet: Quiet = False,
) -> None:
    """Per class, how much of an ADD / DIF image is motion, and a one-frame baseline: will ADD
    results mean anything on this dataset? (docs/fidelity.md, "ADD")"""
    import torch
    from rich.progress import track

    from walkintent.input_check import check_dataset_inputs, plot_input_check

    if threads is not None:
        torch.set_num_threads(threads)
    bar = None
    if not quiet and not as_json:

        def bar(items, description):  # type: ignore[no-untyped-def]
            return track(list(items), description=description, transient=True)

    result = check_dataset_inputs(
        data_dir,
        val=val,
        test=test,
        load_progress=not quiet,
        crop_roi=crop,
        size=size,
        quick=quick,
        seed=seed,
        progress=bar,
    )
    if out is not None:
        out.mkdir(parents=True, exist_ok=True)
        write_json(out / "inputs.json", result)
        plot_input_check(result, out / "inputs.png")
    if as_json:
        typer.echo(json.dumps(result, indent=2))
        return
    _print_inputs(result)
    if out is not None:
        typer.echo(f"written: {out / 'inputs.json'}, {out / 'inputs.png'}")


def _print_inputs(result: dict) -> None:
    from rich.console import Console
    from rich.table import Table

    probes = list(result["baseline"])  # the probe inputs, in the report's order
    keys = list(result["shares"]["add"])  # the classes, then "all"
    crop = "cropped" if result["crop"] else "not cropped"
    table = Table(
        title=f"Inputs of {result['dataset']} ({crop}; probe at {result['size']} px, "
        f"{result['windows']['train']} train / {result['windows']['val']} val windows)"
    )
    table.add_column("class")
    table.add_column("ADD motion", justify="right")
    table.add_column("DIF motion", justify="right")
    for name in probes:
        table.add_column(f"val {name if name == 'frame' else name.upper()}", justify="right")
    for key in keys:
        accs = []
        for name in probes:
            val = result["baseline"][name]["val"]
            value = val["acc"] if key == "all" else val["per_class"][key]
            accs.append("-" if value is None else f"{100 * value:.1f} %")
        shares = (result["shares"][form][key]["motion_share"] for form in ("add", "dif"))
        table.add_row(key, *(f"{100 * v:.1f} %" for v in shares), *accs)
    train = ", ".join(
        f"{name} {100 * result['baseline'][name]['train']['acc']:.1f} %" for name in probes
    )
    console = Console()
    console.print(table)
    console.print(f"probe train accuracy: {train}")
    for line in result["verdict"]:
        console.print(line)


@app.command("check")
@user_errors
def check(
    data_dir: Annotated[Path, typer.Argument(help="Dataset folder (docs/data-format.md).")],
    as_json: AsJson = False,
    quiet: Quiet = False,
) -> None:
    """Read every file and frame of a dataset and list every problem; exit 1 if any."""
    from walkintent.data.check import check_dataset

    report = check_dataset(data_dir, progress=_bar("checking trials", not quiet and not as_json))
    if as_json:
        typer.echo(json.dumps(report.to_dict(), indent=2))
    else:
        for problem in report.problems:
            typer.echo(str(problem))
        for note in report.notes():  # warnings, drops and gaps (format 1.1): not problems
            typer.echo(note)
        frames = ", ".join(f"{n} {key}" for key, n in report.frames.items() if n)
        verdict = "no problems" if report.ok else f"{len(report.problems)} problem(s)"
        typer.echo(
            f"{report.root}: {report.trials} trials checked, frames read: {frames or 'none'}; "
            f"{verdict}"
        )
    if not report.ok:
        raise typer.Exit(code=1)


@app.command("truth")
@user_errors
def truth(
    data_dir: Annotated[Path, typer.Argument(help="A synthetic dataset folder.")],
    seed: Annotated[int, typer.Option(help="The seed the dataset was generated with.")] = 0,
    quiet: Quiet = False,
) -> None:
    """Add the generator's ground truth (truth/kinematics.npz) to a synthetic dataset made
    before it existed, replayed from its seed without rendering; only adds files."""
    from walkintent.synthetic.backfill import backfill_truth

    report = backfill_truth(data_dir, seed, progress=_bar("replaying trials", not quiet))
    typer.echo(
        f"{data_dir}: truth written for {report.written} trial(s), "
        f"{report.kept} already had it (equal to the replay)"
    )


@app.command("kinematics")
@user_errors
def kinematics(
    data_dir: Annotated[Path, typer.Argument(help="A synthetic dataset with generator truth.")],
    trials: Annotated[
        int | None,
        typer.Option(min=1, help="Measure this many trials, spread evenly (default: all)."),
    ] = None,
    participants: Annotated[
        str | None,
        typer.Option(help="Only these participants' trials, e.g. '8,11,15' (default: all)."),
    ] = None,
    as_json: AsJson = False,
    quiet: Quiet = False,
) -> None:
    """Measure the depth leg geometry against the generator's truth: median and 90th
    percentile foot and shank position errors (cm) and foot yaw and shank pitch errors
    (degrees), overall and per speed; reads frames, writes nothing."""
    import cv2

    from walkintent.kinematics.accuracy import MEASURES, measure_dataset

    cv2.setNumThreads(1)
    wanted = None
    if participants:
        try:
            wanted = {int(p) for p in participants.split(",") if p.strip()}
        except ValueError:
            raise typer.BadParameter("must be participant ids like 8,11,15") from None
    summary = measure_dataset(
        data_dir,
        trials=trials,
        participants=wanted,
        progress=_bar("measuring trials", not quiet and not as_json),
    )
    if as_json:
        typer.echo(json.dumps(summary, indent=2))
        return
    typer.echo(
        f"{data_dir}: {summary['trials']} trials, {summary['ticks']} ticks at 15 Hz, "
        f"extraction {summary['ms_per_tick']:.2f} ms per tick (masks included, 1 thread)"
    )
    rows = [("all", summary)] + [(f"{k} m/s", v) for k, v in summary["per_speed"].items()]
    for measure in MEASURES:
        parts = []
        for label, block in rows:
            stats = block[measure]
            if stats["median"] is None:
                parts.append(f"{label}: none valid")
                continue
            parts.append(
                f"{label}: median {stats['median']:.2f}, p90 {stats['p90']:.2f} "
                f"(valid {100 * stats['valid']:.0f} %)"
            )
        typer.echo(f"{measure}: " + "; ".join(parts))


def _print_table(root: Path, result: dict) -> None:
    from rich.console import Console
    from rich.table import Table

    table = Table(title=f"Classification images — {root}")
    table.add_column("split")
    columns = list(next(iter(result["classification"].values())))  # the classes, then "total"
    for name in columns:
        table.add_column(name, justify="right")
    table.add_column("trials", justify="right")
    for part, counts in result["classification"].items():
        row = [str(counts[name]) for name in columns]
        table.add_row(part, *row, str(result["trials"].get(part, 0)))
    console = Console()
    console.print(table)
    if "segmentation" in result:
        rule = result["mask_rejection"]
        seg = Table(
            title=f"Segmentation images ({result['mask_source']} masks, a rejected frame "
            f"removes its {rule})"
        )
        seg.add_column("split")
        names = (*columns, "rejected_windows", "rejected_sequences")
        for name in names:
            seg.add_column(name.replace("_", " "), justify="right")
        for part, counts in result["segmentation"].items():
            seg.add_row(part, *(str(counts[name]) for name in names))
        console.print(seg)
    causes = result.get("skipped_by_cause", {})
    if causes.get("short"):
        console.print(
            f"[yellow]{causes['short']} action sequence(s) skipped: segment too short for 40 frames"
        )
    if causes.get("missing"):
        console.print(f"[yellow]{causes['missing']} selected phase(s) missing from their trial")
    if causes.get("gaps"):
        console.print(
            f"[yellow]{causes['gaps']} candidate sequence(s) lost to gaps: {_lost(result)}"
        )
    timed = result.get("timestamps")
    if timed and timed["gaps"]:
        console.print(
            f"[yellow]{timed['trials']} trial(s) with timestamps: {timed['gaps']} gap(s), "
            f"{timed['missing_ticks']} missing 15 Hz tick(s); {timed['bridged_gaps']} gap(s) of "
            f"at most {timed['bridge_ticks']} tick(s) bridged ({timed['filled_ticks']} tick(s) "
            f"filled with the nearest frame), {timed['splitting_gaps']} longer one(s) split the "
            "sequences and windows (walkintent data check lists them)"
        )
    for message in result.get("missing_classes", {}).values():
        console.print(f"[red]{message}", soft_wrap=True)


def _lost(result: dict) -> str:
    """``train: walk 3, stop 1; test: walk 2`` from the summary's ``lost_to_gaps``."""
    parts = []
    for part, counts in result["lost_to_gaps"].items():
        named = ", ".join(f"{name} {n}" for name, n in counts.items() if n)
        if named:
            parts.append(f"{part}: {named}")
    return "; ".join(parts)
