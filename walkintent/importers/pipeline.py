"""Import recordings (bags or videos) into a dataset of the trial format, trial by trial.

Everything that can be checked before writing is (the map, the trials' metadata, the
participants), so a typo never leaves half a dataset. Then each source is read once, cut into
its trials, synchronised by stamp and written with :func:`walkintent.data.writer.write_trial`,
which assembles each trial in a hidden folder and renames it into place; ``dataset.json`` is
written last, so an interrupted import never looks like a complete dataset (as ``synth``).
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from walkintent.data.format import read_participants
from walkintent.data.schema import (
    CLASSES,
    DISTORTION_MODELS,
    CameraInfo,
    Circuit,
    DatasetInfo,
    Distortion,
    Participant,
    TrialData,
    TrialMeta,
)
from walkintent.data.writer import prepare_output, write_dataset_info, write_trial
from walkintent.errors import OutputExistsError
from walkintent.importers import labels as label_rules
from walkintent.importers.errors import SourceError
from walkintent.importers.mapping import ImportMap
from walkintent.importers.recording import Intrinsics, Recording, Track
from walkintent.importers.resume import (
    ImportRecords,
    TrialRecord,
    clean_partials,
    map_digest,
)
from walkintent.importers.resume import trial_folders as resume_trials
from walkintent.importers.sync import dropped_frames, match_depth, nominal_fps
from walkintent.importers.trials import (
    TrialSpec,
    beside,
    read_contacts,
    read_label_file,
    trial_contacts,
    trial_specs,
)

#: ``reader(source, map, progress)`` with ``progress(frames read, frames in the source)``
Reader = Callable[[Path, ImportMap, Callable[[int, int], None] | None], Recording]


@dataclass
class TrialReport:
    """What one imported trial holds: the summary table's row."""

    trial_id: str
    source: str
    frames: int
    duration_s: float
    rate_hz: float
    gaps: int  # gaps in the colour stream longer than drop_factor nominal periods
    dropped: int  # frames the camera never delivered (missing in those gaps)
    unmatched: int  # colour frames delivered but left out for want of a depth frame
    joy: dict[str, int]
    vel: dict[str, int]
    contacts: int | None = None
    contacts_outside: int = 0
    #: the trial was complete and matched its source and map: kept from an earlier import
    kept: bool = False


@dataclass
class ImportReport:
    out_dir: Path
    fps: float
    trials: list[TrialReport] = field(default_factory=list)
    seconds: float = 0.0

    @property
    def kept(self) -> int:
        """Trials kept from an earlier import (``--resume``)."""
        return sum(t.kept for t in self.trials)

    @property
    def frames(self) -> int:
        return sum(t.frames for t in self.trials)

    def to_dict(self) -> dict[str, object]:
        return {
            "out_dir": str(self.out_dir),
            "fps": self.fps,
            "frames": self.frames,
            "seconds": self.seconds,
            "kept": self.kept,
            "trials": [dataclasses.asdict(t) for t in self.trials],
        }


def _participants(imap: ImportMap, specs: list[TrialSpec]) -> tuple[Participant, ...]:
    ids = sorted({s.participant for s in specs})
    if imap.participants is None:
        return tuple(Participant(i) for i in ids)

    people = read_participants(imap.participants)
    known = {p.id for p in people}
    for spec in specs:
        if spec.participant not in known:
            raise SourceError(
                spec.source, f"participant {spec.participant} is not in {imap.participants}"
            )
    return people


def _camera(rec: Recording, imap: ImportMap, fps: float) -> CameraInfo:
    height, width = rec.colour[0].shape[:2]
    lens = rec.intrinsics
    if lens is None and imap.camera.intrinsics is not None:  # no camera info: the map's lens
        fx, fy, cx, cy = imap.camera.intrinsics
        lens = Intrinsics(width, height, fx, fy, cx, cy)
    if lens is None:
        raise SourceError(
            rec.source, "no camera intrinsics: map topics.camera_info or give camera.intrinsics"
        )
    values: dict[str, object] = {
        "fps": fps,
        "width": width,
        "height": height,
        "fx": lens.fx,
        "fy": lens.fy,
        "cx": lens.cx,
        "cy": lens.cy,
        "depth_scale_mm": rec.depth_scale_mm,
        "height_m": imap.camera.height_m,
        "pitch_deg": imap.camera.pitch_deg,
    }
    values["distortion"] = _distortion(lens, rec)
    return CameraInfo(**values)  # type: ignore[arg-type]


def _distortion(lens: Intrinsics, rec: Recording) -> Distortion | None:
    """The lens's distortion (format 1.1), None when it has none (all coefficients zero)."""
    coefficients = tuple(float(c) for c in lens.distortion)
    if not coefficients or not any(coefficients):
        return None
    model = lens.distortion_model or "plumb_bob"
    if DISTORTION_MODELS.get(model) != len(coefficients):
        raise SourceError(
            rec.source,
            f"distortion model {model!r} with {len(coefficients)} coefficients is not one the "
            f"format knows ({', '.join(f'{k}: {n}' for k, n in DISTORTION_MODELS.items())})",
            rec.topics.get("camera_info"),
        )
    return Distortion(model, coefficients)


def _same_camera(a: CameraInfo, b: CameraInfo) -> bool:
    numbers = ("fps", "width", "height", "fx", "fy", "cx", "cy", "depth_scale_mm")
    return all(
        abs(float(getattr(a, k)) - float(getattr(b, k))) <= 1e-6 * max(1.0, abs(getattr(a, k)))
        for k in numbers
    )


def _tracks(rec: Recording, spec: TrialSpec, imap: ImportMap) -> tuple[Track, Track]:
    joy, vel = rec.joy, rec.vel
    if joy is not None and vel is not None:
        return joy, vel
    if imap.labels_file is None:
        missing = "joystick" if joy is None else "velocity"
        raise SourceError(
            rec.source,
            f"no labels: the map names no {missing} topic (topics.{missing}) and no labels.file",
        )
    file_joy, file_vel = read_label_file(
        beside(rec.source, imap.labels_file, spec.trial_id), int(rec.colour_t[0])
    )
    return joy or file_joy, vel or file_vel


def build_trial(
    rec: Recording, spec: TrialSpec, imap: ImportMap, fps: float
) -> tuple[TrialData, TrialReport]:
    """Cut, synchronise and label one trial of a recording."""
    origin = int(rec.colour_t[0])
    lo = origin + (0 if spec.start_s is None else int(round(spec.start_s * 1e9)))
    hi = None if spec.end_s is None else origin + int(round(spec.end_s * 1e9))
    span = np.flatnonzero((rec.colour_t >= lo) & (True if hi is None else rec.colour_t <= hi))
    if span.size == 0:
        raise SourceError(rec.source, f"trial {spec.trial_id}: no colour frame between its times")
    max_offset = (imap.sync.max_offset_s or 0.5 / fps) * 1e9
    matched = match_depth(rec.colour_t[span], rec.depth_t, max_offset)
    if matched.colour.size < 2:
        raise SourceError(
            rec.source,
            f"trial {spec.trial_id}: colour and depth stamps never match (within "
            f"{max_offset / 1e6:.1f} ms; set sync.max_offset_s)",
            rec.topics.get("depth"),
        )
    idx = span[matched.colour]
    stamps = rec.colour_t[idx]
    t0 = int(stamps[0])
    joy_track, vel_track = _tracks(rec, spec, imap)
    joy, vel = joy_track.at(stamps), vel_track.at(stamps)
    for name, values, role in (("JOY", joy, "joystick"), ("VEL", vel, "velocity")):
        if np.unique(values).size == 1:
            raise SourceError(
                rec.source,
                f"trial {spec.trial_id}: {name} labels never change (all "
                f"{CLASSES[int(values[0])]}): check labels.{name.lower()} in {imap}",
                rec.topics.get(role, imap.labels_file),
            )
    # drops are the camera's (gaps in the colour stream over the trial's span), apart from the
    # colour frames delivered without depth (``unmatched``), so the two columns add up
    gaps, dropped = dropped_frames(rec.colour_t[span], fps, imap.sync.drop_factor)
    meta = TrialMeta(
        trial_id=spec.trial_id,
        participant=spec.participant,
        circuit=Circuit(spec.turn, spec.radius),
        speed_mps=spec.speed_mps,
        light=spec.light,
        n_frames=int(idx.size),
        sync_frame=0,
    )
    contacts = None
    outside = 0
    if imap.contacts is not None:
        path = beside(rec.source, imap.contacts.pattern, spec.trial_id)
        raw = read_contacts(path, origin, imap.contacts.time_base)
        contacts, outside = trial_contacts(raw, t0, int(stamps[-1]))
    values = {
        "meta": meta,
        "rgb": np.stack([rec.colour[i] for i in idx]),
        "depth": np.stack([rec.depth[j] for j in matched.depth]),
        "joy": joy,
        "vel": vel,
        "contacts": contacts,
    }
    values["rgb_timestamps"] = (stamps - t0) / 1e9
    values["depth_timestamps"] = (rec.depth_t[matched.depth] - t0) / 1e9
    duration = (int(stamps[-1]) - t0) / 1e9
    report = TrialReport(
        trial_id=spec.trial_id,
        source=rec.source.name,
        frames=int(idx.size),
        duration_s=duration,
        rate_hz=(idx.size - 1) / duration if duration > 0 else 0.0,
        gaps=gaps,
        dropped=dropped,
        unmatched=matched.unmatched,
        joy=label_rules.counts(joy),
        vel=label_rules.counts(vel),
        contacts=None if contacts is None else len(contacts),
        contacts_outside=outside,
    )
    return TrialData(**values), report  # type: ignore[arg-type]


def _roi(imap: ImportMap, camera: CameraInfo, source: Path) -> tuple[int, int, int, int]:
    roi = imap.camera.crop_roi or (0, 0, camera.width, camera.height)
    x, y, w, h = roi
    if x + w > camera.width or y + h > camera.height:
        raise SourceError(
            source,
            f"camera.crop_roi {list(roi)} of {imap} does not fit the "
            f"{camera.width}x{camera.height} frames",
        )
    return roi


def _prepare(
    out_dir: Path,
    records: ImportRecords,
    specs: list[TrialSpec],
    sources: list[Path],
    digest: str,
    rgb_format: str,
    force: bool,
    resume: bool | None,
) -> dict[str, TrialRecord]:
    """Make ``out_dir`` ready and return the complete, matching trials to keep (by id)."""
    non_empty = out_dir.is_dir() and any(out_dir.iterdir())
    if force or not non_empty or resume is False:
        prepare_output(out_dir, force)  # refuses a non-empty folder without force
        return {}
    if not records.exists():
        raise OutputExistsError(
            f"{out_dir} is not empty and holds no earlier import (use --force to replace its "
            "contents)"
        )
    if resume is None and not records.same_import(digest, sources):
        raise OutputExistsError(
            f"{out_dir} holds an import of other sources or another map (use --resume to keep "
            "its trials that still match their source and map, or --force to replace it)"
        )
    wanted = {s.trial_id for s in specs}
    strangers = [t for t in resume_trials(out_dir) if t not in wanted]
    if strangers:
        more = f" and {len(strangers) - 3} more" if len(strangers) > 3 else ""
        raise OutputExistsError(
            f"{out_dir} holds trials that none of the sources gives ({', '.join(strangers[:3])}"
            f"{more}): give their sources too, or use --force to replace the folder"
        )
    (out_dir / "dataset.json").unlink(missing_ok=True)  # written last again
    clean_partials(out_dir)
    kept = {}
    for spec in specs:
        record = records.complete(spec, digest, rgb_format)
        if record is not None:
            kept[spec.trial_id] = record
    return kept


def import_sources(
    sources: list[Path],
    out_dir: Path,
    imap: ImportMap,
    reader: Reader,
    *,
    force: bool = False,
    resume: bool | None = None,
    rgb_format: str = "mp4",
    progress: bool = True,
) -> ImportReport:
    """Import every source into a new dataset at ``out_dir``; returns the per-trial report.

    ``resume``: keep the trials of an earlier import into ``out_dir`` that are complete and
    match their source and this map, and import the rest (:mod:`walkintent.importers.resume`);
    None (the default) resumes when ``out_dir`` holds an earlier import of the same sources and
    map, and refuses any other non-empty ``out_dir``; False always refuses one.  ``force``
    empties ``out_dir`` first.
    """
    start = time.perf_counter()
    specs = trial_specs(sources, imap)
    people = _participants(imap, specs)
    digest = map_digest(imap)
    records = ImportRecords(out_dir)
    kept = _prepare(out_dir, records, specs, sources, digest, rgb_format, force, resume)
    records.start(digest, sources)
    camera: CameraInfo | None = None
    report = ImportReport(out_dir=out_dir, fps=0.0)
    for record in kept.values():  # the kept trials' camera: one dataset has one camera
        camera = camera or record.camera_info()
    bar = None
    if progress:
        from rich.progress import Progress

        bar = Progress(transient=False)
        bar.start()
        task = bar.add_task("importing", total=len(specs))
        frames_task = bar.add_task("frames", total=None)
    try:
        for source in dict.fromkeys(s.source for s in specs):
            todo = [s for s in specs if s.source == source and s.trial_id not in kept]
            for spec in (s for s in specs if s.source == source and s.trial_id in kept):
                report.trials.append(TrialReport(**{**kept[spec.trial_id].row, "kept": True}))
                if bar is not None:
                    bar.advance(task)
            if not todo:  # every trial of this source is complete: the source is not read
                continue
            if bar is not None:
                bar.update(task, description=f"reading {source.name}")
                bar.reset(frames_task, total=None, description=f"frames of {source.name}")

                def on_frame(done: int, total: int) -> None:
                    bar.update(frames_task, completed=done, total=total)  # type: ignore[union-attr]

            rec = reader(source, imap, on_frame if bar is not None else None)
            fps = nominal_fps(rec.colour_t, imap.camera.fps)
            this_camera = _camera(rec, imap, fps)
            if camera is None:
                camera = this_camera
            elif not _same_camera(camera, this_camera):
                raise SourceError(
                    source,
                    f"its camera ({this_camera.width}x{this_camera.height}, {fps:g} fps, "
                    f"fx {this_camera.fx:.2f}, depth scale {this_camera.depth_scale_mm:g} mm) "
                    "differs from the first source's: one dataset has one camera",
                )
            for spec in todo:
                if bar is not None:
                    bar.update(task, description=f"writing {spec.trial_id}")
                trial, row = build_trial(rec, spec, imap, fps)
                records.forget(spec.trial_id)  # a trial being rewritten has no valid record
                write_trial(out_dir, trial, rgb_format=rgb_format, fps=fps, overwrite=True)
                records.write(spec, digest, rgb_format, this_camera, row)
                report.trials.append(row)
                if bar is not None:
                    bar.advance(task)
            del rec
    finally:
        if bar is not None:
            bar.stop()
    assert camera is not None
    info = DatasetInfo(
        name=imap.name,
        camera=camera,
        crop_roi=_roi(imap, camera, sources[0]),
        participants=people,
        synthetic=False,
    )
    write_dataset_info(out_dir, info)
    report.fps = camera.fps
    report.seconds = time.perf_counter() - start
    return report
