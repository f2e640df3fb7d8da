"""``walkintent import …``: real recordings (ROS / RealSense bags, videos) into the trial format."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Annotated

import typer
from walkintent_cli.errors import user_errors
from walkintent_cli.options import AsJson, ForceOutDir, Quiet

app = typer.Typer(
    help="Import real recordings (ROS 1/2 and RealSense bags, videos) as a dataset.",
    no_args_is_help=True,
)

MapOption = Annotated[
    str | None,
    typer.Option(
        "--map",
        help="Mapping YAML (docs/import.md): topics, labels, metadata; or a shipped map's name "
        "(realsense_ros, realsense_sdk).",
    ),
]
Resume = Annotated[
    bool,
    typer.Option(
        "--resume",
        help="Continue an earlier import into OUT_DIR: keep its trials that are complete and "
        "match their source and this map, import the rest (the default when OUT_DIR holds an "
        "import of the same sources and map).",
    ),
]
RgbFormat = Annotated[
    str, typer.Option(help="How RGB frames are stored: 'mp4' or 'png' (lossless, larger).")
]


def _split(paths: list[Path], what: str) -> tuple[list[Path], Path]:
    """SRC... and OUT_DIR (the last path)."""
    if len(paths) < 2:
        raise typer.BadParameter(f"give at least one {what} and OUT_DIR", param_hint="PATHS")
    return paths[:-1], paths[-1]


def _report(report, as_json: bool) -> None:  # type: ignore[no-untyped-def]
    if as_json:
        typer.echo(json.dumps(report.to_dict(), indent=2))
        return
    from rich.console import Console

    from walkintent.importers.api import trials_table

    Console().print(trials_table(report))
    kept = f" ({report.kept} kept from an earlier import)" if report.kept else ""
    typer.echo(
        f"wrote {report.out_dir}: {len(report.trials)} trials{kept}, {report.frames} frames, "
        f"{report.seconds:.1f} s ({report.frames / max(report.seconds, 1e-9):.0f} frames/s)"
    )


@app.command("bag")
@user_errors
def bag(
    paths: Annotated[
        list[Path],
        typer.Argument(
            help="SRC... OUT_DIR: bags (ROS 1 / RealSense .bag, ROS 2 .db3/.mcap or bag folder), "
            "one trial each unless the map's trials CSV cuts them; then the dataset folder "
            "(with --print-topics: only bags)."
        ),
    ],
    map_file: Annotated[
        str,
        typer.Option(
            "--map",
            help="Mapping YAML (docs/import.md): topics, labels, metadata; or a shipped map's "
            "name: realsense_ros (the RealSense ROS wrapper's topics), realsense_sdk.",
        ),
    ] = "realsense_ros",
    print_topics: Annotated[
        bool,
        typer.Option(
            "--print-topics", help="List each bag's topics, types, counts and rates, and stop."
        ),
    ] = False,
    rgb_format: RgbFormat = "mp4",
    force: ForceOutDir = False,
    resume: Resume = False,
    as_json: AsJson = False,
    quiet: Quiet = False,
) -> None:
    """Import ROS 1, ROS 2 and RealSense SDK bags (colour, depth, camera info, joystick,
    velocity) into a dataset of the trial format, frames matched by header stamp."""
    if print_topics:
        from walkintent.importers.api import print_uncut, topic_rows, topics_table

        for path in paths:
            rows = topic_rows(path)
            if as_json:
                typer.echo(json.dumps([row.__dict__ for row in rows], indent=2))
            else:
                print_uncut(topics_table(path, rows))
        return
    _import(paths, map_file, "bag", rgb_format, force, resume, as_json, quiet)


@app.command("video")
@user_errors
def video(
    paths: Annotated[
        list[Path],
        typer.Argument(
            help="SRC... OUT_DIR: RGB videos (depth array / video and labels CSV beside each, "
            "named by the map), then the dataset folder."
        ),
    ],
    map_file: MapOption = None,
    rgb_format: RgbFormat = "mp4",
    force: ForceOutDir = False,
    resume: Resume = False,
    as_json: AsJson = False,
    quiet: Quiet = False,
) -> None:
    """Import RGB videos with a depth array (or video) and a labels CSV per trial."""
    _import(paths, map_file, "video", rgb_format, force, resume, as_json, quiet)


def _import(paths, map_file, what, rgb_format, force, resume, as_json, quiet) -> None:  # type: ignore[no-untyped-def]
    from walkintent.importers.api import import_recordings

    if map_file is None:
        raise typer.BadParameter("a mapping file is needed (docs/import.md)", param_hint="--map")
    if force and resume:
        raise typer.BadParameter("--force replaces OUT_DIR, --resume keeps it: give one")
    if rgb_format not in ("mp4", "png"):
        raise typer.BadParameter("must be 'mp4' or 'png'", param_hint="--rgb-format")
    sources, out_dir = _split(paths, what)
    report = import_recordings(
        what,
        sources,
        out_dir,
        map_file,
        force=force,
        resume=True if resume else None,
        rgb_format=rgb_format,
        progress=not quiet and not as_json,
    )
    _report(report, as_json)
