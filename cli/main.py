"""The ``walkintent`` command line: a thin Typer layer over library functions.

Each command parses its options and calls one function of the ``walkintent`` package; heavy
imports (torch, OpenCV) happen inside the commands so that ``--help`` stays fast.
"""

from __future__ import annotations

from typing import Annotated

import typer
from walkintent_cli import bench, data, fit, focus, importer, masks, simulate, stream, study, synth

import walkintent.synthetic  # noqa: F401  (registers the default dataset's generator)
from walkintent import __version__

app = typer.Typer(
    name="walkintent",
    help="Decode a smart-walker user's walking intention early from lower-body RGB-D video.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
)
app.command("synth")(synth.synth)
app.command("fit")(fit.fit)
app.command("test")(fit.test)
app.command("export")(fit.export)
app.command("focus")(focus.focus)
app.command("masks")(masks.masks)
app.command("simulate-trials")(simulate.simulate_trials)
app.command("stream")(stream.stream)
app.command("study")(study.study)
app.command("cv")(study.cv)
app.add_typer(data.app, name="data")
app.add_typer(bench.app, name="bench")
app.add_typer(importer.app, name="import")


def _print_version(value: bool) -> None:
    if value:
        typer.echo(f"walkintent {__version__}")
        raise typer.Exit()


@app.callback()
def main(
    version: Annotated[
        bool,
        typer.Option(
            "--version", callback=_print_version, is_eager=True, help="Print the version and exit."
        ),
    ] = False,
) -> None:
    """Decode a smart-walker user's walking intention early from lower-body RGB-D video."""
