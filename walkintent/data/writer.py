"""Write datasets in the trial recording format (``docs/data-format.md``).

Used by the synthetic generator and by labs exporting real recordings from NumPy arrays. A trial
is assembled in ``trials/.NAME.partial-*`` and renamed into place only when every file is
complete, so an interrupted export never leaves a trial that reads as complete.

Format 1.1 (``docs/data-format.md``, "Version 1.1") is written only when used:

* a :class:`~walkintent.data.schema.TrialData` with ``rgb_timestamps`` (and optionally
  ``depth_timestamps``) gets ``rgb_timestamps.csv`` / ``depth_timestamps.csv`` (columns
  ``frame,time_s``, float64 seconds since the sync pulse, written to round-trip exactly), named
  in its ``trial.json`` with ``"format_version": "1.1"``;
* a :class:`~walkintent.data.schema.CameraInfo` with ``distortion``, ``depth_registered=False``
  or ``depth_to_colour`` is written into ``dataset.json`` as ``camera.distortion`` /
  ``camera.depth_registered`` / ``camera.depth_to_colour``.

The dataset's ``format_version`` is then ``"1.1"``: :func:`write_dataset_info` writes it when
the camera, ``DatasetInfo.format_version`` or an already written trial needs it, and
:func:`write_trial` raises an existing ``dataset.json`` from 1 to "1.1" when it writes a 1.1
trial, so either order of writing works and a reader that only knows 1.0 refuses the dataset.
Without any of these the files are byte for byte what version 1.0 wrote.
"""

from __future__ import annotations

import csv
import io
import json
import os
import shutil
import tempfile
from collections.abc import Mapping
from pathlib import Path

import numpy as np

from walkintent import atomic
from walkintent.data import frames as frame_io
from walkintent.data.schema import (
    CLASSES,
    DISTORTION_MODELS,
    FORMAT_VERSION,
    FORMAT_VERSION_1_1,
    CameraInfo,
    DatasetInfo,
    TrialData,
)
from walkintent.errors import OutputExistsError, RecordingFormatError, WalkIntentError

RGB_FORMATS = ("mp4", "png")
DEPTH_FORMATS = ("npz", "png")
#: File names of the per-frame timestamps (format 1.1), as ``trial.json`` names them.
TIMESTAMP_FILES = {
    "rgb_timestamps": "rgb_timestamps.csv",
    "depth_timestamps": "depth_timestamps.csv",
}


def _written_trials_need_v1_1(root: Path) -> bool:
    """Whether a trial already under ``root/trials`` declares format 1.1."""
    for path in (root / "trials").glob("*/trial.json"):
        if path.parent.name.startswith("."):
            continue
        try:
            if '"format_version"' in path.read_text(encoding="utf-8"):
                return True
        except OSError:
            continue
    return False


def _check_camera(cam: CameraInfo) -> None:
    if cam.distortion is not None:
        model, coefficients = cam.distortion.model, cam.distortion.coefficients
        if model not in DISTORTION_MODELS:
            raise WalkIntentError(
                f"unknown distortion model {model!r} (expected one of {list(DISTORTION_MODELS)})"
            )
        if len(coefficients) != DISTORTION_MODELS[model] or not np.isfinite(coefficients).all():
            raise WalkIntentError(
                f"distortion model {model!r} takes {DISTORTION_MODELS[model]} finite "
                f"coefficients, got {list(coefficients)}"
            )
    if cam.depth_to_colour is not None:
        matrix = np.asarray(cam.depth_to_colour, dtype=np.float64)
        if matrix.shape != (4, 4) or not np.isfinite(matrix).all():
            raise WalkIntentError("depth_to_colour must be a finite 4x4 matrix")


def _camera_json(cam: CameraInfo, v1_1: bool) -> dict[str, object]:
    camera: dict[str, object] = {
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
    if v1_1:
        camera["depth_registered"] = cam.depth_registered
    if cam.distortion is not None:
        camera["distortion"] = {
            "model": cam.distortion.model,
            "coefficients": [float(c) for c in cam.distortion.coefficients],
        }
    if cam.depth_to_colour is not None:
        camera["depth_to_colour"] = [[float(v) for v in row] for row in cam.depth_to_colour]
    return camera


def prepare_output(out_dir: Path, force: bool) -> None:
    """An empty ``out_dir`` for a new dataset (``synth``, ``import``); a non-empty one is refused
    unless ``force`` (then emptied)."""
    if out_dir.exists() and not out_dir.is_dir():
        raise OutputExistsError(f"{out_dir} exists and is not a folder")
    if out_dir.is_dir() and any(out_dir.iterdir()):
        if not force:
            raise OutputExistsError(f"{out_dir} is not empty (use --force to replace its contents)")
        for child in out_dir.iterdir():
            if child.is_dir() and not child.is_symlink():
                shutil.rmtree(child)
            else:
                child.unlink()
    out_dir.mkdir(parents=True, exist_ok=True)


def write_dataset_info(root: Path, info: DatasetInfo) -> None:
    """Write ``dataset.json`` and ``participants.csv`` under ``root``.

    ``format_version`` is "1.1" when the camera uses a 1.1 feature, ``info.format_version`` is
    "1.1", or a trial already written under ``root`` is a 1.1 trial; else 1, as version 1.0.
    """
    root.mkdir(parents=True, exist_ok=True)
    cam = info.camera
    _check_camera(cam)
    v1_1 = (
        cam.uses_v1_1()
        or info.format_version == FORMAT_VERSION_1_1
        or _written_trials_need_v1_1(root)
    )
    camera = _camera_json(cam, v1_1)
    atomic.write_json(
        root / "dataset.json",
        {
            "format_version": FORMAT_VERSION_1_1 if v1_1 else FORMAT_VERSION,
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


def _check_timestamps(name: str, label: str, values: np.ndarray, count: int) -> None:
    values = np.asarray(values)
    if values.shape != (count,) or not np.issubdtype(values.dtype, np.floating):
        raise WalkIntentError(
            f"trial {name}: {label} must be float64 [{count}], got {values.dtype} {values.shape}"
        )
    if not np.isfinite(values).all():
        raise WalkIntentError(f"trial {name}: {label} must be finite")
    if count > 1 and not (np.diff(values) > 0).all():
        raise WalkIntentError(f"trial {name}: {label} must be strictly increasing")


def _check_trial(trial: TrialData) -> None:
    meta, n = trial.meta, trial.meta.n_frames
    name = meta.trial_id
    if trial.rgb.dtype != np.uint8 or trial.rgb.ndim != 4 or trial.rgb.shape[3] != 3:
        raise WalkIntentError(
            f"trial {name}: rgb must be uint8 [T, H, W, 3], got {trial.rgb.shape}"
        )
    n_depth = n if trial.depth_timestamps is None else len(trial.depth_timestamps)
    if (
        trial.depth.dtype != np.uint16
        or trial.depth.ndim != 3
        or trial.depth.shape[1:] != trial.rgb.shape[1:3]
        or trial.depth.shape[0] != n_depth
    ):
        raise WalkIntentError(
            f"trial {name}: depth must be uint16 [{n_depth}, H, W] matching rgb's frame size, "
            f"got {trial.depth.dtype} {trial.depth.shape}"
        )
    for label, values in (("joy", trial.joy), ("vel", trial.vel)):
        if values.shape != (n,) or values.min() < 0 or values.max() >= len(CLASSES):
            raise WalkIntentError(f"trial {name}: {label} must hold {n} class indices 0..3")
    if trial.rgb.shape[0] != n:
        raise WalkIntentError(f"trial {name}: {trial.rgb.shape[0]} frames but n_frames = {n}")
    if trial.silhouette is not None and trial.silhouette.shape != trial.rgb.shape[:3]:
        raise WalkIntentError(f"trial {name}: silhouette must match rgb's [T, H, W]")
    if trial.rgb_timestamps is not None:
        _check_timestamps(name, "rgb_timestamps", trial.rgb_timestamps, n)
    if trial.depth_timestamps is not None:
        if trial.rgb_timestamps is None:
            raise WalkIntentError(f"trial {name}: depth_timestamps need rgb_timestamps")
        _check_timestamps(name, "depth_timestamps", trial.depth_timestamps, n_depth)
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
    if trial.uses_v1_1():
        data["format_version"] = FORMAT_VERSION_1_1
        for key, file in TIMESTAMP_FILES.items():
            if getattr(trial, key) is not None:
                data[key] = file
    if meta.true_onsets is not None:
        data["true_onsets"] = {k: int(v) for k, v in meta.true_onsets.items()}
    return data


def _labels_csv(trial: TrialData) -> str:
    lines = ["frame,joy,vel"]
    pairs = zip(trial.joy, trial.vel, strict=True)
    lines += [f"{i},{CLASSES[j]},{CLASSES[v]}" for i, (j, v) in enumerate(pairs)]
    return "\n".join(lines) + "\n"


def timestamps_csv(times: np.ndarray) -> str:
    """``frame,time_s`` rows; ``repr`` of each float64, so reading gives back the same bits."""
    lines = ["frame,time_s"]
    lines += [f"{i},{float(t)!r}" for i, t in enumerate(np.asarray(times, dtype=np.float64))]
    return "\n".join(lines) + "\n"


def _raise_dataset_version(root: Path) -> None:
    """Set an existing ``dataset.json``'s ``format_version`` to "1.1" (a 1.1 trial was written)."""
    path = root / "dataset.json"
    if not path.is_file():
        return
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError) as exc:
        raise RecordingFormatError(
            path, f"cannot be read to raise its format_version ({exc})"
        ) from None
    if isinstance(data, dict) and data.get("format_version") in (FORMAT_VERSION, "1.0"):
        data["format_version"] = FORMAT_VERSION_1_1
        atomic.write_json(path, data)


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
    extra_files: Mapping[str, bytes] | None = None,
) -> Path:
    """Write one trial to ``root/trials/<trial_id>`` atomically; return the final folder.

    ``fps`` is the camera rate stamped into the MP4 (the dataset's ``camera.fps``; with
    timestamps it is only the player's nominal rate, the timestamps are the truth).  A trial
    with ``rgb_timestamps`` / ``depth_timestamps`` is written as format 1.1 (module docstring)
    and raises ``root/dataset.json`` to "1.1" if it is already there.  Raises WalkIntentError
    naming the trial when an array has the wrong type, shape or count, or a timestamp array is
    not finite and strictly increasing.

    ``extra_files`` maps paths relative to the trial folder (``truth/kinematics.npz``) to their
    bytes, written inside the same atomic step (the generator's ground truth).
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
        for key, file in TIMESTAMP_FILES.items():
            times = getattr(trial, key)
            if times is not None:
                (partial / file).write_text(timestamps_csv(times), encoding="utf-8")
        for relative, data in (extra_files or {}).items():
            target = partial / relative
            target.parent.mkdir(parents=True, exist_ok=True)
            os.chmod(target.parent, 0o755)
            target.write_bytes(data)
        atomic.write_json(partial / "trial.json", _trial_json(trial, rgb_name, depth_name))
        os.chmod(partial, 0o755)
        if final.exists():
            shutil.rmtree(final)
        os.replace(partial, final)
    except BaseException:
        shutil.rmtree(partial, ignore_errors=True)
        raise
    if trial.uses_v1_1():
        _raise_dataset_version(root)
    return final
