"""Write datasets in the trial recording format (``docs/data-format.md``).

Used by the synthetic generator and by labs exporting real recordings from NumPy arrays. A trial
is assembled in ``trials/.NAME.partial-*`` and renamed into place only when every file is
complete, so an interrupted export never leaves a trial that reads as complete.
"""

from __future__ import annotations

import csv
import io
import os
import shutil
import tempfile
from pathlib import Path

import numpy as np

from walkintent import atomic
from walkintent.data import frames as frame_io
from walkintent.data.schema import CLASSES, FORMAT_VERSION, DatasetInfo, TrialData
from walkintent.errors import RecordingFormatError, WalkIntentError

RGB_FORMATS = ("mp4", "png")
DEPTH_FORMATS = ("npz", "png")


def write_dataset_info(root: Path, info: DatasetInfo) -> None:
    """Write ``dataset.json`` and ``participants.csv`` under ``root``."""
    root.mkdir(parents=True, exist_ok=True)
    cam = info.camera
    camera = {
        "fps": cam.fps,
        "width": cam.width,
        "height": cam.height,
        "fx": cam.fx,
        "fy": cam.fy,
        "cx": cam.cx,
        "cy": cam.cy,
        "depth_scale_mm": cam.depth_scale_mm,
    }
    if cam.height_m is not None:
        camera["height_m"] = cam.height_m
    if cam.pitch_deg is not None:
        camera["pitch_deg"] = cam.pitch_deg
    atomic.write_json(
        root / "dataset.json",
        {
            "format_version": FORMAT_VERSION,
            "name": info.name,
            "synthetic": info.synthetic,
            "labels": list(CLASSES),
            "camera": camera,
            "crop_roi": [int(v) for v in info.crop_roi],
        },
    )
    out = io.StringIO()
    table = csv.writer(out, lineterminator="\n")
    table.writerow(["id", "sex", "age", "mass_kg", "height_cm"])
    for p in info.participants:
        table.writerow([p.id, p.sex or "", _num(p.age), _num(p.mass_kg), _num(p.height_cm)])
    atomic.write_text(root / "participants.csv", out.getvalue())


def _num(value: float | None) -> str:
    return "" if value is None else f"{value:g}"


def _check_trial(trial: TrialData) -> None:
    meta, n = trial.meta, trial.meta.n_frames
    name = meta.trial_id
    if trial.rgb.dtype != np.uint8 or trial.rgb.ndim != 4 or trial.rgb.shape[3] != 3:
        raise WalkIntentError(
            f"trial {name}: rgb must be uint8 [T, H, W, 3], got {trial.rgb.shape}"
        )
    if trial.depth.dtype != np.uint16 or trial.depth.shape != trial.rgb.shape[:3]:
        raise WalkIntentError(f"trial {name}: depth must be uint16 [T, H, W] matching rgb")
    for label, values in (("joy", trial.joy), ("vel", trial.vel)):
        if values.shape != (n,) or values.min() < 0 or values.max() >= len(CLASSES):
            raise WalkIntentError(f"trial {name}: {label} must hold {n} class indices 0..3")
    if trial.rgb.shape[0] != n:
        raise WalkIntentError(f"trial {name}: {trial.rgb.shape[0]} frames but n_frames = {n}")
    if trial.silhouette is not None and trial.silhouette.shape != trial.depth.shape:
        raise WalkIntentError(f"trial {name}: silhouette must match depth's shape")
    if not name or "/" in name or name.startswith("."):
        raise WalkIntentError(f"trial id {name!r} cannot be a folder name")


def _trial_json(trial: TrialData, rgb_name: str, depth_name: str) -> dict[str, object]:
    meta = trial.meta
    data: dict[str, object] = {
        "trial_id": meta.trial_id,
        "participant": meta.participant,
        "circuit": {"turn": meta.circuit.turn, "radius": meta.circuit.radius},
        "speed_mps": meta.speed_mps,
        "light": meta.light,
        "n_frames": meta.n_frames,
        "sync_frame": meta.sync_frame,
        "rgb": rgb_name,
        "depth": depth_name,
    }
    if trial.contacts is not None:
        data["contacts"] = "contacts.csv"
    if trial.silhouette is not None:
        data["silhouette"] = "silhouette.npz"
    if meta.true_onsets is not None:
        data["true_onsets"] = {k: int(v) for k, v in meta.true_onsets.items()}
    return data


def _labels_csv(trial: TrialData) -> str:
    lines = ["frame,joy,vel"]
    pairs = zip(trial.joy, trial.vel, strict=True)
    lines += [f"{i},{CLASSES[j]},{CLASSES[v]}" for i, (j, v) in enumerate(pairs)]
    return "\n".join(lines) + "\n"


def _contacts_csv(trial: TrialData) -> str:
    lines = ["time_s,foot,event"]
    lines += [f"{c.time_s:.4f},{c.foot},{c.event}" for c in trial.contacts or []]
    return "\n".join(lines) + "\n"


def write_trial(
    root: Path,
    trial: TrialData,
    *,
    rgb_format: str = "mp4",
    depth_format: str = "npz",
    fps: float = 30.0,
    overwrite: bool = False,
    compresslevel: int = 1,
) -> Path:
    """Write one trial to ``root/trials/<trial_id>`` atomically; return the final folder.

    ``fps`` is the camera rate stamped into the MP4 (the dataset's ``camera.fps``).
    """
    if rgb_format not in RGB_FORMATS or depth_format not in DEPTH_FORMATS:
        raise WalkIntentError(
            f"rgb_format must be one of {RGB_FORMATS} and depth_format one of {DEPTH_FORMATS}"
        )
    _check_trial(trial)
    trials_dir = root / "trials"
    trials_dir.mkdir(parents=True, exist_ok=True)
    final = trials_dir / trial.meta.trial_id
    if final.exists() and not overwrite:
        raise WalkIntentError(f"{final}: trial already exists")
    partial = Path(tempfile.mkdtemp(prefix=f".{trial.meta.trial_id}.partial-", dir=trials_dir))
    try:
        height, width = trial.rgb.shape[1:3]
        if rgb_format == "mp4":
            rgb_name = "rgb.mp4"
            written = frame_io.write_video(partial / rgb_name, trial.rgb, fps, (width, height))
            if written != trial.meta.n_frames:
                raise RecordingFormatError(partial / rgb_name, "not every frame was written")
        else:
            rgb_name = "rgb"
            frame_io.write_png_folder(partial / rgb_name, trial.rgb, depth=False)
        if depth_format == "npz":
            depth_name = "depth.npz"
            frame_io.write_npz_array(partial / depth_name, "depth", trial.depth, compresslevel)
        else:
            depth_name = "depth"
            frame_io.write_png_folder(partial / depth_name, trial.depth, depth=True)
        if trial.silhouette is not None:
            packed = np.packbits(trial.silhouette.astype(bool), axis=-1)
            frame_io.write_npz_array(partial / "silhouette.npz", "silhouette", packed, 6)
        (partial / "labels.csv").write_text(_labels_csv(trial), encoding="utf-8")
        if trial.contacts is not None:
            (partial / "contacts.csv").write_text(_contacts_csv(trial), encoding="utf-8")
        atomic.write_json(partial / "trial.json", _trial_json(trial, rgb_name, depth_name))
        os.chmod(partial, 0o755)
        if final.exists():
            shutil.rmtree(final)
        os.replace(partial, final)
    except BaseException:
        shutil.rmtree(partial, ignore_errors=True)
        raise
    return final
