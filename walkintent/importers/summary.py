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
    table = Table(title=f"Topics — {path}", caption="--json prints the same rows as JSON")
    # topic names are copied from here into the map: never cut and never wrapped (print the
    # table with :func:`print_uncut`, which widens the console when a name needs it)
    for name, key in (("topic", "topic"), ("type", "msgtype")):
        longest = max((len(getattr(row, key)) for row in rows), default=len(name))
        table.add_column(name, no_wrap=True, min_width=longest, overflow="ignore")
    table.add_column("messages", justify="right", no_wrap=True)
    table.add_column("rate (Hz)", justify="right", no_wrap=True)
    for row in rows:
        rate = "" if row.rate_hz is None else f"{row.rate_hz:.2f}"
        table.add_row(row.topic, row.msgtype, str(row.count), rate)
    return table


def print_uncut(table: Table) -> None:
    """Print ``table`` whole: on a console as wide as the table needs when the terminal is
    narrower (its lines then run past the edge instead of being cut or folded)."""
    from rich.console import Console

    console = Console()
    needed = Console(width=10_000).measure(table).maximum
    if needed > console.width:
        console = Console(width=needed)
    console.print(table, crop=False)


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
        "drops: frames the camera never delivered (gaps > drop_factor periods in the colour "
        f"stamps); frames + {'unpaired + ' if optional['unpaired'] else ''}drops = the frames "
        "the trial's span should have; JOY/VEL: frames of "
        + "/".join(_SHORT[n] for n in CLASSES)
        + (
            "; unpaired: colour frames delivered without a depth frame (left out)"
            if optional["unpaired"]
            else ""
        )
    )
    for t in rows:
        cells = [f"{t.trial_id} (kept)" if t.kept else t.trial_id]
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
