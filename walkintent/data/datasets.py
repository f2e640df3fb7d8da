"""Torch datasets over the cached frames: classification windows and whole-trial windows.

Inputs are built on the fly from the memory-mapped frames (window → dif/add → crop →
resize/pad → augmentation when training), so only the small uint8 source frames live on disk
and every input form, crop and resolution share one cache.

With leg masks (approach 3, a list of :class:`walkintent.data.cache.CachedMasks` parallel to the
frame entries), items are ``(image, label, mask)``: the mask float32 ``[1, S, S]`` in {0, 1} is
the union of the window's per-frame masks, cropped and resized like the image
(:func:`walkintent.data.inputs.make_mask`), and moved by the same augmentation shift/zoom.
When the mask source flags rejected frames (:attr:`CachedMasks.rejected`, e.g. depth masks
corrupted by sunlight), ``mask_rejection`` decides what is left out (never given a replacement
mask): ``"sequence"`` (default, the paper's counts) every window of a sequence with a rejected
frame, ``"window"`` only the windows containing one; ``rejected_windows`` and
``rejected_sequences`` count them.  Whole-trial windows (:class:`TrialWindowDataset`) have no
sequences: there a window is left out when it contains a rejected frame.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import torch
from torch.utils.data import Dataset

from walkintent.data.augment import Augmenter
from walkintent.data.cache import CachedMasks, CachedSequences, CachedTrialFrames
from walkintent.data.format import TrialRecording
from walkintent.data.inputs import Roi, check_form, make_input, make_mask
from walkintent.data.schema import CLASSES
from walkintent.data.sequences import (
    check_mask_rejection,
    kept_window_starts,
    snap_labels,
    trial_window_ends,
    windows_per_sequence,
)
from walkintent.image_size import DEFAULT_IMAGE_SIZE

#: A training sampler may yield ``(epoch, index)`` so that augmentation can depend on the epoch.
ItemKey = int | tuple[int, int]


def _to_tensor(image: np.ndarray) -> torch.Tensor:
    """float32 HWC → contiguous CHW tensor."""
    return torch.from_numpy(np.ascontiguousarray(image.transpose(2, 0, 1)))


def _mask_tensor(mask: np.ndarray) -> torch.Tensor:
    """float32 HW → contiguous ``[1, H, W]`` tensor."""
    return torch.from_numpy(np.ascontiguousarray(mask, dtype=np.float32)[None])


def _check_masks(masks: CachedMasks, camera_frames: np.ndarray, trial_id: str) -> None:
    if masks.trial_id != trial_id or not np.array_equal(masks.camera_frames, camera_frames):
        raise ValueError(f"trial {trial_id}: the mask entry does not cover the same frames")


class WindowDataset(Dataset):
    """Classification windows of a set of trials: ``(image float32 [3, S, S], label int64)``,
    or ``(image, label, mask float32 [1, S, S])`` when ``masks`` is given (one per entry).

    Item ``i`` is window ``windows[i] = (entry, sequence, start)``: frames ``start ..
    start + window - 1`` of a cached sequence, labelled with the sequence's class.  The key may
    also be ``(epoch, i)`` (see :class:`walkintent.data.datamodule.EpochShuffleSampler`): the
    augmentation of a sample depends only on (seed, epoch, i).
    """

    def __init__(
        self,
        entries: Sequence[CachedSequences],
        form: str,
        image_size: int = DEFAULT_IMAGE_SIZE,
        roi: Roi | None = None,
        augmenter: Augmenter | None = None,
        window: int = 4,
        masks: Sequence[CachedMasks] | None = None,
        mask_rejection: str = "sequence",
    ) -> None:
        self.mask_rejection = check_mask_rejection(mask_rejection)
        self.entries = list(entries)
        self.masks = None if masks is None else list(masks)
        if self.masks is not None:
            if len(self.masks) != len(self.entries):
                raise ValueError(f"{len(self.masks)} mask entries for {len(self.entries)} trials")
            for entry, mask in zip(self.entries, self.masks, strict=True):
                _check_masks(mask, entry.camera_frames, entry.trial_id)
        self.form = check_form(form)
        self.image_size = image_size
        self.roi = roi
        self.augmenter = augmenter
        self.window = window
        rows, labels, participants = [], [], []
        #: Windows left out for rejected masks, and the sequences that lost at least one.
        self.rejected_windows = 0
        self.rejected_sequences = 0
        for e, entry in enumerate(self.entries):
            n_seq, seq_len = entry.shape[:2]
            n_win = windows_per_sequence(seq_len, window)
            flags = None if self.masks is None else self.masks[e].rejected
            for s in range(n_seq):
                seq_flags = None if flags is None else flags[s]
                starts = kept_window_starts(seq_flags, seq_len, window, self.mask_rejection)
                self.rejected_windows += n_win - len(starts)
                self.rejected_sequences += len(starts) < n_win
                rows.extend((e, s, w) for w in starts)
                labels.extend([int(entry.labels[s])] * len(starts))
                participants.extend([entry.participant] * len(starts))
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

    def window_masks(self, index: int) -> np.ndarray:
        """The per-frame bool masks ``[window, H, W]`` of item ``index`` (needs ``masks``)."""
        if self.masks is None:
            raise ValueError("this dataset has no masks")
        e, s, w = (int(v) for v in self.windows[index])
        return self.masks[e].masks((s, slice(w, w + self.window)))

    def __getitem__(
        self, key: ItemKey
    ) -> tuple[torch.Tensor, torch.Tensor] | tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        epoch, index = key if isinstance(key, tuple) else (0, key)
        index = int(index)
        if index < 0:
            index += len(self)
        image = make_input(self.frames(index), self.form, self.image_size, self.roi)
        label = torch.tensor(self.labels[index], dtype=torch.int64)
        if self.masks is None:
            if self.augmenter is not None:
                image = self.augmenter(image, int(epoch), index)
            return _to_tensor(image), label
        mask = make_mask(self.window_masks(index), self.image_size, self.roi)
        if self.augmenter is not None:
            image, mask = self.augmenter.pair(image, mask, int(epoch), index)
        return _to_tensor(image), label, _mask_tensor(mask)


class TrialWindowDataset(Dataset):
    """Every stride-1 window of one whole trial at the target rate, in time order.

    Items are ``(image, label)`` with label = the JOY label of the window's last frame, snapped to
    the nearest foot contact when the trial has contacts; ``(image, label, mask)`` when ``masks``
    (the trial's :meth:`~walkintent.data.cache.FrameCache.trial_masks`) is given.  Per-window
    arrays for simulations: ``labels`` (snapped JOY), ``joy_raw``, ``vel`` (raw VEL),
    ``camera_frames`` (camera-rate index of the last frame) and ``times_s``
    (seconds from the trial's first frame: ``camera_frames / fps``, or from the timestamps).
    With masks whose source rejected frames, the windows containing one are left out
    (``rejected_windows`` counts them): the remaining windows stay in time order but are no
    longer contiguous; so are the windows of a trial with gaps (format 1.1 timestamps).
    """

    def __init__(
        self,
        trial: TrialRecording,
        frames: CachedTrialFrames,
        form: str,
        image_size: int = DEFAULT_IMAGE_SIZE,
        roi: Roi | None = None,
        window: int = 4,
        snap: bool = True,
        max_snap_s: float = 0.5,
        masks: CachedMasks | None = None,
    ) -> None:
        if masks is not None:
            _check_masks(masks, frames.camera_frames, frames.trial_id)
        self.masks = masks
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
                trial.joy, trial.contacts, trial.meta.sync_frame, trial.fps, max_snap_s,
                timestamps=trial.rgb_timestamps,
            )  # fmt: skip
        # target-rate index; with timestamps (format 1.1) no window spans a gap
        self.ends = trial_window_ends(frames.shape[0], window, frames.ticks)
        #: Windows left out because one of their frames' masks was rejected.
        self.rejected_windows = 0
        if masks is not None and masks.rejected is not None:
            ok = np.array(
                [not masks.rejected[e - window + 1 : e + 1].any() for e in self.ends], dtype=bool
            ).reshape(len(self.ends))
            self.rejected_windows = int((~ok).sum())
            self.ends = self.ends[ok]
        self.camera_frames = frames.camera_frames[self.ends]
        self.labels = np.asarray(joy, dtype=np.int64)[self.camera_frames]
        self.joy_raw = np.asarray(trial.joy, dtype=np.int64)[self.camera_frames]
        self.vel = np.asarray(trial.vel, dtype=np.int64)[self.camera_frames]
        #: Seconds from the first frame of every cached frame (timestamps when the trial has).
        self.frame_times_s = trial.frame_times(frames.camera_frames)
        self.times_s = self.frame_times_s[self.ends]

    def __len__(self) -> int:
        return len(self.ends)

    def __getitem__(
        self, index: int
    ) -> tuple[torch.Tensor, torch.Tensor] | tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        end = int(self.ends[index])
        window = self.cached.frames()[end - self.window + 1 : end + 1]
        image = make_input(window, self.form, self.image_size, self.roi)
        label = torch.tensor(self.labels[index], dtype=torch.int64)
        if self.masks is None:
            return _to_tensor(image), label
        masks = self.masks.masks(slice(end - self.window + 1, end + 1))
        return _to_tensor(image), label, _mask_tensor(make_mask(masks, self.image_size, self.roi))
