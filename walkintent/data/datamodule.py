"""The LightningDataModule: recordings → cached frames → train/val/test window datasets.

``prepare_data`` (one process) decodes the selected frames into the on-disk cache; ``setup``
only opens the cache.  Determinism: the training order comes from :class:`EpochShuffleSampler`
(a permutation seeded by (seed, epoch)) and the augmentation of a sample from (seed, epoch,
index), so two runs with the same seed see the same batches whatever ``num_workers`` is.

``masks`` (approach 3): None gives ``(image, label)`` batches for classification; the name of a
mask source of :data:`walkintent.masks.registry.MASK_SOURCES` (``"silhouette"``) gives
``(image, label, mask)`` batches, mask float32 ``[B, 1, S, S]`` in {0, 1}: the union of the
window's per-frame masks, cropped, resized and augmented like the image (see
:mod:`walkintent.data.inputs` and :mod:`walkintent.data.augment`).  The masks are cached next
to the frames.  With ``masks``, :meth:`WalkIntentDataModule.summary` also counts the
segmentation set: ``mask_rejection="sequence"`` (default, as the paper counts it) removes every
sequence with a rejected mask frame, ``"window"`` only the windows containing one.
"""

from __future__ import annotations

import copy
import logging
import random
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any

import lightning as L
import numpy as np
import torch
from torch.utils.data import DataLoader, Sampler

from walkintent.data.api import load_recordings
from walkintent.data.augment import Augmenter, sample_seed
from walkintent.data.cache import (
    CachedMasks,
    CachedSequences,
    FrameCache,
    PrepParams,
    get_mask_source,
)
from walkintent.data.coverage import TrialSequences, check_classes
from walkintent.data.datasets import TrialWindowDataset, WindowDataset
from walkintent.data.epoch_sampler import EpochSampler
from walkintent.data.format import Recordings
from walkintent.data.inputs import check_form
from walkintent.data.sequences import check_mask_rejection
from walkintent.data.splits import PAPER_SPLIT, SPLIT_NAMES, Split
from walkintent.data.summary import split_trials, summarize, trial_positions
from walkintent.errors import ConfigError
from walkintent.image_size import DEFAULT_IMAGE_SIZE, check_image_size
from walkintent.timing import DEFAULT_BRIDGE_TICKS

log = logging.getLogger(__name__)

#: Seed stream of the shuffle order (beyond any sample index, so never an augmentation seed).
ORDER_STREAM = 2**40


class EpochShuffleSampler(EpochSampler):
    """Yields ``(epoch, index)`` in an order seeded by (seed, epoch) (:class:`EpochSampler`).

    Passing the epoch with the index lets persistent workers know it.
    """

    def __init__(self, n: int, seed: int = 0, shuffle: bool = True) -> None:
        super().__init__()
        self.n = n
        self.seed = seed
        self.shuffle = shuffle

    def __len__(self) -> int:
        return self.n

    def _order(self, epoch: int) -> Iterable[int]:
        if not self.shuffle:
            return range(self.n)
        g = torch.Generator()
        g.manual_seed(sample_seed(self.seed, epoch, ORDER_STREAM))
        return torch.randperm(self.n, generator=g).tolist()


def worker_init(worker_id: int) -> None:
    """One torch thread per worker (the workers are the parallelism) and seeded global RNGs.

    Never call ``cv2.setNumThreads`` here: in a forked worker it tears down the thread pool
    inherited from the parent and deadlocks (observed with opencv 5.1 after the parent had
    decoded video).  The augmentation is reseeded per sample and does not use these RNGs.
    """
    torch.set_num_threads(1)
    seed = torch.initial_seed() % 2**32
    np.random.seed(seed)  # noqa: NPY002 - libraries that draw from the global RNG
    random.seed(seed)


def stage_parts(stage: str | None) -> tuple[str, ...]:
    """The splits a Lightning stage needs (every split for None or an unknown stage)."""
    return {
        "fit": ("train", "val"),
        "validate": ("val",),
        "test": ("test",),
        "predict": ("test",),
    }.get(stage or "", SPLIT_NAMES)


def _coerce_split(split: Split | Mapping[str, Any] | None) -> Split:
    if split is None:
        return PAPER_SPLIT
    if isinstance(split, Split):
        return split
    if isinstance(split, Mapping):
        return Split.from_dict(split)
    raise ConfigError(f"split must be a Split, a mapping or None, got {type(split).__name__}")


class WalkIntentDataModule(L.LightningDataModule):
    """Classification windows of the paper's preparation, split by participant.

    ``data_dir`` None uses the default synthetic dataset (generated on first use by the
    registered generator: :func:`~walkintent.data.api.load_recordings`).  ``cache_dir`` None uses
    :func:`walkintent.data.cache.default_cache_dir`.  ``masks`` None: items ``(image, label)``;
    a mask source name (``"silhouette"``): items ``(image, label, mask)`` (module docstring).
    """

    def __init__(
        self,
        data_dir: Path | str | None = None,
        input_form: str = "dif",
        crop: bool = False,
        image_size: int = DEFAULT_IMAGE_SIZE,
        batch_size: int = 64,
        num_workers: int = 2,
        split: Split | Mapping[str, Any] | None = None,
        seed: int = 0,
        augment: bool = True,
        cache_dir: Path | str | None = None,
        pin_memory: bool = False,
        target_fps: float = 15.0,
        seq_len: int = 40,
        window: int = 4,
        max_snap_s: float = 0.5,
        masks: str | None = None,
        timestamp_tolerance_s: float | None = None,
        bridge_ticks: int = DEFAULT_BRIDGE_TICKS,
        allow_missing_classes: bool = False,
        mask_rejection: str = "sequence",
    ) -> None:
        super().__init__()
        check_form(input_form)
        self.mask_rejection = check_mask_rejection(mask_rejection)
        if masks is not None:
            get_mask_source(masks)  # ConfigError for an unknown source
        check_image_size(image_size)
        if batch_size < 1 or num_workers < 0:
            raise ConfigError("batch_size must be >= 1 and num_workers >= 0")
        if not 1 <= window <= seq_len:
            raise ConfigError(f"window ({window}) must be between 1 and seq_len ({seq_len})")
        self.split = _coerce_split(split)
        self.save_hyperparameters(ignore=["split"])
        self.hparams["split"] = self.split.to_dict()
        # checkpoints load with weights_only=True, which refuses pickled pathlib objects
        for key in ("data_dir", "cache_dir"):
            if isinstance(self.hparams.get(key), Path):
                self.hparams[key] = str(self.hparams[key])
        self.data_dir = None if data_dir is None else Path(data_dir)
        self.input_form = input_form
        self.crop = crop
        self.image_size = image_size
        self.batch_size = batch_size
        self.num_workers = num_workers
        self.seed = seed
        self.augment = augment
        self.pin_memory = pin_memory
        self.max_snap_s = max_snap_s
        self.masks = masks
        self.allow_missing_classes = bool(allow_missing_classes)
        self.params = PrepParams(
            target_fps=target_fps,
            seq_len=seq_len,
            window=window,
            tolerance_s=timestamp_tolerance_s,
            bridge_ticks=bridge_ticks,
        )
        self.cache = FrameCache(cache_dir, self.params)
        self._recordings: Recordings | None = None
        self.datasets: dict[str, WindowDataset] = {}
        self._warned: set[str] = set()

    # -- recordings -----------------------------------------------------------------------------

    @property
    def recordings(self) -> Recordings:
        if self._recordings is None:
            self._recordings = load_recordings(self.data_dir)
            self.split.check(self._recordings.participant_ids())
        return self._recordings

    @property
    def roi(self) -> tuple[int, int, int, int] | None:
        return self.recordings.info.crop_roi if self.crop else None

    def summary(self) -> dict[str, Any]:
        """Counts per split and class (see :func:`summarize`); with ``masks`` also the
        segmentation set's counts (computing the masks into the cache if needed)."""
        return summarize(
            self.recordings, self.split, self.params, self.masks, self.cache,
            mask_rejection=self.mask_rejection,
        )  # fmt: skip

    def _entries(self, part: str) -> list[CachedSequences]:
        """The split's cached sequences; a split in which a class has no sequence is a
        ConfigError naming the class, the trials and the cause (unless
        ``allow_missing_classes``: then a warning)."""
        recordings = self.recordings
        positions = trial_positions(recordings)
        trials = split_trials(recordings, self.split)[part]
        if not trials:
            ids = ", ".join(map(str, self.split.ids(part)))
            raise ConfigError(f"the {part} split has no trials (participants {ids})")
        entries = [self.cache.sequences(t, positions[t.meta.trial_id]) for t in trials]
        given = [
            TrialSequences.of(t, e.labels.tolist(), e.skipped)
            for t, e in zip(trials, entries, strict=True)
        ]
        ids = self.split.ids(part)
        message = check_classes(part, ids, given, self.params.seq_len, self.allow_missing_classes)
        if message is not None and part not in self._warned:
            self._warned.add(part)
            log.warning("%s (allowed by data.allow_missing_classes)", message)
        return entries

    def _mask_entries(self, part: str) -> list[CachedMasks] | None:
        """The masks of :meth:`_entries`' trials (same order), or None without ``masks``."""
        if self.masks is None:
            return None
        recordings = self.recordings
        positions = trial_positions(recordings)
        trials = split_trials(recordings, self.split)[part]
        return [self.cache.masks(t, positions[t.meta.trial_id], self.masks) for t in trials]

    # -- Lightning hooks ------------------------------------------------------------------------

    def prepare_data(self) -> None:
        """Decode every split's selected frames into the cache (single process)."""
        skipped = sum(len(e.skipped) for part in SPLIT_NAMES for e in self._entries(part))
        for part in SPLIT_NAMES:
            self._mask_entries(part)
        if skipped:
            log.warning(
                "%d selected sequences skipped (segment missing, too short or lost to gaps)",
                skipped,
            )

    def _augmenter(self, part: str) -> Augmenter | None:
        """The training split's augmentation (when ``augment``); the others have none."""
        return Augmenter(self.input_form, self.seed) if part == "train" and self.augment else None

    def setup(self, stage: str | None = None) -> None:
        for part in stage_parts(stage):
            if part not in self.datasets:
                self.datasets[part] = self._make_dataset(part)

    def _make_dataset(self, part: str) -> WindowDataset:
        """The dataset of split ``part``, built once by :meth:`setup` (subclasses build theirs)."""
        entries = self._entries(part)
        dataset = WindowDataset(
            entries,
            self.input_form,
            self.image_size,
            self.roi,
            self._augmenter(part),
            self.params.window,
            self._mask_entries(part),
            self.mask_rejection,
        )
        skipped = sum(len(e.skipped) for e in entries)
        if skipped:
            log.warning(
                "%s split: %d selected sequences skipped (missing, too short or lost to gaps)",
                part,
                skipped,
            )
        return dataset

    def rejected_windows(self) -> dict[str, int]:
        """Per split, the windows left out because the mask source rejected one of their
        frames (0 everywhere without ``masks`` or with a source that rejects nothing)."""
        return {part: self._dataset(part).rejected_windows for part in SPLIT_NAMES}

    def _dataset(self, part: str) -> WindowDataset:
        if part not in self.datasets:
            self.setup({"train": "fit", "val": "validate", "test": "test"}[part])
        return self.datasets[part]

    def dataset(self, part: str) -> WindowDataset:
        """The ``part`` split's dataset (``train``, ``val`` or ``test``), set up on first use."""
        return self._dataset(part)

    def unaugmented(self) -> WalkIntentDataModule:
        """A copy reading every split without augmentation, in this process: the windows as the
        walker sees them (int8 calibration). It shares the recordings and the frame cache."""
        view = copy.copy(self)
        view.augment = False
        view.num_workers = 0
        view.datasets = {}
        view._warned = set()
        return view

    def _loader(self, dataset: WindowDataset, sampler: Sampler | None) -> DataLoader:
        generator = torch.Generator()
        generator.manual_seed(self.seed)
        return DataLoader(
            dataset,
            batch_size=self.batch_size,
            sampler=sampler,
            shuffle=False,
            num_workers=self.num_workers,
            persistent_workers=self.num_workers > 0,
            worker_init_fn=worker_init if self.num_workers > 0 else None,
            generator=generator,
            pin_memory=self.pin_memory,
        )

    def train_dataloader(self) -> DataLoader:
        dataset = self._dataset("train")
        return self._loader(dataset, EpochShuffleSampler(len(dataset), self.seed))

    def val_dataloader(self) -> DataLoader:
        return self._loader(self._dataset("val"), None)

    def test_dataloader(self) -> DataLoader:
        return self._loader(self._dataset("test"), None)

    # -- whole trials ---------------------------------------------------------------------------

    def trial_datasets(
        self, part: str = "test", with_masks: bool = False
    ) -> list[TrialWindowDataset]:
        """Every window of each trial of a split (JOY snapped to contacts), for simulations.

        Items are ``(image, label)``; ``with_masks`` (needs ``masks``) adds the window's mask.
        """
        if with_masks and self.masks is None:
            raise ConfigError("trial datasets with masks need the DataModule's masks= source")
        trials = split_trials(self.recordings, self.split)[part]
        return [
            TrialWindowDataset(
                t,
                self.cache.trial_frames(t),
                self.input_form,
                self.image_size,
                self.roi,
                self.params.window,
                max_snap_s=self.max_snap_s,
                masks=self.cache.trial_masks(t, self.masks) if with_masks and self.masks else None,
            )
            for t in trials
        ]

    def test_trials(self) -> list[TrialWindowDataset]:
        return self.trial_datasets("test")
