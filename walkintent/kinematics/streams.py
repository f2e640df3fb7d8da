"""The two sources of one trial's :data:`~walkintent.kinematics.features.LEG_FEATURES` stream:
the synthetic generator's truth (:func:`truth_stream`) and the depth frames (:func:`depth_stream`).

Both give a :class:`~walkintent.kinematics.features.KinematicStream` with the same rows (the
frame cache's whole-trial frames, :func:`~walkintent.kinematics.features.frame_selection`), so a
decoder trained on one can be tested on the other.  They live apart from the layout because the
depth source reads the kinematics cache, which itself stores that layout.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from walkintent.data.cache import PrepParams
from walkintent.data.format import TrialRecording
from walkintent.errors import ConfigError, RecordingFormatError
from walkintent.kinematics.cache import cached_depth_stream
from walkintent.kinematics.features import (
    LEG_FEATURES,
    ODOMETRY_FEATURES,
    TRUTH_EXTRA_FEATURES,
    FloorFrame,
    KinematicStream,
    flag_unfilled,
    frame_selection,
    rates,
    truth_pose,
    with_rates,
    wrap_angle,
)
from walkintent.synthetic.truth import load_truth

__all__ = ["depth_stream", "truth_stream"]


def _floor_of(trial: TrialRecording) -> FloorFrame:
    floor = FloorFrame.from_camera(trial.camera)
    if floor is None:
        raise ConfigError(
            f"{trial.dataset_file}: camera.height_m and camera.pitch_deg are needed to put the "
            "truth in the walker frame"
        )
    return floor


def truth_stream(
    trial: TrialRecording,
    params: PrepParams | None = None,
    *,
    odometry: bool = False,
    extras: bool = False,
) -> KinematicStream | None:
    """The trial's :data:`LEG_FEATURES` from its generator truth, at the model rate (rows =
    the frame cache's whole-trial frames); None when the trial has no truth (real data).

    ``odometry`` appends :data:`ODOMETRY_FEATURES`, ``extras`` :data:`TRUTH_EXTRA_FEATURES`.
    Every value is valid (the truth is complete) except the rates of the first row and after
    a gap.
    """
    truth = load_truth(trial.path)
    if truth is None:
        return None
    if truth.n_frames != trial.meta.n_frames:
        raise RecordingFormatError(
            trial.path / "truth/kinematics.npz",
            f"holds {truth.n_frames} frames but trial.json says n_frames = {trial.meta.n_frames}",
        )
    selection = frame_selection(trial, params)
    idx = selection.rgb
    floor = _floor_of(trial)
    arrays = {k: getattr(truth, k)[idx] for k in ("heel", "toe", "ankle", "knee")}
    pose, pose_ok = truth_pose(arrays, floor)
    values, valid = with_rates(pose, pose_ok, selection.ticks, selection.target_fps)
    names = LEG_FEATURES
    parts, oks = [values], [valid]
    if odometry:
        odo = np.stack([truth.walker_speed[idx], truth.walker_yaw_rate[idx]], axis=1)
        parts.append(odo)
        oks.append(np.ones(odo.shape, dtype=bool))
        names = names + ODOMETRY_FEATURES
    if extras:
        pelvis = floor.to_walker(truth.pelvis[idx])
        heading = wrap_angle(truth.pelvis_heading[idx] - truth.walker_yaw[idx])
        rate, rate_ok = rates(
            truth.pelvis_heading[idx, None],
            np.ones((len(idx), 1), bool),
            selection.ticks,
            selection.target_fps,
        )
        extra = np.stack(
            [pelvis[:, 0], pelvis[:, 1], truth.pelvis_speed[idx], heading, rate[:, 0]], axis=1
        )
        extra_ok = np.ones(extra.shape, dtype=bool)
        extra_ok[:, -1] = rate_ok[:, 0]
        parts.append(extra)
        oks.append(extra_ok)
        names = names + TRUTH_EXTRA_FEATURES
    values, valid = flag_unfilled(
        np.concatenate(parts, axis=1), np.concatenate(oks, axis=1), selection, names
    )
    return KinematicStream(
        names=names,
        times_s=trial.frame_times(idx),
        values=values.astype(np.float32),
        valid=valid,
        ticks=selection.ticks.astype(np.int64),
        camera_frames=idx.astype(np.int64),
        target_fps=selection.target_fps,
    )


def depth_stream(
    trial: TrialRecording,
    params: PrepParams | None = None,
    *,
    odometry: bool = False,
    cache: bool = True,
    cache_root: Path | str | None = None,
) -> KinematicStream:
    """The trial's :data:`LEG_FEATURES` measured from its depth frames and depth leg masks
    (:mod:`walkintent.kinematics.depth`), at the model rate (the same rows as
    :func:`truth_stream` and the frame cache's whole-trial entry).

    Cached under the preparation cache (``cache_root``, default the frame cache's folder) by
    the trial's fingerprint, the selection parameters and the geometry's and masks' settings
    (:mod:`walkintent.kinematics.cache`).  ``odometry`` appends :data:`ODOMETRY_FEATURES` from
    the trial's odometry; the recording format has none yet, so only the synthetic truth can
    give it (ConfigError naming the trial otherwise).
    """
    stream = cached_depth_stream(trial, params, use_cache=cache, root=cache_root)
    if not odometry:
        return stream
    truth = load_truth(trial.path)
    if truth is None:
        raise ConfigError(
            f"{trial.path}: no walker odometry in this recording (only synthetic trials have "
            "it, in truth/kinematics.npz); leave odometry off"
        )
    idx = stream.camera_frames
    odo = np.stack([truth.walker_speed[idx], truth.walker_yaw_rate[idx]], axis=1)
    return KinematicStream(
        names=stream.names + ODOMETRY_FEATURES,
        times_s=stream.times_s,
        values=np.concatenate([stream.values, odo.astype(np.float32)], axis=1),
        valid=np.concatenate([stream.valid, np.ones(odo.shape, dtype=bool)], axis=1),
        ticks=stream.ticks,
        camera_frames=stream.camera_frames,
        target_fps=stream.target_fps,
    )
