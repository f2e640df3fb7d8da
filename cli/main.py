"""The Typer app behind the ``walkintent`` console script (filled in below)."""

import typer

app = typer.Typer(no_args_is_help=True)
