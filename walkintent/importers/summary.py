"""Rich tables of an import: a bag's topics (to write the map) and the imported trials."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

from rich.table import Table

from walkintent.data.schema import CLASSES
from walkintent.importers.bags import TopicRow
from walkintent.importers.pipeline import ImportReport

_SHORT = {"stop": "S", "walk": "W", "turn_right": "TR", "turn_left": "TL"}


def topics_table(path: Path, rows: Sequence[TopicRow]) -> Table:
    """Topic, message type, count and rate of each topic of a bag."""
    table = Table(title=f"Topics — {path}")
    table.add_column("topic")
    table.add_column("type")
    table.add_column("messages", justify="right")
    table.add_column("rate (Hz)", justify="right")
    for row in rows:
        rate = "" if row.rate_hz is None else f"{row.rate_hz:.2f}"
        table.add_row(row.topic, row.msgtype, str(row.count), rate)
    return table


def _counts(counts: dict[str, int]) -> str:
    return "/".join(str(counts[name]) for name in CLASSES)


def trials_table(report: ImportReport) -> Table:
    """One row per imported trial: frames, drops, rate and the label counts.

    The source column appears only when a source was cut into several trials (else the trial
    is named after it); label counts read stop/walk/turn right/turn left.
    """
    table = Table(title=f"Imported trials — {report.out_dir} ({report.fps:g} fps nominal)")
    sources = [t.source for t in report.trials]
    cut = len(set(sources)) < len(sources)
    table.add_column("trial", no_wrap=True)
    if cut:
        table.add_column("source", no_wrap=True)
    for name in ("frames", "s", "Hz", "drops", "unpaired"):
        table.add_column(name, justify="right")
    table.add_column("JOY", no_wrap=True)
    table.add_column("VEL", no_wrap=True)
    table.add_column("contacts", justify="right")
    table.caption = (
        "drops: frames missing in gaps > drop_factor periods; unpaired: colour frames without a "
        f"depth frame; JOY/VEL: frames of {'/'.join(_SHORT[n] for n in CLASSES)}"
    )
    for t in report.trials:
        contacts = "" if t.contacts is None else str(t.contacts)
        if t.contacts_outside:
            contacts += f" (+{t.contacts_outside} outside)"
        table.add_row(
            t.trial_id,
            *([t.source] if cut else []),
            str(t.frames),
            f"{t.duration_s:.1f}",
            f"{t.rate_hz:.1f}",
            str(t.dropped),
            str(t.unmatched),
            _counts(t.joy),
            _counts(t.vel),
            contacts,
        )
    return table
