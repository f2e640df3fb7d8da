"""What ``walkintent import`` calls: one function per command, and the tables it prints.

A facade, as :mod:`walkintent.data.api` is for datasets, so that the CLI imports one module per
command (:mod:`walkintent_cli.importer` imports it inside each command, for ``--help`` speed).
"""

from __future__ import annotations

from pathlib import Path

from walkintent.errors import OutputExistsError
from walkintent.importers.bags import is_bag, read_bag, topic_rows
from walkintent.importers.mapping import load_map
from walkintent.importers.pipeline import ImportReport, Reader, import_sources
from walkintent.importers.summary import print_uncut, topics_table, trials_table
from walkintent.importers.video import VIDEO_SUFFIXES, read_video_source

__all__ = [
    "READERS",
    "import_recordings",
    "print_uncut",
    "topic_rows",
    "topics_table",
    "trials_table",
]

#: The source kinds ``walkintent import`` takes, and the reader of each.
READERS: dict[str, Reader] = {"bag": read_bag, "video": read_video_source}


def is_recording(path: Path) -> bool:
    """A bag or a video: never an output folder (``--force`` would empty it)."""
    return is_bag(path) or path.suffix.lower() in VIDEO_SUFFIXES


def import_recordings(
    kind: str,
    sources: list[Path],
    out_dir: Path,
    map_name: str | Path,
    *,
    force: bool = False,
    resume: bool | None = None,
    rgb_format: str = "mp4",
    progress: bool = True,
) -> ImportReport:
    """Import ``sources`` of ``kind`` (a key of :data:`READERS`) into a dataset at ``out_dir``
    with the mapping file or shipped map ``map_name``; :func:`import_sources` says how
    ``force`` and ``resume`` treat an existing ``out_dir``."""
    if kind not in READERS:
        raise ValueError(f"unknown source kind {kind!r}: one of {', '.join(READERS)}")
    if is_recording(out_dir):
        raise OutputExistsError(
            f"{out_dir} is a recording, not an output folder (give OUT_DIR last)"
        )
    return import_sources(
        sources,
        out_dir,
        load_map(map_name),
        READERS[kind],
        force=force,
        resume=resume,
        rgb_format=rgb_format,
        progress=progress,
    )
