"""Whole-trial clips for approach 4: consecutive 15 Hz windows, each with its own label.

A trial of ``T`` target-rate frames has ``T - window + 1`` stride-1 windows (ends
:func:`~walkintent.data.sequences.trial_window_ends`), in time order; window ``j`` ends at
target-rate frame ``j + window - 1``.  A clip is ``clip_len`` consecutive windows of one trial.

* **Training clips** (``cover=False``) start at windows 0, ``stride``, ``2*stride`` ... while a
  full clip fits, plus one final clip ending at the trial's last window, so the end of a trial
  is never left out.
* **Evaluation clips** (``cover=True``) give every window its loss exactly once: starts 0, then
  every ``clip_len - warmup`` windows, the last clip aligned to the trial's end.  A clip's
  windows that an earlier clip already covered carry no loss (for the regular clips these are
  exactly its first ``warmup`` windows; the aligned last clip has at least as many).
* **Warm-up.** The first ``warmup`` windows of a clip that does not start at the trial's first
  window carry no loss: they only give a causal model its history.  A clip that starts at the
  trial's beginning has no history to wait for and carries loss everywhere.
* **Short trials.** A trial with fewer windows than ``clip_len`` gives one clip of all its
  windows, padded at the end to ``clip_len`` (the last window's image, label and
  ``since_s`` repeated, ``loss_mask`` False), so that every item of a dataset has the same length
  and the default collate stacks them.  ``clips[:, 2]`` holds the real length.  A trial with no
  window at all (fewer frames than ``window``) is left out with a logged warning.

Items are ``(images float32 [L, 3, S, S], labels int64 [L], loss_mask bool [L], since_s
float32 [L])`` with ``L = clip_len``; labels from :mod:`walkintent.data.labels` (the label
source, the anticipation horizon) and ``since_s`` = :func:`~walkintent.data.labels.
seconds_since_change` over the whole trial (so a clip starting mid-action knows how long it has
lasted).  The augmentation is drawn once per clip (the same key for every window: one camera).

Sampling: :meth:`ClipDataset.clip_weights` and :class:`EpochWeightedSampler`.  Balanced weights
give each clip the mean, over its loss windows, of ``1 / count(class)`` (counts over the loss
windows of the whole dataset), so that each class gets about the same number of loss windows per
epoch, transitions included (stop dominates whole trials).
"""

from __future__ import annotations

import logging
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import torch
from torch.utils.data import Dataset

from walkintent.data.augment import Augmenter, sample_seed
from walkintent.data.cache import CachedTrialFrames
from walkintent.data.datasets import ItemKey, _to_tensor
from walkintent.data.epoch_sampler import EpochSampler
from walkintent.data.format import TrialRecording
from walkintent.data.inputs import Roi, check_form, make_input
from walkintent.data.labels import seconds_since_change, trial_labels, window_labels
from walkintent.data.schema import CLASSES
from walkintent.data.sequences import trial_window_ends
from walkintent.image_size import DEFAULT_IMAGE_SIZE

log = logging.getLogger(__name__)

#: Seed stream of the weighted clip draw (beyond any sample index and ``ORDER_STREAM`` = 2**40).
SAMPLE_STREAM = 2**40 + 1


def clip_spans(
    n_windows: int, clip_len: int, stride: int, warmup: int = 0, cover: bool = False
) -> list[tuple[int, int, np.ndarray]]:
    """The clips of one trial: ``(first window, length, loss_mask bool [length])`` each, in time
    order (module docstring).  ``length < clip_len`` only when ``n_windows < clip_len``."""
    if clip_len < 1 or stride < 1:
        raise ValueError(f"clip_len ({clip_len}) and stride ({stride}) must be >= 1")
    if not 0 <= warmup < clip_len:
        raise ValueError(f"warmup ({warmup}) must be between 0 and clip_len - 1 ({clip_len - 1})")
    if n_windows <= 0:
        return []
    if n_windows <= clip_len:
        return [(0, n_windows, np.ones(n_windows, dtype=bool))]
    spans = []
    if cover:
        hop = clip_len - warmup
        start, covered = 0, 0  # covered: windows [0, covered) already have their loss
        while True:
            mask = np.arange(start, start + clip_len) >= covered
            spans.append((start, clip_len, mask))
            covered = start + clip_len
            if covered >= n_windows:
                break
            start = min(start + hop, n_windows - clip_len)
    else:
        starts = list(range(0, n_windows - clip_len + 1, stride))
        if starts[-1] + clip_len < n_windows:
            starts.append(n_windows - clip_len)
        for start in starts:
            mask = np.ones(clip_len, dtype=bool)
            if start > 0:
                mask[:warmup] = False
            spans.append((start, clip_len, mask))
    return spans


@dataclass(frozen=True)
class ClipPlan:
    """The clips of a list of trials, from their labels alone (no frame is read).

    ``clips`` int32 ``[N, 3]`` (trial index, first window, real length); ``loss_mask`` bool
    ``[N, clip_len]`` (False on padding); per trial ``labels`` (int64), ``since_s`` (float32) and
    ``camera_frames`` (camera-rate index of each window's last frame) and ``window_ends``
    (target-rate index of each window's last frame), one entry per window.
    """

    clips: np.ndarray
    loss_mask: np.ndarray
    labels: tuple[np.ndarray, ...]
    since_s: tuple[np.ndarray, ...]
    camera_frames: tuple[np.ndarray, ...]
    clip_len: int
    window_ends: tuple[np.ndarray, ...] = ()

    def clip_indices(self, i: int) -> np.ndarray:
        """Window indices (into the trial's arrays) of clip ``i``'s ``clip_len`` positions, the
        last window repeated over the padding."""
        _, first, length = (int(v) for v in self.clips[i])
        return first + np.minimum(np.arange(self.clip_len), length - 1)

    def clip_labels(self, i: int) -> np.ndarray:
        return self.labels[int(self.clips[i, 0])][self.clip_indices(i)]

    def clip_since(self, i: int) -> np.ndarray:
        return self.since_s[int(self.clips[i, 0])][self.clip_indices(i)]

    def loss_labels(self) -> np.ndarray:
        """The labels of every loss-carrying window, int64 (a window once per clip)."""
        if not len(self.clips):
            return np.zeros(0, dtype=np.int64)
        return np.concatenate(
            [self.clip_labels(i)[self.loss_mask[i]] for i in range(len(self.clips))]
        )

    def class_counts(self) -> dict[str, int]:
        counts = np.bincount(self.loss_labels(), minlength=len(CLASSES))
        return {name: int(counts[i]) for i, name in enumerate(CLASSES)}


def _gap_free_runs(ends: np.ndarray, ticks: np.ndarray | None) -> list[tuple[int, int]]:
    """``(first window, number of windows)`` of each run of windows whose last frames are
    consecutive ticks: a clip never spans a gap of a format-1.1 trial (one run without ticks)."""
    if ticks is None or ends.size == 0:
        return [(0, int(ends.size))] if ends.size else []
    breaks = np.flatnonzero(np.diff(np.asarray(ticks, dtype=np.int64)[ends]) != 1) + 1
    bounds = [0, *breaks.tolist(), int(ends.size)]
    return [(a, b - a) for a, b in zip(bounds[:-1], bounds[1:], strict=True)]


def _window_times(trial: TrialRecording, cam: np.ndarray) -> np.ndarray:
    """Seconds of each window's last frame: its timestamp (format 1.1) or ``frame / fps``."""
    stamps = getattr(trial, "rgb_timestamps", None)
    if stamps is None:
        return cam / trial.fps
    return np.asarray(stamps, dtype=np.float64)[cam] - float(stamps[0])


@dataclass(frozen=True)
class ClipOptions:
    """How trials are cut into clips and labelled (module docstring): one value shared by
    :func:`plan_clips` and every clip dataset, so that the options are declared once."""

    window: int = 4
    clip_len: int = 24
    stride: int = 8
    warmup: int = 0
    label_source: str = "joy_snapped"
    anticipation_s: float = 0.0
    max_snap_s: float = 0.5
    cover: bool = False


def plan_clips(
    trials: Sequence[TrialRecording],
    target_frames: Sequence[np.ndarray],
    options: ClipOptions = ClipOptions(),
    ticks: Sequence[np.ndarray | None] | None = None,
) -> ClipPlan:
    """The clips of ``trials``; ``target_frames[k]``: the camera-rate index of each target-rate
    frame of trial ``k`` (``CachedTrialFrames.camera_frames``, or
    :func:`~walkintent.data.sequences.downsample_indices` of its frame count).

    ``ticks[k]``: the tick of each of those frames when trial ``k`` was selected by timestamp
    (``CachedTrialFrames.ticks``, ``FrameSelection.ticks``). Windows across a gap are then left
    out and clips are planned per gap-free run of windows, each run like a trial of its own.
    """
    if len(target_frames) != len(trials):
        raise ValueError(f"{len(target_frames)} frame entries for {len(trials)} trials")
    tick_list = list(ticks) if ticks is not None else [None] * len(trials)
    if len(tick_list) != len(trials):
        raise ValueError(f"{len(tick_list)} tick entries for {len(trials)} trials")
    window, clip_len = options.window, options.clip_len
    rows: list[tuple[int, int, int]] = []
    masks: list[np.ndarray] = []
    labels, since, cams, window_ends = [], [], [], []
    for k, (trial, frames, trial_ticks) in enumerate(
        zip(trials, target_frames, tick_list, strict=True)
    ):
        frames = np.asarray(frames, dtype=np.int64)
        ends = trial_window_ends(len(frames), window, trial_ticks)
        cam = frames[ends]
        lab = window_labels(
            trial_labels(trial, options.label_source, options.max_snap_s),
            cam,
            trial.fps,
            options.anticipation_s,
        )
        labels.append(lab)
        since.append(seconds_since_change(lab, _window_times(trial, cam)))
        cams.append(cam)
        window_ends.append(ends)
        spans = [
            (offset + first, length, mask)
            for offset, n_windows in _gap_free_runs(ends, trial_ticks)
            for first, length, mask in clip_spans(
                n_windows, clip_len, options.stride, options.warmup, options.cover
            )
        ]
        if not spans:
            log.warning(
                "trial %s: %d frames, fewer than one %d-frame window; left out of the clips",
                trial.meta.trial_id,
                len(frames),
                window,
            )
        for first, length, mask in spans:
            rows.append((k, first, length))
            padded = np.zeros(clip_len, dtype=bool)
            padded[:length] = mask
            masks.append(padded)
    return ClipPlan(
        clips=np.asarray(rows, dtype=np.int32).reshape(-1, 3),
        loss_mask=np.asarray(masks, dtype=bool).reshape(-1, clip_len),
        labels=tuple(labels),
        since_s=tuple(since),
        camera_frames=tuple(cams),
        clip_len=clip_len,
        window_ends=tuple(window_ends),
    )


class PlannedClips(Dataset):
    """What every clip dataset shares: its trials' :class:`ClipPlan` (the clips, their loss
    mask, labels and ``since_s``) and the sampling weights drawn from it; a subclass adds
    ``__getitem__`` (what a window of a clip holds: images or kinematic features)."""

    def __init__(
        self,
        trials: Sequence[TrialRecording],
        target_frames: Sequence[np.ndarray],
        ticks: Sequence[np.ndarray | None],
        options: ClipOptions,
    ) -> None:
        self.trials = list(trials)
        self.options = options
        self.window = options.window
        self.clip_len = options.clip_len
        self.plan = plan_clips(self.trials, target_frames, options, ticks)
        #: int32 ``[N, 3]``: trial index, first window, real length (< clip_len only if padded).
        self.clips = self.plan.clips
        #: bool ``[N, clip_len]``: which positions of each clip carry a loss.
        self.loss_mask = self.plan.loss_mask

    def __len__(self) -> int:
        return len(self.clips)

    def clip_labels(self, i: int) -> np.ndarray:
        """int64 ``[clip_len]``: the labels of item ``i`` (padding repeats the last window's)."""
        return self.plan.clip_labels(i)

    def clip_since(self, i: int) -> np.ndarray:
        """float32 ``[clip_len]``: the ``since_s`` of item ``i``."""
        return self.plan.clip_since(i)

    def class_counts(self) -> dict[str, int]:
        """Loss-carrying windows per class."""
        return self.plan.class_counts()

    def clip_weights(self, balanced: bool) -> np.ndarray:
        """float64 ``[N]`` sampling weights summing to 1: uniform, or (``balanced``) each clip
        weighted by the mean over its loss windows of ``1 / count(class)`` (module docstring)."""
        n = len(self)
        if n == 0:
            return np.zeros(0, dtype=np.float64)
        if not balanced:
            return np.full(n, 1.0 / n)
        counts = np.bincount(self.plan.loss_labels(), minlength=len(CLASSES)).astype(np.float64)
        inverse = np.divide(1.0, counts, out=np.zeros_like(counts), where=counts > 0)
        weights = np.zeros(n, dtype=np.float64)
        for i in range(n):
            loss = self.clip_labels(i)[self.loss_mask[i]]
            if loss.size:
                weights[i] = inverse[loss].mean()
        total = weights.sum()
        return weights / total if total > 0 else np.full(n, 1.0 / n)

    def window_ends(self, i: int) -> np.ndarray:
        """Target-rate index of the last frame of each of item ``i``'s ``clip_len`` windows."""
        return self.plan.window_ends[int(self.clips[i, 0])][self.plan.clip_indices(i)]


class ClipDataset(PlannedClips):
    """Clips of consecutive windows of whole trials (module docstring for the clips, the loss
    mask and the padding).

    Item ``key`` (an int, or ``(epoch, index)`` from :class:`EpochWeightedSampler`) →
    ``(images float32 [L, 3, S, S], labels int64 [L], loss_mask bool [L], since_s float32
    [L])``, ``L = clip_len``.  ``frames[k]`` is trial ``k``'s
    :meth:`~walkintent.data.cache.FrameCache.trial_frames`.
    """

    def __init__(
        self,
        trials: Sequence[TrialRecording],
        frames: Sequence[CachedTrialFrames],
        form: str,
        image_size: int = DEFAULT_IMAGE_SIZE,
        roi: Roi | None = None,
        options: ClipOptions = ClipOptions(),
        augmenter: Augmenter | None = None,
    ) -> None:
        self.frames = list(frames)
        if len(self.frames) != len(trials):
            raise ValueError(f"{len(self.frames)} frame entries for {len(trials)} trials")
        for trial, entry in zip(trials, self.frames, strict=True):
            if entry.trial_id != trial.meta.trial_id:
                raise ValueError(f"frame entry of {entry.trial_id} given for {trial.meta.trial_id}")
        self.form = check_form(form)
        self.image_size = image_size
        self.roi = roi
        self.augmenter = augmenter
        super().__init__(
            trials,
            [e.camera_frames for e in self.frames],
            [e.ticks for e in self.frames],
            options,
        )

    def __getitem__(
        self, key: ItemKey
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
        epoch, index = key if isinstance(key, tuple) else (0, key)
        index = int(index)
        if index < 0:
            index += len(self)
        trial = int(self.clips[index, 0])
        stack = self.frames[trial].frames()
        ends = self.window_ends(index)
        images = []
        cache: dict[int, torch.Tensor] = {}  # padding repeats the last window: build it once
        for end in ends.tolist():
            if end not in cache:
                image = make_input(
                    stack[end - self.window + 1 : end + 1], self.form, self.image_size, self.roi
                )
                if self.augmenter is not None:
                    image = self.augmenter(image, int(epoch), index)  # one draw per clip
                cache[end] = _to_tensor(image)
            images.append(cache[end])
        return (
            torch.stack(images),
            torch.from_numpy(self.clip_labels(index).astype(np.int64)),
            torch.from_numpy(self.loss_mask[index].copy()),
            torch.from_numpy(self.clip_since(index).astype(np.float32)),
        )


class EpochWeightedSampler(EpochSampler):
    """Yields ``(epoch, index)``: ``num_samples`` (default ``len(weights)``) indices drawn with
    replacement in proportion to ``weights``, from a generator seeded by (seed, epoch)
    (:class:`~walkintent.data.epoch_sampler.EpochSampler`).
    """

    def __init__(
        self, weights: Sequence[float] | np.ndarray, seed: int = 0, num_samples: int | None = None
    ) -> None:
        super().__init__()
        w = np.asarray(weights, dtype=np.float64).reshape(-1)
        if w.size == 0 or not np.all(np.isfinite(w)) or np.any(w < 0) or w.sum() <= 0:
            raise ValueError("weights must be finite, non-negative and not all zero")
        self.weights = torch.from_numpy(w)
        self.seed = seed
        self.num_samples = len(w) if num_samples is None else int(num_samples)
        if self.num_samples < 1:
            raise ValueError(f"num_samples must be >= 1, got {num_samples}")

    def __len__(self) -> int:
        return self.num_samples

    def _order(self, epoch: int) -> list[int]:
        g = torch.Generator()
        g.manual_seed(sample_seed(self.seed, epoch, SAMPLE_STREAM))
        order = torch.multinomial(self.weights, self.num_samples, replacement=True, generator=g)
        return order.tolist()
