"""Per-window targets of whole-trial training (approach 4), as pure functions on label arrays.

The paper trains on 40-frame sequences taken away from every transition; approach 4 trains on
every window of a whole trial, transitions included, so *which* ground truth labels a window
matters.  The sources exist so that label-noise studies can swap one for another without
touching the data pipeline:

* ``joy_snapped`` (default) — the JOY labels with each transition moved to the nearest foot
  contact, exactly as :class:`~walkintent.data.datasets.TrialWindowDataset` and the trial
  simulation score against (:func:`~walkintent.data.sequences.snap_labels`; a trial without
  contacts keeps its raw JOY).  Training on it trains on what the evaluation asks for.
* ``vel`` — the raw VEL labels (the walker's velocity): an independent, differently delayed
  observer.
* ``later`` — a frame takes a new class only once BOTH snapped JOY and VEL have moved to it: the
  last class on which the two agreed is carried forward while they disagree (before their first
  agreement, JOY's class).  The conservative label: a transition counts once both observers saw it.
* ``onsets`` — the synthetic generator's true onsets (``TrialMeta.true_onsets``, camera frames),
  with the circuit's order stop → walk → turn (``circuit.turn_class``) → walk → stop.  Noise-free;
  only synthetic trials have it (anything else is a :class:`~walkintent.errors.ConfigError`).

:func:`window_labels` takes the label of each window's last camera frame, optionally
``anticipation_s`` seconds ahead, so that a model can be trained to announce an action before it
is visible.  :func:`seconds_since_change` gives each window the time since its label began, for
an anticipation-weighted loss that penalises a wrong class more as the action goes on.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from walkintent.data.schema import STOP, TRANSITIONS, WALK
from walkintent.data.sequences import snap_labels
from walkintent.errors import ConfigError
from walkintent.vocab import LABEL_SOURCES  # the config's temporal.label_source

if TYPE_CHECKING:
    from walkintent.data.format import TrialRecording

#: :func:`seconds_since_change` of the trial's first run, which no transition precedes: it counts
#: from this many seconds (as if the last change were long ago; far beyond any loss ramp).
NO_CHANGE_S = 1e3


def _trial_name(trial: TrialRecording) -> str:
    path = getattr(trial, "path", None)
    trial_id = trial.meta.trial_id
    return f"{path} (trial {trial_id})" if path is not None else f"trial {trial_id}"


def snapped_joy(trial: TrialRecording, max_snap_s: float = 0.5) -> np.ndarray:
    """JOY snapped to the foot contacts as :class:`TrialWindowDataset` does (raw JOY without
    contacts), int64 camera rate."""
    joy = np.asarray(trial.joy, dtype=np.int64)
    if trial.contacts:
        joy = snap_labels(
            joy, trial.contacts, trial.meta.sync_frame, trial.fps, max_snap_s,
            timestamps=getattr(trial, "rgb_timestamps", None),
        )  # fmt: skip
    return np.asarray(joy, dtype=np.int64)


def later_labels(joy: np.ndarray, vel: np.ndarray) -> np.ndarray:
    """The last class on which ``joy`` and ``vel`` agree, carried forward (JOY's before the
    first agreement)."""
    joy = np.asarray(joy, dtype=np.int64)
    vel = np.asarray(vel, dtype=np.int64)
    if joy.shape != vel.shape:
        raise ValueError(f"JOY ({joy.shape}) and VEL ({vel.shape}) differ in length")
    agreed = np.where(joy == vel, np.arange(joy.size), -1)
    last = np.maximum.accumulate(agreed) if agreed.size else agreed
    return np.where(last >= 0, joy[np.maximum(last, 0)], joy)


def onset_labels(trial: TrialRecording) -> np.ndarray:
    """Camera-rate labels built from the trial's true onsets (see the module docstring)."""
    onsets = trial.meta.true_onsets
    if not onsets:
        raise ConfigError(
            f"{_trial_name(trial)}: label source 'onsets' needs synthetic true onsets "
            "(the trial has none; use joy_snapped, vel or later)"
        )
    n = int(np.asarray(trial.joy).size)
    enters = {
        "walk": WALK,
        "turn": trial.meta.circuit.turn_class,
        "walk_after_turn": WALK,
        "stop": STOP,
    }
    out = np.full(n, STOP, dtype=np.int64)
    previous = -1
    for name in TRANSITIONS:  # circuit order
        if name not in onsets:
            continue
        frame = int(onsets[name])
        if frame < previous:
            raise ConfigError(
                f"{_trial_name(trial)}: true onsets out of circuit order "
                f"({name} at frame {frame} before an earlier transition at {previous})"
            )
        previous = frame
        out[max(frame, 0) :] = enters[name]
    return out


def trial_labels(
    trial: TrialRecording, source: str = "joy_snapped", max_snap_s: float = 0.5
) -> np.ndarray:
    """int64 camera-rate labels of a whole trial from one label source (module docstring)."""
    if source == "joy_snapped":
        return snapped_joy(trial, max_snap_s)
    if source == "vel":
        return np.asarray(trial.vel, dtype=np.int64).copy()
    if source == "later":
        return later_labels(snapped_joy(trial, max_snap_s), trial.vel)
    if source == "onsets":
        return onset_labels(trial)
    raise ConfigError(f"unknown label source {source!r} (expected one of {list(LABEL_SOURCES)})")


def window_labels(
    labels_camera: np.ndarray,
    camera_frames: np.ndarray,
    fps: float,
    anticipation_s: float = 0.0,
) -> np.ndarray:
    """The label of each window end (``camera_frames``: camera-rate index of each window's last
    frame), taken ``anticipation_s`` seconds ahead: frame ``camera_frame + round(anticipation_s
    * fps)``, clamped to the trial's last frame.  int64, one per window."""
    if anticipation_s < 0:
        raise ValueError(f"anticipation_s must be >= 0, got {anticipation_s}")
    labels_camera = np.asarray(labels_camera, dtype=np.int64)
    if labels_camera.size == 0:
        raise ValueError("the trial has no labels")
    ahead = np.asarray(camera_frames, dtype=np.int64) + int(round(anticipation_s * fps))
    return labels_camera[np.clip(ahead, 0, labels_camera.size - 1)]


def seconds_since_change(window_labels: np.ndarray, times_s: np.ndarray) -> np.ndarray:
    """float32 seconds since each window's label began: ``times_s`` of the window minus that of
    the first window of its run.  The trial's first run, which no transition precedes, counts
    from :data:`NO_CHANGE_S` (``NO_CHANGE_S + times_s - times_s[0]``)."""
    labels = np.asarray(window_labels)
    times = np.asarray(times_s, dtype=np.float64)
    if labels.shape != times.shape:
        raise ValueError(f"{labels.shape} labels for {times.shape} times")
    if labels.size == 0:
        return np.zeros(0, dtype=np.float32)
    starts = np.zeros(labels.size, dtype=np.int64)
    change = np.flatnonzero(labels[1:] != labels[:-1]) + 1
    starts[change] = change
    starts = np.maximum.accumulate(starts)
    since = times - times[starts]
    since[starts == 0] += NO_CHANGE_S
    return since.astype(np.float32)
