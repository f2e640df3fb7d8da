"""Errors that reach the user as one clear line.

Every problem caused by the user's input (a bad recording, a bad option, an existing output
folder) raises a subclass of :class:`WalkIntentError`.  The CLI catches exactly this class,
prints ``error: <message>`` and exits with a non-zero code, so a traceback always means a bug.
"""

from __future__ import annotations

from pathlib import Path


class WalkIntentError(Exception):
    """Base class for errors whose message is meant for the user."""

    exit_code: int = 2


class RecordingFormatError(WalkIntentError):
    """A recording on disk does not follow ``docs/data-format.md``.

    The message always starts with the file or trial folder at fault, so a lab with hundreds of
    trials can find the broken one.
    """

    def __init__(self, path: str | Path, problem: str) -> None:
        self.path = Path(path)
        self.problem = problem
        super().__init__(f"{self.path}: {problem}")


class OutputExistsError(WalkIntentError):
    """An output folder already holds files and ``--force`` was not given."""


class ConfigError(WalkIntentError):
    """A configuration value or command-line override is invalid."""
