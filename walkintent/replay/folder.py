"""Where a replay's files lie: ``replay/`` in a run folder (``replay-<cell>/`` in a study), or
the ``simulation`` folder that earlier versions wrote (before the replay vocabulary
became one word).

``walkintent simulate-trials`` writes ``<run>/replay`` by default; every reader (the study, its
report and figures, a rerun of the command) asks :func:`replay_folder`, so a run or study folder
that holds only the old name is still found, and nothing is ever written twice.
"""

from __future__ import annotations

from pathlib import Path

__all__ = ["OLD_REPLAY_FOLDER", "REPLAY_FOLDER", "replay_folder"]

#: The folder a replay writes.
REPLAY_FOLDER = "replay"
#: Its name before the replay vocabulary became one word; still read.
OLD_REPLAY_FOLDER = "simulation"


def replay_folder(parent: Path | str, suffix: str = "") -> Path:
    """``<parent>/replay<suffix>``, or ``<parent>/simulation<suffix>`` when only that one
    exists (a folder written by an older version)."""
    parent = Path(parent)
    current = parent / f"{REPLAY_FOLDER}{suffix}"
    old = parent / f"{OLD_REPLAY_FOLDER}{suffix}"
    return old if old.is_dir() and not current.exists() else current
