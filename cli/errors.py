"""Turn user-input errors and OS errors into one line on stderr and a non-zero exit code."""

from __future__ import annotations

import functools
import warnings
from collections.abc import Callable
from typing import Any, ParamSpec, TypeVar

import typer

from walkintent.errors import WalkIntentError

P = ParamSpec("P")
R = TypeVar("R")

#: The exit code of an ``OSError`` (a full disk, a read-only folder, a missing file ...).
OS_ERROR_EXIT_CODE = 1


def os_error_message(exc: OSError) -> str:
    """``<path>: <strerror>`` (the path when the error names one), as ``ls`` and ``cp`` say it."""
    reason = exc.strerror or str(exc) or type(exc).__name__
    if exc.filename is None:
        return reason
    if exc.filename2 is not None:
        return f"{exc.filename} -> {exc.filename2}: {reason}"
    return f"{exc.filename}: {reason}"


def _warning_lines(show: Callable[..., None]) -> Callable[..., None]:
    """``showwarning`` that prints walkintent's own warning classes as ``warning: ...``."""

    def show_warning(message: Any, category: type[Warning], *args: Any, **kwargs: Any) -> None:
        if category.__module__.split(".")[0] == "walkintent":
            typer.echo(f"warning: {message}", err=True)
        else:
            show(message, category, *args, **kwargs)

    return show_warning


def user_errors(command: Callable[P, R]) -> Callable[P, R]:
    """Wrap a command so a ``WalkIntentError`` or an ``OSError`` prints ``error: ...`` instead
    of a traceback (and walkintent's warnings, e.g. a skipped checkpoint, ``warning: ...``)."""

    @functools.wraps(command)
    def wrapper(*args: P.args, **kwargs: P.kwargs) -> R:
        try:
            with warnings.catch_warnings():
                warnings.showwarning = _warning_lines(warnings.showwarning)
                return command(*args, **kwargs)
        except WalkIntentError as exc:
            typer.echo(f"error: {exc}", err=True)
            raise typer.Exit(code=exc.exit_code) from None
        except OSError as exc:
            typer.echo(f"error: {os_error_message(exc)}", err=True)
            raise typer.Exit(code=OS_ERROR_EXIT_CODE) from None

    return wrapper
