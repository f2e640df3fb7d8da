"""Stage → verify → commit: how every export format reaches its final name.

Every file is first written under a temporary name in the output folder (its real suffix
last: ``torch.export`` warns about names not ending in ``.pt2``), reloaded and checked by its
exporter; only when every requested file passed are they renamed to their final names, so a
failed export leaves no model file behind (and never a half-written one). One helper for all
formats: :func:`staged` for a file of its own (int8), :func:`export_formats` for a set of
formats plus their ``contract.json``.
"""

from __future__ import annotations

import json
import os
from collections.abc import Callable, Iterator, Mapping, Sequence
from contextlib import contextmanager
from pathlib import Path
from typing import Any

from walkintent import atomic
from walkintent.atomic import write_json
from walkintent.export.contract import CONTRACT_FILE
from walkintent.export.formats import ALL_FILE_NAMES, FILE_NAMES, onnx_missing

__all__ = ["Staging", "export_formats", "export_record", "staged"]

#: Writes one format to the temporary path it is given and checks it; returns its record.
StageFormat = Callable[[str, Path], dict[str, Any]]


class Staging:
    """Files of one folder written under temporary names, renamed together once all passed."""

    def __init__(self, out: Path) -> None:
        self.out = out
        self.files: list[tuple[Path, Path]] = []  # (temporary, final)

    def temp_for(self, name: str) -> Path:
        """A temporary path for the final file ``name`` of the folder."""
        final = self.out / name
        tmp = atomic.temp_beside(final, keep_suffix=True)
        self.files.append((tmp, final))
        return tmp

    def discard(self) -> None:
        for tmp, _ in self.files:
            tmp.unlink(missing_ok=True)

    def commit(self) -> None:
        """Give every verified temporary file its final name (readable, on disk, renamed)."""
        for tmp, final in self.files:
            os.chmod(tmp, 0o644)
            atomic.fsync_file(tmp)
            os.replace(tmp, final)
        if self.files:
            atomic.fsync_dir(self.out)


@contextmanager
def staged(out: Path) -> Iterator[Staging]:
    """Stage files in ``out``; committed when the block ends, discarded when it raises."""
    staging = Staging(out)
    try:
        yield staging
    except BaseException:
        staging.discard()
        raise
    staging.commit()


def export_formats(
    out: Path | str,
    formats: Sequence[str],
    stage: StageFormat,
    record: Mapping[str, Any],
) -> dict[str, dict[str, Any]]:
    """Stage, verify and commit each format of ``formats`` in ``out``, then its contract.json.

    ``stage(fmt, tmp)`` writes one format to ``tmp``, checks it (raising, with nothing kept,
    when it fails) and returns how. ONNX is ``{"skipped": reason}`` where it cannot be written.
    ``record`` opens ``contract.json``; its ``exports`` are each format's verification.
    """
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    # what a killed export left behind (``.model.<random>.tmp.ts`` ...)
    atomic.remove_stale_temps(
        out, recursive=False, finals=[*ALL_FILE_NAMES.values(), CONTRACT_FILE]
    )
    results: dict[str, dict[str, Any]] = {}
    with staged(out) as staging:
        for fmt in dict.fromkeys(formats):
            if fmt == "onnx" and (reason := onnx_missing()):
                results[fmt] = {"skipped": reason}
                continue
            info = stage(fmt, staging.temp_for(FILE_NAMES[fmt]))
            results[fmt] = {"path": str(out / FILE_NAMES[fmt]), **info}
    write_json(out / CONTRACT_FILE, {**record, "exports": export_record(results, out)})
    return results


def export_record(
    results: Mapping[str, dict[str, Any]], out: Path | None = None
) -> dict[str, dict[str, Any]]:
    """``contract.json``'s ``exports``: each format's verification, its file by name only.

    With ``out``, the records already in ``out``'s contract.json of the formats this export did
    not make are kept while their file is still there (``export --formats torchscript`` must not
    orphan a verified ``model.int8.onnx`` made from the same network).
    """
    record = {
        fmt: ({**r, "path": Path(r["path"]).name} if "path" in r else r)
        for fmt, r in results.items()
    }
    if out is None:
        return record
    try:
        previous = json.loads((out / CONTRACT_FILE).read_text(encoding="utf-8")).get("exports")
    except (OSError, ValueError, AttributeError):
        previous = None
    kept = {
        fmt: r
        for fmt, r in (previous if isinstance(previous, dict) else {}).items()
        if fmt not in record
        and isinstance(r, dict)
        and isinstance(r.get("path"), str)
        and (out / r["path"]).is_file()
    }
    return {**kept, **record}
