"""How every command ends: one line on stderr and the exit status of the documented table.

=====  =====================================================================================
0      done
1      ``data check`` found problems in the recordings; a bug (a traceback) is 1 too
2      bad input: a ``WalkIntentError`` (a broken recording, a bad option or config, an
       existing output, a run folder another fit holds) or an ``OSError`` (a missing file,
       ``--out`` naming a file, a full disk, a read-only folder); Click's usage errors are 2 too
130    interrupted by SIGINT (Ctrl-C)
143    interrupted by SIGTERM (``docker stop``, Slurm, systemd)
=====  =====================================================================================

``--quiet`` is applied here too, for every command that has it: no library chatter
(Lightning's info lines and tips, other packages' warnings) on top of the progress bars the
command itself leaves out; errors and walkintent's own ``warning:`` lines still print.
"""

from __future__ import annotations

import functools
import logging
import signal
import warnings
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from typing import Any, ParamSpec, TypeVar

import typer

from walkintent.errors import WalkIntentError
from walkintent.interrupt import Interrupted, signals_raise

P = ParamSpec("P")
R = TypeVar("R")

#: The exit code of bad input: a ``WalkIntentError`` (its ``exit_code``) or an ``OSError``.
BAD_INPUT_EXIT_CODE = 2
#: The exit code of an ``OSError`` (a full disk, a read-only folder, a missing file ...): the
#: input (a path the user gave, the space they gave it) is what is wrong.
OS_ERROR_EXIT_CODE = BAD_INPUT_EXIT_CODE

#: What an interrupted command leaves, said in its one line (by the command's function name);
#: ``fit`` has none here: the library says which checkpoint it kept.
INTERRUPTED_DETAIL = {
    "simulate_trials": "the simulation is unfinished (no summary.json); run the command again",
    "study": "finished cells are kept; run the same walkintent study command again to continue "
    "(the interrupted cell resumes from its last checkpoint)",
    "cv": "finished folds are kept; run the same walkintent cv command again to continue (the "
    "interrupted fold resumes from its last checkpoint)",
    "bag": "OUT_DIR keeps only complete trials (no dataset.json yet); run the same command "
    "again to import the rest",
    "video": "OUT_DIR keeps only complete trials (no dataset.json yet); run the same command "
    "again to import the rest",
    "synth": "OUT_DIR has no dataset.json: run the command again with --force",
}


def os_error_message(exc: OSError) -> str:
    """``<path>: <strerror>`` (the path when the error names one), as ``ls`` and ``cp`` say it."""
    reason = exc.strerror or str(exc) or type(exc).__name__
    if exc.filename is None:
        return reason
    if exc.filename2 is not None:
        return f"{exc.filename} -> {exc.filename2}: {reason}"
    return f"{exc.filename}: {reason}"


def _is_ours(category: type[Warning]) -> bool:
    return category.__module__.split(".")[0] == "walkintent"


def _warning_lines(show: Callable[..., None], quiet: bool = False) -> Callable[..., None]:
    """``showwarning`` that prints walkintent's own warning classes as ``warning: ...``, and
    drops every other package's warning when ``quiet``."""

    def show_warning(message: Any, category: type[Warning], *args: Any, **kwargs: Any) -> None:
        if _is_ours(category):
            typer.echo(f"warning: {message}", err=True)
        elif not quiet:
            show(message, category, *args, **kwargs)

    return show_warning


@contextmanager
def _quiet_loggers(quiet: bool) -> Iterator[None]:
    """No INFO (or DEBUG) record of any logger while the block runs (restored after).

    ``logging.disable``, not the loggers' levels: Lightning sets its loggers' level when it is
    first imported, which happens inside the commands, after this block began.
    """
    if not quiet:
        yield
        return
    before = logging.root.manager.disable
    logging.disable(logging.INFO)
    try:
        yield
    finally:
        logging.disable(before)


def _interrupted_line(exc: Interrupted, command: str) -> str:
    """The command's own words first: a study continues by its own rerun, not its cell's."""
    detail = INTERRUPTED_DETAIL.get(command) or exc.detail
    return f"interrupted by {exc.signal_name}" + (f": {detail}" if detail else "")


def user_errors(command: Callable[P, R]) -> Callable[P, R]:
    """Wrap a command so a ``WalkIntentError`` or an ``OSError`` prints ``error: ...`` instead
    of a traceback (and walkintent's warnings, e.g. a skipped checkpoint, ``warning: ...``), a
    SIGTERM or SIGINT prints one ``interrupted by ...`` line, each with the exit status of the
    table above; ``quiet=True`` also silences the libraries."""

    @functools.wraps(command)
    def wrapper(*args: P.args, **kwargs: P.kwargs) -> R:
        quiet = bool(kwargs.get("quiet", False))
        try:
            with signals_raise():
                try:
                    with warnings.catch_warnings(), _quiet_loggers(quiet):
                        warnings.showwarning = _warning_lines(warnings.showwarning, quiet)
                        return command(*args, **kwargs)
                except KeyboardInterrupt:  # a Ctrl-C outside the block (Python's own handler)
                    raise Interrupted(signal.SIGINT) from None
        except Interrupted as exc:
            typer.echo(_interrupted_line(exc, command.__name__), err=True)
            raise typer.Exit(code=exc.exit_code) from None
        except WalkIntentError as exc:
            typer.echo(f"error: {exc}", err=True)
            raise typer.Exit(code=exc.exit_code) from None
        except OSError as exc:
            typer.echo(f"error: {os_error_message(exc)}", err=True)
            raise typer.Exit(code=OS_ERROR_EXIT_CODE) from None

    return wrapper
