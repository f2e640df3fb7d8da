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
    """One row per imported trial: frames, rate, drops and the label counts.

    Columns that would be empty for every trial are left out (the source, unless a bag was cut
    into several trials; colour frames without depth; contacts), so the table fits 80 columns;
    ``--json`` has every field.
    """
    table = Table(title=f"Imported trials — {report.out_dir} ({report.fps:g} fps nominal)")
    rows = report.trials
    sources = [t.source for t in rows]
    optional = {
        "source": len(set(sources)) < len(sources),
        "unpaired": any(t.unmatched for t in rows),
        "contacts": any(t.contacts is not None for t in rows),
    }
    table.add_column("trial", no_wrap=True)
    if optional["source"]:
        table.add_column("source", no_wrap=True)
    for name in ("frames", "Hz", "drops"):
        table.add_column(name, justify="right", no_wrap=True, min_width=len(name))
    if optional["unpaired"]:
        table.add_column("unpaired", justify="right", no_wrap=True)
    table.add_column("JOY", no_wrap=True)
    table.add_column("VEL", no_wrap=True)
    if optional["contacts"]:
        table.add_column("contacts", justify="right")
    table.caption = (
        "drops: frames missing in gaps > drop_factor periods; JOY/VEL: frames of "
        + "/".join(_SHORT[n] for n in CLASSES)
        + ("; unpaired: colour frames without a depth frame" if optional["unpaired"] else "")
    )
    for t in rows:
        cells = [t.trial_id]
        if optional["source"]:
            cells.append(t.source)
        cells += [str(t.frames), f"{t.rate_hz:.1f}", str(t.dropped)]
        if optional["unpaired"]:
            cells.append(str(t.unmatched))
        cells += [_counts(t.joy), _counts(t.vel)]
        if optional["contacts"]:
            contacts = "" if t.contacts is None else str(t.contacts)
            if t.contacts_outside:
                contacts += f" (+{t.contacts_outside} outside)"
            cells.append(contacts)
        table.add_row(*cells)
    return table
