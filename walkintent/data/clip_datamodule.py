"""Approach 4's DataModule: whole-trial clips (:mod:`walkintent.data.clips`) per split.

Batches are the default collate of :class:`~walkintent.data.clips.ClipDataset` items:
``images float32 [B, L, 3, S, S]``, ``labels int64 [B, L]``, ``loss_mask bool [B, L]``,
``since_s float32 [B, L]``, with ``L = clip_len`` for training and ``eval_clip_len`` for
validation/test (every item of a split has the same length: short trials are padded).

* train: clips every ``clip_stride`` windows (``cover=False``), augmented once per clip when
  ``augment``, drawn by :class:`~walkintent.data.clips.EpochWeightedSampler` with class-balanced
  (``balanced``) or uniform weights, ``len(clips)`` draws per epoch;
* val/test: ``eval_clip_len`` clips that give every window its loss exactly once
  (``cover=True``), in order, no augmentation.  Their batch holds
  ``max(1, batch_size * clip_len // eval_clip_len)`` clips, so that a validation batch holds
  about as many windows (and memory) as a training batch.

The paper's balanced 40-frame set is untouched: :meth:`summary` is the parent's (its counts)
plus ``clips``, counted from the labels alone.
"""

from __future__ import annotations

import logging
from pathlib import Path
from typing import Any

from torch.utils.data import DataLoader, Sampler

from walkintent.data.clips import (
    ClipDataset,
    ClipOptions,
    ClipPlan,
    EpochWeightedSampler,
    plan_clips,
)
from walkintent.data.datamodule import WalkIntentDataModule, worker_init
from walkintent.data.format import TrialRecording
from walkintent.data.labels import LABEL_SOURCES
from walkintent.data.schema import CLASSES
from walkintent.data.splits import SPLIT_NAMES
from walkintent.data.summary import split_trials
from walkintent.errors import ConfigError

log = logging.getLogger(__name__)


class ClipDataModule(WalkIntentDataModule):
    """Whole-trial clips of the train/val/test participants (module docstring).

    The clip options are the config's ``temporal`` section: ``clip_len``, ``clip_stride``,
    ``eval_clip_len``, ``warmup`` (an int: resolve the config's None to the head's default
    before), ``label_source``, ``anticipation_s`` and ``balanced``; every other keyword argument
    is :class:`WalkIntentDataModule`'s, passed on as it is (``masks`` must stay None: clips have
    no masks), so its signature is written once.
    """

    def __init__(
        self,
        data_dir: Path | str | None = None,
        *,
        clip_len: int = 24,
        clip_stride: int = 8,
        eval_clip_len: int = 96,
        warmup: int = 0,
        label_source: str = "joy_snapped",
        anticipation_s: float = 0.0,
        balanced: bool = True,
        **kwargs: Any,
    ) -> None:
        if kwargs.get("masks") is not None:
            raise ConfigError("approach 4's clips have no masks (masks must be None)")
        if warmup is None:
            raise ConfigError(
                "temporal.warmup None must be resolved to the head's default "
                "before building the clip DataModule"
            )
        if clip_len < 1 or clip_stride < 1 or eval_clip_len < 1:
            raise ConfigError(
                f"clip_len ({clip_len}), clip_stride ({clip_stride}) and "
                f"eval_clip_len ({eval_clip_len}) must be >= 1"
            )
        for key, value in (("clip_len", clip_len), ("eval_clip_len", eval_clip_len)):
            if not 0 <= warmup < value:
                raise ConfigError(
                    f"warmup ({warmup}) must be between 0 and {key} - 1 ({value - 1})"
                )
        if label_source not in LABEL_SOURCES:
            raise ConfigError(
                f"unknown label source {label_source!r} (expected one of {list(LABEL_SOURCES)})"
            )
        if anticipation_s < 0:
            raise ConfigError(f"anticipation_s must be >= 0, got {anticipation_s}")
        super().__init__(data_dir, **kwargs)
        temporal = {
            "clip_len": int(clip_len),
            "clip_stride": int(clip_stride),
            "eval_clip_len": int(eval_clip_len),
            "warmup": int(warmup),
            "label_source": str(label_source),
            "anticipation_s": float(anticipation_s),
            "balanced": bool(balanced),
        }
        self.hparams.update(temporal)
        self.clip_len = temporal["clip_len"]
        self.clip_stride = temporal["clip_stride"]
        self.eval_clip_len = temporal["eval_clip_len"]
        self.warmup = temporal["warmup"]
        self.label_source = temporal["label_source"]
        self.anticipation_s = temporal["anticipation_s"]
        self.balanced = temporal["balanced"]
        self.datasets: dict[str, ClipDataset] = {}  # type: ignore[assignment]

    # -- trials ---------------------------------------------------------------------------------

    def _trials(self, part: str) -> list[TrialRecording]:
        trials = split_trials(self.recordings, self.split)[part]
        if not trials:
            ids = ", ".join(map(str, self.split.ids(part)))
            raise ConfigError(f"the {part} split has no trials (participants {ids})")
        return trials

    def _clip_options(self, part: str) -> ClipOptions:
        """Training clips every ``clip_stride`` windows; evaluation clips cover each window."""
        train = part == "train"
        return ClipOptions(
            window=self.params.window,
            clip_len=self.clip_len if train else self.eval_clip_len,
            stride=self.clip_stride,
            warmup=self.warmup,
            label_source=self.label_source,
            anticipation_s=self.anticipation_s,
            max_snap_s=self.max_snap_s,
            cover=not train,
        )

    def clip_plan(self, part: str) -> ClipPlan:
        """The clips of a split from the trials' labels alone (no frame decoded)."""
        trials = self._trials(part)
        selections = [self.params.frames(t) for t in trials]  # by timestamp when it has them
        frames = [s.rgb for s in selections]
        ticks = [s.ticks if s.by_timestamp else None for s in selections]
        return plan_clips(trials, frames, self._clip_options(part), ticks)

    def summary(self) -> dict[str, Any]:
        """The parent's counts (the paper's balanced set) plus ``clips``: per split the number
        of clips and the loss windows per class (and ``total``), from the labels alone."""
        result = super().summary()
        clips: dict[str, Any] = {}
        for part in SPLIT_NAMES:
            plan = self.clip_plan(part)
            counts = plan.class_counts()
            clips[part] = {
                "clips": len(plan.clips),
                "clip_len": plan.clip_len,
                "loss_windows": {**counts, "total": sum(counts[c] for c in CLASSES)},
            }
        result["clips"] = clips
        return result

    # -- Lightning hooks ------------------------------------------------------------------------

    def prepare_data(self) -> None:
        """Decode every trial of every split into the whole-trial frame cache (one process)."""
        trials = [t for part in SPLIT_NAMES for t in self._trials(part)]
        for trial in trials:
            self.cache.trial_frames(trial)
        log.info("whole-trial frame cache ready: %d trials", len(trials))

    def _make_dataset(self, part: str) -> ClipDataset:  # type: ignore[override]
        trials = self._trials(part)
        dataset = ClipDataset(
            trials,
            [self.cache.trial_frames(t) for t in trials],
            self.input_form,
            self.image_size,
            self.roi,
            self._clip_options(part),
            self._augmenter(part),
        )
        self._check_clip_classes(part, trials, dataset.class_counts())
        return dataset

    def _check_clip_classes(
        self, part: str, trials: list[TrialRecording], counts: dict[str, int]
    ) -> None:
        """A split whose clips have no loss window of a class is a ConfigError (as the
        classification sequences), unless ``allow_missing_classes``."""
        missing = [name for name in CLASSES if counts.get(name, 0) == 0]
        if not missing:
            return
        ids = ", ".join(map(str, self.split.ids(part)))
        names = ", ".join(t.meta.trial_id for t in trials[:4])
        more = f" and {len(trials) - 4} more" if len(trials) > 4 else ""
        message = (
            f"the {part} split (participants {ids}) has no {' / '.join(missing)} loss window in "
            f"its clips (trials {names}{more}; label source {self.label_source}: the labels "
            "never hold that class in a gap-free run of windows); allow it with --set "
            "data.allow_missing_classes=true"
        )
        if not self.allow_missing_classes:
            raise ConfigError(message)
        log.warning("%s (allowed by data.allow_missing_classes)", message)

    def _dataset(self, part: str) -> ClipDataset:  # type: ignore[override]
        if part not in self.datasets:
            self.setup({"train": "fit", "val": "validate", "test": "test"}[part])
        return self.datasets[part]

    def rejected_windows(self) -> dict[str, int]:
        """Clips have no masks, so nothing is rejected."""
        return dict.fromkeys(SPLIT_NAMES, 0)

    @property
    def eval_batch_size(self) -> int:
        """Clips per validation/test batch: about as many windows as a training batch."""
        return max(1, self.batch_size * self.clip_len // self.eval_clip_len)

    def _eval_loader(self, dataset: ClipDataset) -> DataLoader:
        loader = self._loader(dataset, None)
        if loader.batch_size == self.eval_batch_size:
            return loader
        return DataLoader(
            dataset,
            batch_size=self.eval_batch_size,
            shuffle=False,
            num_workers=loader.num_workers,
            persistent_workers=loader.persistent_workers,
            worker_init_fn=worker_init if loader.num_workers > 0 else None,
            generator=loader.generator,
            pin_memory=loader.pin_memory,
        )

    def train_dataloader(self) -> DataLoader:
        dataset = self._dataset("train")
        sampler: Sampler = EpochWeightedSampler(dataset.clip_weights(self.balanced), self.seed)
        return self._loader(dataset, sampler)

    def val_dataloader(self) -> DataLoader:
        return self._eval_loader(self._dataset("val"))

    def test_dataloader(self) -> DataLoader:
        return self._eval_loader(self._dataset("test"))
