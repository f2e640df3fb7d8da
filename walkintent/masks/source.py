"""Depth masks of a trial's frames: the ``"depth"`` mask source.

:func:`trial_depth_masks` returns the repaired masks and each frame's status; the mask source
(:func:`read_depth_masks`) returns the masks with rejected frames all False, and
:func:`rejected_frames` tells which camera frames were rejected, so a consumer can leave those
windows out instead of training on or scoring against an empty mask.
"""

from __future__ import annotations

from dataclasses import asdict
from typing import Any

import numpy as np

from walkintent.data.format import TrialRecording
from walkintent.masks.depth import DepthMaskConfig, depth_masks, floor_plane
from walkintent.masks.quality import QualityConfig, QualityResult, classify

DEPTH_SOURCE_VERSION = 1
DEFAULT_DEPTH = DepthMaskConfig()
DEFAULT_QUALITY = QualityConfig()


def source_params(
    depth: DepthMaskConfig = DEFAULT_DEPTH, quality: QualityConfig = DEFAULT_QUALITY
) -> dict[str, Any]:
    """The parameters of the depth source (part of the mask cache key)."""
    return {"depth": asdict(depth), "quality": asdict(quality)}


def trial_depth_masks(
    trial: TrialRecording,
    camera_frames: np.ndarray,
    depth_config: DepthMaskConfig = DEFAULT_DEPTH,
    quality_config: QualityConfig = DEFAULT_QUALITY,
) -> QualityResult:
    """Masks and statuses of the trial's ``camera_frames`` (the floor fitted on those frames
    when the camera geometry is unknown)."""
    frames = np.asarray(camera_frames, dtype=np.int64).reshape(-1)
    cam = trial.camera
    if not len(frames):
        empty = np.zeros((0, cam.height, cam.width), dtype=bool)
        return classify(empty, np.zeros(empty.shape, np.uint16), quality_config)
    depth = trial.read_depth(frames.tolist())
    plane = floor_plane(depth, cam, depth_config)
    raw = depth_masks(depth, cam, depth_config, plane)
    return classify(raw, depth, quality_config)


def read_depth_masks(trial: TrialRecording, camera_frames: np.ndarray) -> np.ndarray:
    """The mask-source reader: bool ``[N, H, W]``, all False on rejected frames."""
    return trial_depth_masks(trial, camera_frames).masks


def read_depth_masks_flagged(
    trial: TrialRecording, camera_frames: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """The flagged reader: the masks (all False where rejected) and the rejected flags."""
    result = trial_depth_masks(trial, camera_frames)
    return result.masks, result.rejected


def rejected_frames(trial: TrialRecording, camera_frames: np.ndarray) -> np.ndarray:
    """bool ``[N]``: which of ``camera_frames`` the quality control rejected."""
    return trial_depth_masks(trial, camera_frames).rejected
