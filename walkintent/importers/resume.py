"""Resumable imports: what an earlier import of the same sources and map already wrote.

A batch import that fails on its last bag, or is killed, keeps its complete trials (each is
renamed into place only when written). To continue it, every import keeps a hidden record in
``OUT_DIR/.walkintent-import/`` (readers ignore folders starting with ``.``):

* ``import.json``: the map's digest and the sources' names, written before the first trial;
* ``trials/<trial_id>.json``: one per trial, written after the trial folder was renamed into
  place: the trial's source (name and digest: size and modification time of each file), its
  metadata spec, the map's digest, the RGB format, the camera and the summary row.

A trial is **complete and matching** when its folder and ``trial.json`` exist and its record
matches the source, the spec, the map and the RGB format of this import; such trials are
skipped, every other one is (re)imported.  ``dataset.json`` is removed before the first trial
is written and written last, as in a fresh import, so an interrupted resume never looks
complete either.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import shutil
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from walkintent import atomic
from walkintent.data.schema import CameraInfo, Distortion
from walkintent.importers.mapping import ImportMap
from walkintent.importers.trials import TrialSpec

RECORD_DIR = ".walkintent-import"
RECORD_VERSION = 1


def _jsonable(value: Any) -> Any:
    if isinstance(value, Path):
        return str(value)
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        return {f.name: _jsonable(getattr(value, f.name)) for f in dataclasses.fields(value)}
    if isinstance(value, dict):
        return {str(k): _jsonable(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_jsonable(v) for v in value]
    return value


def map_digest(imap: ImportMap) -> str:
    """The map's content (not where it was read from, nor how errors name it), hashed."""
    data = _jsonable(imap)
    data.pop("path", None)
    data.pop("label", None)
    text = json.dumps(data, sort_keys=True, separators=(",", ":"), default=str)
    return hashlib.sha256(text.encode()).hexdigest()


def source_digest(source: Path) -> list[list[Any]]:
    """Name, size and modification time (ns) of the source's file, or of every file of a
    ROS 2 bag folder: a re-recorded or edited bag no longer matches its record."""
    files = [source] if source.is_file() else sorted(p for p in source.rglob("*") if p.is_file())
    out = []
    for path in files:
        stat = path.stat()
        out.append([path.name if path == source else str(path.relative_to(source)),
                    stat.st_size, stat.st_mtime_ns])  # fmt: skip
    return out


def spec_record(spec: TrialSpec) -> dict[str, Any]:
    data = _jsonable(spec)
    data["source"] = spec.source.name
    return data


@dataclass(frozen=True)
class TrialRecord:
    """What the record of one imported trial holds (module docstring)."""

    trial_id: str
    source: str
    source_digest: list[list[Any]]
    spec: dict[str, Any]
    map: str
    rgb_format: str
    camera: dict[str, Any]
    row: dict[str, Any]

    def camera_info(self) -> CameraInfo:
        values = dict(self.camera)
        distortion = values.get("distortion")
        if distortion is not None:
            values["distortion"] = Distortion(
                distortion["model"], tuple(distortion["coefficients"])
            )
        matrix = values.get("depth_to_colour")
        if matrix is not None:
            values["depth_to_colour"] = tuple(tuple(row) for row in matrix)
        return CameraInfo(**values)


class ImportRecords:
    """The records of ``OUT_DIR`` (module docstring)."""

    def __init__(self, out_dir: Path) -> None:
        self.out_dir = out_dir
        self.folder = out_dir / RECORD_DIR

    def exists(self) -> bool:
        return (self.folder / "import.json").is_file()

    def header(self) -> dict[str, Any] | None:
        try:
            data = json.loads((self.folder / "import.json").read_text(encoding="utf-8"))
        except (OSError, ValueError):
            return None
        return data if isinstance(data, dict) else None

    def same_import(self, digest: str, sources: list[Path]) -> bool:
        """Whether the earlier import was of the same sources (names) and the same map."""
        header = self.header()
        return (
            header is not None
            and header.get("map") == digest
            and sorted(header.get("sources", [])) == sorted(s.name for s in sources)
        )

    def start(self, digest: str, sources: list[Path]) -> None:
        (self.folder / "trials").mkdir(parents=True, exist_ok=True)
        atomic.write_json(
            self.folder / "import.json",
            {"version": RECORD_VERSION, "map": digest, "sources": [s.name for s in sources]},
        )

    def _path(self, trial_id: str) -> Path:
        return self.folder / "trials" / f"{trial_id}.json"

    def read(self, trial_id: str) -> TrialRecord | None:
        try:
            data = json.loads(self._path(trial_id).read_text(encoding="utf-8"))
            return TrialRecord(**{f.name: data[f.name] for f in dataclasses.fields(TrialRecord)})
        except (OSError, ValueError, KeyError, TypeError):
            return None

    def write(
        self,
        spec: TrialSpec,
        digest: str,
        rgb_format: str,
        camera: CameraInfo,
        row: Any,
    ) -> None:
        record = TrialRecord(
            trial_id=spec.trial_id,
            source=spec.source.name,
            source_digest=source_digest(spec.source),
            spec=spec_record(spec),
            map=digest,
            rgb_format=rgb_format,
            camera=_jsonable(camera),
            row=_jsonable(row),
        )
        atomic.write_json(self._path(spec.trial_id), dataclasses.asdict(record))

    def complete(self, spec: TrialSpec, digest: str, rgb_format: str) -> TrialRecord | None:
        """The trial's record when the trial is complete and matches this import, else None."""
        if not (self.out_dir / "trials" / spec.trial_id / "trial.json").is_file():
            return None
        record = self.read(spec.trial_id)
        if record is None:
            return None
        same = (
            record.map == digest
            and record.rgb_format == rgb_format
            and record.spec == json.loads(json.dumps(spec_record(spec)))
            and record.source_digest == json.loads(json.dumps(source_digest(spec.source)))
        )
        return record if same else None

    def forget(self, trial_id: str) -> None:
        self._path(trial_id).unlink(missing_ok=True)


def clean_partials(out_dir: Path) -> None:
    """Remove the hidden ``.NAME.partial-*`` folders an interrupted write left in ``trials/``."""
    trials = out_dir / "trials"
    if trials.is_dir():
        for child in trials.iterdir():
            if child.name.startswith(".") and ".partial-" in child.name and child.is_dir():
                shutil.rmtree(child)


def trial_folders(out_dir: Path) -> list[str]:
    trials = out_dir / "trials"
    if not trials.is_dir():
        return []
    return sorted(c.name for c in trials.iterdir() if c.is_dir() and not c.name.startswith("."))
