"""Approach 4 on kinematics: whole-trial clips of per-tick kinematic features instead of frames.

The clips are planned exactly as :mod:`walkintent.data.clips` plans the window encoder's (the
same windows, labels, label source, anticipation horizon, ``since_s``, warm-up, loss mask,
class-balanced sampling), so a kinematic decoder and a frame decoder train and are scored on the
very same decisions. Where a frame clip holds each window's image, a kinematic clip holds the
kinematic feature vector of the window's last tick (``NaN`` where that tick is not valid):
items are ``(features float32 [L, F], labels int64 [L], loss_mask bool [L], since_s float32
[L])``.

The stream of a trial comes from :func:`kinematic_stream`: ``depth`` (leg kinematics measured
from the depth frames and leg masks, what a real walker has) or ``truth`` (the generator's
ground truth, synthetic datasets only: the kinematic ceiling), optionally with the walker's
odometry. No frame is decoded.
"""

from __future__ import annotations

import logging
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import torch

from walkintent.data.augment import sample_seed
from walkintent.data.cache import PrepParams
from walkintent.data.clip_datamodule import ClipDataModule
from walkintent.data.clips import ClipOptions, PlannedClips
from walkintent.data.datasets import ItemKey
from walkintent.data.format import TrialRecording
from walkintent.data.sequences import FrameSelection
from walkintent.data.splits import SPLIT_NAMES
from walkintent.errors import ConfigError, WalkIntentError
from walkintent.kinematics import streams
from walkintent.kinematics.mirror import mirror_labels, mirror_layout
from walkintent.kinematics.prepare import prepare_depth_streams
from walkintent.vocab import KINEMATIC_SOURCES  # the config's temporal.kinematics

log = logging.getLogger(__name__)

__all__ = [
    "KINEMATIC_SOURCES",
    "KinematicClipDataModule",
    "KinematicClipDataset",
    "feature_stats",
    "kinematic_stream",
    "tick_features",
]


def kinematic_stream(
    trial: TrialRecording,
    source: str = "depth",
    odometry: bool = False,
    params: PrepParams | None = None,
    pelvis: bool = False,
) -> Any:
    """The trial's :class:`~walkintent.kinematics.features.KinematicStream` from ``source``
    (``depth`` or ``truth``) at ``params``' 15 Hz frames, with the walker's odometry features
    when ``odometry`` and (truth only) the pelvis when ``pelvis``. A trial without the source
    (no truth on real data) is a one-line error naming it."""
    if source == "depth":
        if pelvis:
            raise ConfigError("the pelvis features exist only in the generator's truth")
        return streams.depth_stream(trial, params, odometry=odometry)
    if source == "truth":
        stream = streams.truth_stream(trial, params, odometry=odometry, extras=pelvis)
        if stream is None:
            raise ConfigError(
                f"{trial.path}: no truth/kinematics.npz (temporal.kinematics: truth needs a "
                "synthetic dataset with the generator's truth; `walkintent data truth` adds it)"
            )
        return stream
    raise ConfigError(f"unknown kinematic source {source!r}; choose one of depth, truth")


def _module() -> Any:
    """This module, looked up at call time (tests replace :func:`kinematic_stream`)."""
    import sys

    return sys.modules[__name__]


def tick_features(stream: Any, selection: FrameSelection, where: str) -> np.ndarray:
    """float32 ``[K, F]``: the stream's values at each of the trial's ``K`` kept 15 Hz frames
    (the frame cache's whole-trial entry), ``NaN`` where not valid.

    A stream has one row per kept frame, or one per tick from the first (gap ticks included);
    anything else does not line up with the frames and is an error naming ``where``.
    """
    values = np.array(stream.values, dtype=np.float32, copy=True)
    if values.ndim != 2:
        raise WalkIntentError(f"{where}: kinematic values must be [T, F], got {values.shape}")
    valid = np.asarray(stream.valid, dtype=bool)
    if valid.shape == values.shape[:1]:
        valid = np.repeat(valid[:, None], values.shape[1], axis=1)
    if valid.shape != values.shape:
        raise WalkIntentError(f"{where}: valid flags {valid.shape} for values {values.shape}")
    values[~valid] = np.nan
    kept = len(selection.rgb)
    if len(values) == kept:
        return values
    if len(values) == selection.n_ticks:
        return values[np.asarray(selection.ticks, dtype=np.int64)]
    raise WalkIntentError(
        f"{where}: {len(values)} kinematic ticks for {kept} kept 15 Hz frames "
        f"({selection.n_ticks} ticks): the stream does not line up with the frames"
    )


def feature_stats(features: Sequence[np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    """Per-feature mean and standard deviation over every valid tick of ``features``
    (float64; a feature never valid gets mean 0, std 1)."""
    if not features:
        raise ConfigError("no trial to compute the kinematic feature statistics on")
    stack = np.concatenate([np.asarray(f, dtype=np.float64) for f in features])
    count = np.isfinite(stack).sum(axis=0)
    safe = np.where(np.isfinite(stack), stack, 0.0)
    mean = np.divide(safe.sum(axis=0), count, out=np.zeros(stack.shape[1]), where=count > 0)
    centred = np.where(np.isfinite(stack), stack - mean, 0.0)
    var = np.divide((centred**2).sum(axis=0), count, out=np.ones(stack.shape[1]), where=count > 0)
    std = np.sqrt(var)
    return mean, np.where(std > 1e-8, std, 1.0)


class KinematicClipDataset(PlannedClips):
    """Clips of per-window kinematic features of whole trials (module docstring).

    ``features[k]`` is trial ``k``'s :func:`tick_features`; ``selections[k]`` its 15 Hz frame
    selection (``PrepParams.frames``).  With ``mirror`` > 0 (training), each item is the
    left/right mirror (:mod:`walkintent.kinematics.mirror`, the features laid out as ``names``)
    with that probability, drawn from ``(seed, epoch, index)`` alone, so it repeats with the seed
    whatever the order of the draws.
    """

    def __init__(
        self,
        trials: Sequence[TrialRecording],
        features: Sequence[np.ndarray],
        selections: Sequence[FrameSelection],
        options: ClipOptions = ClipOptions(),
        *,
        names: Sequence[str] | None = None,
        mirror: float = 0.0,
        seed: int = 0,
    ) -> None:
        if not len(trials) == len(features) == len(selections):
            raise ValueError("one feature array and one selection per trial")
        if not 0.0 <= mirror <= 1.0:
            raise ValueError(f"mirror is a probability, got {mirror!r}")
        if mirror > 0 and names is None:
            raise ValueError("mirroring needs the feature names")
        self.features = [np.asarray(f, dtype=np.float32) for f in features]
        self.mirror, self.seed = float(mirror), int(seed)
        self._mirror = mirror_layout(names) if mirror > 0 and names is not None else None
        super().__init__(
            trials,
            [s.rgb for s in selections],
            [s.ticks if s.by_timestamp else None for s in selections],
            options,
        )

    @property
    def num_features(self) -> int:
        return int(self.features[0].shape[1]) if self.features else 0

    def __getitem__(
        self, key: ItemKey
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
        epoch, index = key if isinstance(key, tuple) else (0, key)
        index = int(index)
        if index < 0:
            index += len(self)
        trial = int(self.clips[index, 0])
        values = self.features[trial][self.window_ends(index)]
        labels = self.plan.clip_labels(index).astype(np.int64)
        if self.mirrored(int(epoch), index):
            source, sign = self._mirror  # type: ignore[misc]
            values, labels = values[:, source] * sign, mirror_labels(labels)
        return (
            torch.from_numpy(np.ascontiguousarray(values, dtype=np.float32)),
            torch.from_numpy(labels),
            torch.from_numpy(self.loss_mask[index].copy()),
            torch.from_numpy(self.plan.clip_since(index).astype(np.float32)),
        )

    def mirrored(self, epoch: int, index: int) -> bool:
        """Whether item ``(epoch, index)`` is the mirrored clip (never when ``mirror`` is 0)."""
        if self._mirror is None:
            return False
        draw = np.random.default_rng(sample_seed(self.seed, epoch, index)).random()
        return bool(draw < self.mirror)


class KinematicClipDataModule(ClipDataModule):
    """:class:`ClipDataModule` with kinematic feature clips (module docstring); ``kinematics``
    is the stream's source (``depth`` or ``truth``), ``odometry`` adds the walker's odometry.

    No image augmentation (the features are measurements, not images); ``mirror`` is the share of
    training clips given as their left/right mirror (:mod:`walkintent.kinematics.mirror`).
    ``input_form``, ``image_size`` and ``crop`` are kept only for the run's contract.
    """

    def __init__(
        self,
        data_dir: Path | str | None = None,
        *,
        kinematics: str = "depth",
        odometry: bool = False,
        pelvis: bool = False,
        mirror: float = 0.0,
        **kwargs: Any,
    ) -> None:
        if kinematics not in KINEMATIC_SOURCES:
            raise ConfigError(
                f"temporal.kinematics must be one of {', '.join(KINEMATIC_SOURCES)}; "
                f"got {kinematics!r}"
            )
        super().__init__(data_dir, **kwargs)
        # The configured workers measure the depth streams before training (prepare_data);
        # the loaders need none: a clip is a slice of an array in memory, workers only cost.
        self.prepare_workers = self.num_workers
        self.num_workers = 0
        self.kinematics = kinematics
        self.odometry = bool(odometry)
        self.pelvis = bool(pelvis)
        self.mirror = float(mirror)
        self.hparams.update(
            kinematics=kinematics, odometry=self.odometry, pelvis=self.pelvis, mirror=self.mirror
        )
        self._features: dict[str, np.ndarray] = {}
        self._depth_measured = False
        self.feature_names: list[str] = []

    def trial_features(self, trial: TrialRecording) -> np.ndarray:
        """float32 ``[K, F]`` features of one trial at its kept 15 Hz frames (memoised)."""
        trial_id = trial.meta.trial_id
        if trial_id not in self._features:
            stream = _module().kinematic_stream(
                trial, self.kinematics, self.odometry, self.params, self.pelvis
            )
            names = list(stream.names)
            if self.feature_names and names != self.feature_names:
                raise WalkIntentError(f"trial {trial_id}: kinematic features {names} differ "
                                      f"from the other trials' {self.feature_names}")  # fmt: skip
            self.feature_names = names
            where = f"{getattr(trial, 'path', trial_id)}"
            self._features[trial_id] = tick_features(stream, self.params.frames(trial), where)
        return self._features[trial_id]

    def prepare_data(self) -> None:
        """Compute (or read from their cache) every split's kinematic streams; no frame. Depth
        streams not cached yet are measured first in ``data.num_workers`` processes."""
        self._measure_depth_streams()
        for part in SPLIT_NAMES:
            for trial in self._trials(part):
                self.trial_features(trial)
        log.info("kinematic streams ready: %d trials", len(self._features))

    def _measure_depth_streams(self) -> None:
        """Every split's depth streams not cached yet, measured in ``prepare_workers``
        processes, once: the network's normalisation (:meth:`feature_stats`) needs them before
        ``prepare_data`` runs."""
        if self.kinematics != "depth" or self._depth_measured:
            return
        trials = [t for part in SPLIT_NAMES for t in self._trials(part)]
        prepare_depth_streams(trials, self.params, workers=self.prepare_workers)
        self._depth_measured = True

    def feature_stats(self) -> tuple[np.ndarray, np.ndarray]:
        """The training split's per-feature mean and standard deviation."""
        self._measure_depth_streams()
        return feature_stats([self.trial_features(t) for t in self._trials("train")])

    def num_features(self) -> int:
        trials = self._trials("train")
        return int(self.trial_features(trials[0]).shape[1])

    def _make_dataset(self, part: str) -> KinematicClipDataset:  # type: ignore[override]
        trials = self._trials(part)
        return KinematicClipDataset(
            trials,
            [self.trial_features(t) for t in trials],
            [self.params.frames(t) for t in trials],
            self._clip_options(part),
            names=self.feature_names,
            mirror=self.mirror if part == "train" else 0.0,
            seed=self.seed,
        )

    def summary(self) -> dict[str, Any]:
        result = super().summary()
        result["kinematics"] = {
            "source": self.kinematics,
            "odometry": self.odometry,
            "pelvis": self.pelvis,
            "features": list(self.feature_names),
        }
        return result


def stream_info(
    names: Sequence[str], source: str, odometry: bool, pelvis: bool = False
) -> Mapping[str, Any]:
    """What a kinematic model's contract records about its input stream."""
    return {"input_stream": "kinematics", "kinematics": source, "odometry": bool(odometry),
            "pelvis": bool(pelvis), "kinematic_features": list(names)}  # fmt: skip
