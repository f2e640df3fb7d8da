"""``walkintent synth``: write a synthetic smart-walker dataset."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer
from walkintent_cli.errors import user_errors
from walkintent_cli.options import ForceOutDir, Quiet


@user_errors
def synth(
    out_dir: Annotated[Path, typer.Argument(help="Folder to write the dataset into.")],
    participants: Annotated[
        int, typer.Option(min=1, max=99, help="Number of participants (the paper: 15).")
    ] = 15,
    trials_per_circuit: Annotated[
        int,
        typer.Option(min=1, help="Trials per circuit and speed (the paper: 2, so 24 per person)."),
    ] = 2,
    size: Annotated[
        int, typer.Option(min=32, max=1024, help="Side of the square frames, in pixels.")
    ] = 160,
    seed: Annotated[int, typer.Option(help="Seed: the same seed gives byte-identical files.")] = 0,
    workers: Annotated[
        int, typer.Option(min=1, help="Processes rendering trials in parallel.")
    ] = 1,
    rgb_format: Annotated[
        str, typer.Option(help="How RGB frames are stored: 'mp4' or 'png' (a folder of PNGs).")
    ] = "mp4",
    force: ForceOutDir = False,
    quiet: Quiet = False,
) -> None:
    """Generate synthetic smart-walker recordings (RGB, depth, labels, foot contacts)."""
    from walkintent.synthetic.generator import generate_dataset

    if rgb_format not in ("mp4", "png"):
        raise typer.BadParameter("must be 'mp4' or 'png'", param_hint="--rgb-format")
    report = generate_dataset(
        out_dir,
        participants=participants,
        trials_per_circuit=trials_per_circuit,
        size=size,
        seed=seed,
        workers=workers,
        force=force,
        rgb_format=rgb_format,
        progress=not quiet,
    )
    typer.echo(_describe(out_dir, report))


def _describe(out_dir: Path, report: dict[str, object]) -> str:
    parts = [f"wrote {out_dir}"]
    for key, label in (("trials", "trials"), ("frames", "frames")):
        if key in report:
            parts.append(f"{report[key]} {label}")
    if "seconds" in report:
        parts.append(f"{float(report['seconds']):.1f} s")  # type: ignore[arg-type]
    if "bytes" in report:
        parts.append(f"{int(report['bytes']) / 1e6:.1f} MB")  # type: ignore[call-overload]
    return ", ".join(parts)
