"""``walkintent masks``: compute human masks from depth and report their quality."""

from __future__ import annotations

import functools
import json
from pathlib import Path
from typing import Annotated

import typer
from walkintent_cli.errors import user_errors
from walkintent_cli.options import AsJson, DataArgument, Quiet


@user_errors
def masks(
    data_dir: DataArgument = None,
    as_json: AsJson = False,
    fps: Annotated[
        float,
        typer.Option(min=0.1, help="Frames per second to process (15: every 2nd camera frame)."),
    ] = 15.0,
    quiet: Quiet = False,
) -> None:
    """Masks from depth per trial: frames kept, repaired, rejected, and IoU vs silhouettes."""
    from rich.progress import track

    from walkintent.masks.report import dataset_mask_report

    show = not quiet and not as_json
    bar = functools.partial(track, description="depth masks", transient=True) if show else None
    root, result = dataset_mask_report(data_dir, fps=fps, load_progress=not quiet, progress=bar)
    if as_json:
        typer.echo(json.dumps(result, indent=2))
        return
    _print_table(root, result)


def _fmt_iou(value: float | None) -> str:
    return "—" if value is None else f"{value:.3f}"


def _print_table(root: Path, result: dict) -> None:
    from rich.console import Console
    from rich.table import Table

    table = Table(title=f"Depth masks — {root}")
    table.add_column("trial")
    table.add_column("light")
    for name in ("kept", "repaired", "rejected"):
        table.add_column(name, justify="right")
    table.add_column("IoU vs silhouette", justify="right")
    for row in result["trials"]:
        table.add_row(
            row["trial_id"],
            row["light"],
            str(row["kept"]),
            str(row["repaired"]),
            str(row["rejected"]),
            _fmt_iou(row["iou_vs_silhouette"]),
        )
    t = result["totals"]
    table.add_section()
    table.add_row(
        "total",
        "",
        str(t["kept"]),
        str(t["repaired"]),
        str(t["rejected"]),
        _fmt_iou(t["iou_vs_silhouette"]),
    )
    Console().print(table)
