"""SIGTERM and SIGINT as an exception that every command ends with one line and 143 / 130.

``docker stop``, Slurm and systemd send SIGTERM; Ctrl-C sends SIGINT. Left alone, Python dies
of SIGTERM without running any clean-up, and Lightning turns both into an exit that reads like
success or a crash (its ``SIGTERMException`` is a ``SystemExit`` with status 0; a
``KeyboardInterrupt`` inside ``trainer.fit`` ends in ``sys.exit(1)``). Inside
:func:`signals_raise`, either signal raises :class:`Interrupted` instead, in the main thread, at
the next Python instruction, so ``fit`` can mark its run interrupted and the CLI can print one
line and exit with ``128 + signal`` (143 for SIGTERM, 130 for SIGINT), as shells do.

:class:`Interrupted` is a ``BaseException``, like ``KeyboardInterrupt``: no ``except Exception``
of a library on the way can swallow it. Only the first signal raises; later ones, while the
first is being handled (a run folder being marked, a lock released), are ignored, so a second
Ctrl-C cannot cut the clean-up in half. A forked child (a DataLoader worker) that inherited the
handler behaves as if it never had it.
"""

from __future__ import annotations

import os
import signal
import threading
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from types import FrameType
from typing import Any

__all__ = ["HANDLED_SIGNALS", "Interrupted", "signals_raise"]

#: The signals that end a command with :class:`Interrupted`.
HANDLED_SIGNALS: tuple[signal.Signals, ...] = (signal.SIGTERM, signal.SIGINT)


class Interrupted(BaseException):
    """A signal ended the command; ``detail`` says what was kept and how to continue."""

    def __init__(self, signum: int, detail: str = "") -> None:
        super().__init__(signum, detail)
        self.signum = int(signum)
        self.detail = detail

    @property
    def signal_name(self) -> str:
        return signal.Signals(self.signum).name

    @property
    def exit_code(self) -> int:
        """The shell's convention: 128 + the signal number (SIGTERM 143, SIGINT 130)."""
        return 128 + self.signum

    def __str__(self) -> str:
        return f"interrupted by {self.signal_name}" + (f": {self.detail}" if self.detail else "")


#: The signal being handled (only the first one raises); reset when the outermost block ends.
_received: int | None = None
_depth = 0


@contextmanager
def signals_raise(signums: Sequence[int] = HANDLED_SIGNALS) -> Iterator[None]:
    """Within the block, each of ``signums`` raises :class:`Interrupted` (main thread only;
    elsewhere the block runs with the handlers as they are). The previous handlers come back
    afterwards. Blocks nest."""
    global _depth, _received
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    owner = os.getpid()
    previous = {s: signal.getsignal(s) for s in signums}

    def handler(signum: int, frame: FrameType | None) -> Any:
        global _received
        if os.getpid() != owner:  # a forked child: do what it would have done without us
            return _default(signum, frame, previous.get(signum))
        if _received is not None:
            return None  # the first signal is being handled; let its clean-up finish
        _received = signum
        raise Interrupted(signum)

    for signum in signums:
        signal.signal(signum, handler)
    _depth += 1
    try:
        yield
    finally:
        for signum, old in previous.items():
            signal.signal(signum, old if old is not None else signal.SIG_DFL)
        _depth -= 1
        if _depth == 0:
            _received = None


def _default(signum: int, frame: FrameType | None, old: Any) -> Any:
    if callable(old):
        return old(signum, frame)  # Python's own SIGINT handler: KeyboardInterrupt
    if old == signal.SIG_IGN:
        return None
    signal.signal(signum, signal.SIG_DFL)
    os.kill(os.getpid(), signum)
    return None
