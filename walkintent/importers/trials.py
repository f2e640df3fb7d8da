"""Which trials a source holds, and their metadata, labels file and foot contacts.

Metadata (participant, circuit, speed, light) comes from the map's trials CSV (one row per
trial, naming its source file; ``start_s``/``end_s`` cut a long recording into several trials,
in seconds after the source's first colour frame) or from a regular expression on the file
name; ``trials.defaults`` fills what neither gives. One source without a CSV row is one trial.
"""

from __future__ import annotations

import csv
import io
import math
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from walkintent.data.format import read_text
from walkintent.data.schema import CLASS_INDEX, CONTACT_EVENTS, FEET, RADII, TURNS, FootContact
from walkintent.errors import RecordingFormatError
from walkintent.importers.errors import MapError, SourceError
from walkintent.importers.mapping import ImportMap
from walkintent.importers.recording import Track


@dataclass(frozen=True)
class TrialSpec:
    source: Path
    trial_id: str
    participant: int
    turn: str
    radius: str
    speed_mps: float
    light: str = ""
    start_s: float | None = None  # after the source's first colour frame
    end_s: float | None = None


def stem(source: Path) -> str:
    """A source's name without its suffix (a ROS 2 bag folder's name as it is)."""
    return source.name if source.is_dir() else source.stem


def _typed(values: dict[str, str], where: str, source: Path) -> dict[str, object]:
    """Metadata strings as their types, each checked."""
    out: dict[str, object] = {}
    for key, text in values.items():
        text = (text or "").strip()
        if text == "":
            continue
        if key == "participant":
            if not text.isdigit() or int(text) <= 0:
                raise SourceError(
                    source, f"{where}: participant {text!r} is not a positive integer"
                )
            out[key] = int(text)
        elif key in ("speed_mps", "start_s", "end_s"):
            try:
                value = float(text)
            except ValueError:
                raise SourceError(source, f"{where}: {key} {text!r} is not a number") from None
            if not math.isfinite(value) or (key == "speed_mps" and value <= 0) or value < 0:
                raise SourceError(source, f"{where}: {key} {text!r} is out of range")
            out[key] = value
        elif key in ("turn", "radius"):
            allowed = TURNS if key == "turn" else RADII
            if text not in allowed:
                raise SourceError(
                    source, f"{where}: {key} {text!r} is not one of {', '.join(allowed)}"
                )
            out[key] = text
        elif key in ("trial_id", "light"):
            out[key] = text
    return out


def _csv_rows(path: Path) -> list[tuple[int, dict[str, str]]]:
    try:
        text = read_text(path)
    except RecordingFormatError as exc:
        raise MapError(path, "", exc.problem) from None
    reader = csv.DictReader(io.StringIO(text, newline=""))
    if not reader.fieldnames or "source" not in reader.fieldnames:
        raise MapError(path, "", f"needs a 'source' column (header: {reader.fieldnames})")
    return [(reader.line_num, row) for row in reader]


#: How an error points a user to the trials CSV (docs/import.md, "Trials and their metadata").
CSV_HINT = (
    "map key trials.csv: a CSV with columns source,participant,turn,radius,speed_mps, one row "
    "per bag; see docs/import.md"
)


def trial_specs(sources: list[Path], imap: ImportMap) -> list[TrialSpec]:
    """Every trial of the given sources, in source order, metadata complete and checked."""
    rows: dict[str, list[tuple[int, dict[str, str]]]] = {}
    table = imap.trials.csv
    if table is not None:
        if not table.is_file():
            raise MapError(str(imap), "trials.csv", f"{table} does not exist")
        for line, row in _csv_rows(table):
            rows.setdefault(row["source"].strip(), []).append((line, row))
    pattern = None if imap.trials.pattern is None else re.compile(imap.trials.pattern)
    specs: list[TrialSpec] = []
    for source in sources:
        entries = rows.get(source.name) or rows.get(stem(source))
        found: list[tuple[str, dict[str, object]]] = []
        if entries:
            for line, row in entries:
                where = f"{table} line {line}"
                found.append((where, _typed({k: v for k, v in row.items() if k}, where, source)))
        else:
            values: dict[str, object] = {}
            if pattern is not None:
                match = pattern.search(stem(source))
                if match is None:
                    raise SourceError(
                        source,
                        f"its name does not match trials.pattern of {imap} (e.g. "
                        "P03_right_wide_0.7_indoor or P101_T01); name each trial's participant, "
                        f"turn, radius and speed_mps in a trials CSV instead ({CSV_HINT})",
                    )
                values = _typed(
                    {k: v for k, v in match.groupdict().items() if v is not None},
                    "trials.pattern",
                    source,
                )
            elif table is not None:
                raise SourceError(source, f"has no row in {table} (column 'source')")
            found.append(("trials.pattern" if pattern else "the map", values))
        for k, (where, values) in enumerate(found):
            merged = {**imap.trials.defaults, **values}
            missing = [
                key for key in ("participant", "turn", "radius", "speed_mps") if key not in merged
            ]
            if missing:
                raise SourceError(
                    source,
                    f"no {', '.join(missing)} for this trial (from {where}; give them in a "
                    f"trials CSV ({CSV_HINT}), the file-name pattern or trials.defaults)",
                )
            default_id = stem(source) if len(found) == 1 else f"{stem(source)}_{k + 1:02d}"
            specs.append(
                TrialSpec(
                    source=source,
                    trial_id=str(merged.get("trial_id", default_id)),
                    participant=int(merged["participant"]),  # type: ignore[call-overload]
                    turn=str(merged["turn"]),
                    radius=str(merged["radius"]),
                    speed_mps=float(merged["speed_mps"]),  # type: ignore[arg-type]
                    light=str(merged.get("light", "")),
                    start_s=merged.get("start_s"),  # type: ignore[arg-type]
                    end_s=merged.get("end_s"),  # type: ignore[arg-type]
                )
            )
    seen: dict[str, Path] = {}
    for spec in specs:
        if spec.trial_id in seen:
            raise SourceError(
                spec.source, f"trial id {spec.trial_id!r} repeats {seen[spec.trial_id]}"
            )
        if not spec.trial_id or "/" in spec.trial_id or spec.trial_id.startswith("."):
            raise SourceError(spec.source, f"trial id {spec.trial_id!r} cannot be a folder name")
        seen[spec.trial_id] = spec.source
    return specs


def beside(source: Path, pattern: str, trial_id: str | None = None) -> Path:
    """A file named by a map pattern, in the source's folder (``{stem}``, ``{trial_id}``)."""
    name = pattern.format(stem=stem(source), trial_id=trial_id or stem(source))
    path = Path(name)
    return path if path.is_absolute() else source.parent / path


def read_label_file(path: Path, origin_ns: int) -> tuple[Track, Track]:
    """JOY and VEL tracks of a ``time_s, joy, vel`` CSV (seconds after the first frame)."""
    try:
        text = read_text(path)
    except RecordingFormatError as exc:
        raise SourceError(path, exc.problem) from None
    reader = csv.DictReader(io.StringIO(text, newline=""))
    header = reader.fieldnames or []
    if not {"time_s", "joy", "vel"} <= set(header):
        raise SourceError(path, f"needs columns time_s, joy, vel (header: {header})")
    t: list[int] = []
    joy: list[int] = []
    vel: list[int] = []
    for row in reader:
        line = reader.line_num
        try:
            seconds = float(row["time_s"])
        except (TypeError, ValueError):
            raise SourceError(
                path, f"line {line}: time_s {row['time_s']!r} is not a number"
            ) from None
        for key, out in (("joy", joy), ("vel", vel)):
            name = (row[key] or "").strip()
            if name not in CLASS_INDEX:
                raise SourceError(
                    path, f"line {line}: {key} {name!r} is not one of {', '.join(CLASS_INDEX)}"
                )
            out.append(CLASS_INDEX[name])
        t.append(origin_ns + int(round(seconds * 1e9)))
    if not t:
        raise SourceError(path, "holds no labels")
    stamps = np.asarray(t, np.int64)
    return Track(stamps, np.asarray(joy)), Track(stamps, np.asarray(vel))


def read_contacts(path: Path, first_ns: int, time_base: str) -> list[tuple[int, str, str]]:
    """(time in the source's ns, foot, event) of a ``time_s, foot, event`` CSV."""
    try:
        text = read_text(path)
    except RecordingFormatError as exc:
        raise SourceError(path, exc.problem + " (map key contacts.pattern)") from None
    reader = csv.DictReader(io.StringIO(text, newline=""))
    header = reader.fieldnames or []
    column = "time_s" if "time_s" in header else "time"
    if not {column, "foot", "event"} <= set(header):
        raise SourceError(path, f"needs columns time_s (or time), foot, event (header: {header})")
    out = []
    for row in reader:
        line = reader.line_num
        try:
            seconds = float(row[column])
        except (TypeError, ValueError):
            raise SourceError(
                path, f"line {line}: {column} {row[column]!r} is not a number"
            ) from None
        foot, event = (row["foot"] or "").strip(), (row["event"] or "").strip()
        if foot not in FEET or event not in CONTACT_EVENTS:
            raise SourceError(
                path,
                f"line {line}: foot must be {'/'.join(FEET)} and event "
                f"{'/'.join(CONTACT_EVENTS)}, got {foot!r}, {event!r}",
            )
        base = first_ns if time_base == "trial" else 0
        out.append((base + int(round(seconds * 1e9)), foot, event))
    return out


def trial_contacts(
    contacts: list[tuple[int, str, str]], t0_ns: int, last_ns: int
) -> tuple[list[FootContact], int]:
    """The contacts within a trial, seconds after its first frame; and how many fell outside."""
    inside = [
        FootContact(round((t - t0_ns) / 1e9, 4), foot, event)
        for t, foot, event in contacts
        if t0_ns <= t <= last_ns
    ]
    inside.sort(key=lambda c: c.time_s)
    return inside, len(contacts) - len(inside)
