"""A table written twice: Markdown for people (formatted, in the paper's layout) and CSV for
programs (raw numbers, one row per run), side by side as ``<stem>.md`` and ``<stem>.csv``."""

from __future__ import annotations

import csv
import io
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from walkintent import atomic

__all__ = ["MISSING", "Table", "duration", "pct", "pct_pm", "write_table"]

#: What a Markdown cell shows for a value that does not exist (a cell not run, a missed delay).
MISSING = "—"


@dataclass
class Table:
    """``columns``/``rows``: the Markdown layout (strings); ``records``: the CSV rows."""

    title: str
    columns: list[str]
    rows: list[list[str]]
    records: list[dict[str, Any]]
    notes: list[str] = field(default_factory=list)

    def markdown(self, level: int = 1) -> str:
        lines = [f"{'#' * level} {self.title}", ""]
        lines.append("| " + " | ".join(self.columns) + " |")
        lines.append("|" + "|".join(" --- " for _ in self.columns) + "|")
        lines.extend("| " + " | ".join(row) + " |" for row in self.rows)
        if self.notes:
            lines.append("")
            lines.extend(self.notes)
        return "\n".join(lines) + "\n"

    def csv(self) -> str:
        columns = list(dict.fromkeys(k for record in self.records for k in record))
        buffer = io.StringIO()
        writer = csv.DictWriter(buffer, fieldnames=columns, lineterminator="\n")
        writer.writeheader()
        for record in self.records:
            writer.writerow({k: _csv_value(record.get(k)) for k in columns})
        return buffer.getvalue()


def _csv_value(value: Any) -> Any:
    if value is None or (isinstance(value, float) and math.isnan(value)):
        return ""
    if isinstance(value, bool):
        return str(value).lower()
    if isinstance(value, float):
        return repr(value)  # every digit: the CSV is for recomputing, not for reading
    return value


def write_table(table: Table, folder: Path, stem: str) -> tuple[Path, Path]:
    """Write ``<folder>/<stem>.md`` and ``<stem>.csv`` (atomically); returns both paths."""
    md, csv_path = folder / f"{stem}.md", folder / f"{stem}.csv"
    atomic.write_text(md, table.markdown())
    atomic.write_text(csv_path, table.csv())
    return md, csv_path


def pct(value: float | None, digits: int = 2) -> str:
    """A [0, 1] figure as the paper's percentage (``0.9961`` → ``99.61``)."""
    return MISSING if value is None else f"{100.0 * value:.{digits}f}"


def pct_pm(mean: float | None, std: float | None) -> str:
    """``32.90 (± 9.13)``, as the paper's mean ± std columns."""
    if mean is None:
        return MISSING
    return f"{pct(mean)} (± {pct(std)})"


def duration(seconds: float | None) -> str:
    """A training time people can read at any scale: ``42 s``, ``3.2 min``, ``4.45 h``."""
    if seconds is None:
        return MISSING
    if seconds < 60:
        return f"{seconds:.0f} s"
    if seconds < 3600:
        return f"{seconds / 60:.1f} min"
    return f"{seconds / 3600:.2f} h"
