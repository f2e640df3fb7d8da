"""A stand-in kinematic stream for tests that need one on any dataset: features that carry the
trial's phase (from its snapped JOY labels, a little ahead) and noise, with a few invalid ticks,
one row per kept 15 Hz frame, in the KinematicStream layout."""

from __future__ import annotations

import zlib
from dataclasses import dataclass

import numpy as np

from walkintent.data.cache import PrepParams
from walkintent.data.labels import snapped_joy

NAMES = ("phase_stop", "phase_walk", "phase_right", "phase_left", "noise")


@dataclass(frozen=True)
class FakeStream:
    times_s: np.ndarray
    values: np.ndarray
    valid: np.ndarray
    names: tuple[str, ...] = NAMES


def fake_stream(trial, source="depth", odometry=False, params=None, pelvis=False) -> FakeStream:
    selection = PrepParams().frames(trial)
    cam = np.asarray(selection.rgb, dtype=np.int64)
    ahead = np.minimum(cam + int(0.3 * trial.fps), trial.meta.n_frames - 1)
    labels = snapped_joy(trial)[ahead]
    rng = np.random.default_rng(zlib.crc32(trial.meta.trial_id.encode()))
    values = np.zeros((len(cam), len(NAMES)), dtype=np.float32)
    values[np.arange(len(cam)), labels] = 1.0
    values += rng.normal(0, 0.2, values.shape).astype(np.float32)
    valid = rng.random(len(cam)) > 0.05
    return FakeStream(trial.frame_times(cam), values, valid)
