"""Per-trial summary of the depth masks of a dataset: kept / repaired / rejected frames and,
where the dataset has rendered silhouettes (synthetic data), the mean IoU against them.

Frames are processed at ``target_fps`` (15 Hz by default: every second camera frame, the rate
the models see), which halves the time and gives the same statistics.  The IoU of a frame is
``|depth ∩ silhouette| / |depth ∪ silhouette|`` (1 when both are empty); it is averaged over the
frames that were *not* rejected (a rejected frame has no mask to compare).  The totals' IoU is
the mean over all those frames of all trials.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import torch

from walkintent.data.api import load_recordings
from walkintent.data.format import TrialRecording
from walkintent.data.sequences import downsample_indices
from walkintent.masks.depth import DepthMaskConfig
from walkintent.masks.quality import STATUS_NAMES, QualityConfig
from walkintent.masks.source import DEFAULT_DEPTH, DEFAULT_QUALITY, trial_depth_masks
from walkintent.metrics.functional.segmentation import iou_score


def frame_iou(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Per-frame IoU of bool ``[N, H, W]`` masks (1 where both are empty).

    The segmentation metric's functional core, so the mask report and the UNET's IoU agree.
    """
    scores = iou_score(torch.from_numpy(a), torch.from_numpy(b), average="none")
    return scores.double().numpy()


def trial_row(
    trial: TrialRecording,
    target_fps: float = 15.0,
    depth_config: DepthMaskConfig = DEFAULT_DEPTH,
    quality_config: QualityConfig = DEFAULT_QUALITY,
) -> tuple[dict[str, Any], np.ndarray]:
    """One trial's row and the IoU of its non-rejected frames (empty without silhouettes)."""
    idx = downsample_indices(trial.meta.n_frames, trial.fps, target_fps, where=trial.dataset_file)
    result = trial_depth_masks(trial, idx, depth_config, quality_config)
    row: dict[str, Any] = {
        "trial_id": trial.trial_id,
        "light": trial.meta.light,
        "frames": len(idx),
        **result.counts(),
    }
    ious = np.zeros(0)
    sil = trial.read_silhouette(idx.tolist())
    if sil is not None:
        ok = ~result.rejected
        ious = frame_iou(result.masks[ok], sil[ok])
    row["iou_vs_silhouette"] = float(ious.mean()) if ious.size else None
    return row, ious


def mask_report(
    trials: Sequence[TrialRecording],
    target_fps: float = 15.0,
    depth_config: DepthMaskConfig = DEFAULT_DEPTH,
    quality_config: QualityConfig = DEFAULT_QUALITY,
    progress: Iterable[TrialRecording] | None = None,
) -> dict[str, Any]:
    """``{"totals": {kept, repaired, rejected, iou_vs_silhouette}, "trials": [rows]}``.

    ``progress``: an iterable over ``trials`` to drive instead (e.g. a progress bar's).
    """
    rows, all_ious = [], []
    for trial in trials if progress is None else progress:
        row, ious = trial_row(trial, target_fps, depth_config, quality_config)
        rows.append(row)
        all_ious.append(ious)
    ious = np.concatenate(all_ious) if all_ious else np.zeros(0)
    totals: dict[str, Any] = {name: sum(r[name] for r in rows) for name in STATUS_NAMES}
    totals["iou_vs_silhouette"] = float(ious.mean()) if ious.size else None
    return {"totals": totals, "trials": rows}


def dataset_mask_report(
    data_dir: str | Path | None,
    *,
    fps: float = 15.0,
    load_progress: bool = True,
    progress: Callable[[Sequence[TrialRecording]], Iterable[TrialRecording]] | None = None,
) -> tuple[Path, dict[str, Any]]:
    """``walkintent masks`` in one call: open ``data_dir`` (None: the default synthetic dataset,
    generated on first use) and :func:`mask_report` its trials at ``fps`` (at most the camera's).
    Returns the dataset's root and the report.

    ``progress``: wraps the trials to drive (a progress bar)."""
    recordings = load_recordings(data_dir, progress=load_progress)
    trials = recordings.trials
    result = mask_report(
        trials,
        target_fps=min(fps, recordings.info.camera.fps),
        progress=None if progress is None else progress(trials),
    )
    return recordings.root, result
