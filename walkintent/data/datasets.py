"""Torch datasets over the cached frames: classification windows and whole-trial windows.

Inputs are built on the fly from the memory-mapped frames (window → dif/add → crop →
resize/pad → augmentation when training), so only the small uint8 source frames live on disk
and every input form, crop and resolution share one cache.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import torch
from torch.utils.data import Dataset

from walkintent.data.augment import Augmenter
from walkintent.data.cache import CachedSequences, CachedTrialFrames
from walkintent.data.format import TrialRecording
from walkintent.data.inputs import Roi, check_form, make_input
from walkintent.data.schema import CLASSES
from walkintent.data.sequences import snap_labels, trial_window_ends, windows_per_sequence

#: A training sampler may yield ``(epoch, index)`` so that augmentation can depend on the epoch.
ItemKey = int | tuple[int, int]


def _to_tensor(image: np.ndarray) -> torch.Tensor:
    """float32 HWC → contiguous CHW tensor."""
    return torch.from_numpy(np.ascontiguousarray(image.transpose(2, 0, 1)))


class WindowDataset(Dataset):
    """Classification windows of a set of trials: ``(image float32 [3, S, S], label int64)``.

    Item ``i`` is window ``windows[i] = (entry, sequence, start)``: frames ``start ..
    start + window - 1`` of a cached sequence, labelled with the sequence's class.  The key may
    also be ``(epoch, i)`` (see :class:`walkintent.data.datamodule.EpochShuffleSampler`): the
    augmentation of a sample depends only on (seed, epoch, i).
    """

    def __init__(
        self,
        entries: Sequence[CachedSequences],
        form: str,
        image_size: int = 224,
        roi: Roi | None = None,
        augmenter: Augmenter | None = None,
        window: int = 4,
    ) -> None:
        self.entries = list(entries)
        self.form = check_form(form)
        self.image_size = image_size
        self.roi = roi
        self.augmenter = augmenter
        self.window = window
        rows, labels, participants = [], [], []
        for e, entry in enumerate(self.entries):
            n_seq, seq_len = entry.shape[:2]
            n_win = windows_per_sequence(seq_len, window)
            for s in range(n_seq):
                rows.extend((e, s, w) for w in range(n_win))
                labels.extend([int(entry.labels[s])] * n_win)
                participants.extend([entry.participant] * n_win)
        self.windows = np.asarray(rows, dtype=np.int32).reshape(-1, 3)
        self.labels = np.asarray(labels, dtype=np.int64)
        self.participants = np.asarray(participants, dtype=np.int64)

    def __len__(self) -> int:
        return len(self.windows)

    def class_counts(self) -> dict[str, int]:
        counts = np.bincount(self.labels, minlength=len(CLASSES))
        return {name: int(counts[i]) for i, name in enumerate(CLASSES)}

    def frames(self, index: int) -> np.ndarray:
        """The raw uint8 window ``[window, H, W, 3]`` of item ``index``."""
        e, s, w = (int(v) for v in self.windows[index])
        return self.entries[e].frames()[s, w : w + self.window]

    def __getitem__(self, key: ItemKey) -> tuple[torch.Tensor, torch.Tensor]:
        epoch, index = key if isinstance(key, tuple) else (0, key)
        index = int(index)
        if index < 0:
            index += len(self)
        image = make_input(self.frames(index), self.form, self.image_size, self.roi)
        if self.augmenter is not None:
            image = self.augmenter(image, int(epoch), index)
        return _to_tensor(image), torch.tensor(self.labels[index], dtype=torch.int64)


class TrialWindowDataset(Dataset):
    """Every stride-1 window of one whole trial at the target rate, in time order.

    Items are ``(image, label)`` with label = the JOY label of the window's last frame, snapped to
    the nearest foot contact when the trial has contacts.  Per-window arrays for simulations:
    ``labels`` (snapped JOY), ``joy_raw``, ``vel`` (raw VEL), ``camera_frames`` (camera-rate
    index of the last frame) and ``times_s`` (``camera_frames / fps``, seconds from the trial's
    first frame).
    """

    def __init__(
        self,
        trial: TrialRecording,
        frames: CachedTrialFrames,
        form: str,
        image_size: int = 224,
        roi: Roi | None = None,
        window: int = 4,
        snap: bool = True,
        max_snap_s: float = 0.5,
    ) -> None:
        self.trial_id = trial.meta.trial_id
        self.meta = trial.meta
        self.fps = trial.fps
        self.cached = frames
        self.form = check_form(form)
        self.image_size = image_size
        self.roi = roi
        self.window = window
        joy = trial.joy
        if snap and trial.contacts:
            joy = snap_labels(
                trial.joy, trial.contacts, trial.meta.sync_frame, trial.fps, max_snap_s
            )
        self.ends = trial_window_ends(frames.shape[0], window)  # target-rate index
        self.camera_frames = frames.camera_frames[self.ends]
        self.labels = np.asarray(joy, dtype=np.int64)[self.camera_frames]
        self.joy_raw = np.asarray(trial.joy, dtype=np.int64)[self.camera_frames]
        self.vel = np.asarray(trial.vel, dtype=np.int64)[self.camera_frames]
        self.times_s = self.camera_frames / self.fps

    def __len__(self) -> int:
        return len(self.ends)

    def __getitem__(self, index: int) -> tuple[torch.Tensor, torch.Tensor]:
        end = int(self.ends[index])
        window = self.cached.frames()[end - self.window + 1 : end + 1]
        image = make_input(window, self.form, self.image_size, self.roi)
        return _to_tensor(image), torch.tensor(self.labels[index], dtype=torch.int64)
