"""The mask sources: named ways of getting a trial's per-frame leg masks.

The frame cache (:mod:`walkintent.data.cache`) stores the masks a source returns; it sits below
this package and takes a :class:`MaskSource` object, or a name it looks up here only when asked
(``masks="depth"``), so importing :mod:`walkintent.data` registers nothing and imports nothing
of :mod:`walkintent.masks`.  Built in: ``"silhouette"`` (the synthetic datasets' rendered leg
silhouettes) and ``"depth"`` (masks computed from the depth frames,
:mod:`walkintent.masks.source`); another source plugs in with :func:`register_mask_source`.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from walkintent import vocab
from walkintent.data.format import TrialRecording
from walkintent.errors import ConfigError
from walkintent.masks.source import (
    DEPTH_SOURCE_VERSION,
    read_depth_masks,
    read_depth_masks_flagged,
    source_params,
)

#: ``(trial, camera_frames int64 [N]) -> bool [N, H, W]``, or None when the trial has none.
MaskReader = Callable[[TrialRecording, np.ndarray], "np.ndarray | None"]
#: ``(trial, camera_frames int64 [N]) -> (bool [N, H, W], rejected bool [N])``, or None.
FlaggedMaskReader = Callable[[TrialRecording, np.ndarray], "tuple[np.ndarray, np.ndarray] | None"]


@dataclass(frozen=True)
class MaskSource:
    """A named way of getting a trial's per-frame leg masks.

    ``missing`` completes the error line ``<trial folder>: <missing>`` raised when ``read``
    returns None for a trial.  A source that can tell corrupted frames apart gives
    ``read_flagged`` too (the masks and a per-frame ``rejected`` flag, rejected masks all False);
    the cache then uses it instead of ``read`` and keeps the flags
    (:attr:`walkintent.data.cache.CachedMasks.rejected`), so datasets leave the windows with a
    rejected frame out.  ``version`` and ``params`` are part of the cache key: bump the version
    (or change a parameter) whenever the masks a source returns change.
    """

    name: str
    read: MaskReader
    missing: str
    version: int = 1
    params: Mapping[str, Any] = field(default_factory=dict)
    read_flagged: FlaggedMaskReader | None = None

    def key(self) -> dict[str, Any]:
        return {"name": self.name, "version": self.version, "params": dict(self.params)}


#: Registered mask sources by name (the DataModule's ``masks=`` argument).
MASK_SOURCES: dict[str, MaskSource] = {}


def register_mask_source(source: MaskSource) -> MaskSource:
    """Add (or replace) a mask source under ``source.name``; from then on the config accepts
    the name (``focus.masks``, ``segmentation.masks``: :data:`walkintent.vocab.MASK_SOURCES`)."""
    MASK_SOURCES[source.name] = source
    vocab.MASK_SOURCES.add(source.name)
    return source


def get_mask_source(name: str | MaskSource) -> MaskSource:
    """The registered source of that name (ConfigError naming the known ones otherwise)."""
    if isinstance(name, MaskSource):
        return name
    source = MASK_SOURCES.get(name)
    if source is None:
        known = ", ".join(sorted(MASK_SOURCES))
        raise ConfigError(f"unknown mask source {name!r}; expected one of {known}")
    return source


def _silhouette_masks(trial: TrialRecording, camera_frames: np.ndarray) -> np.ndarray | None:
    return trial.read_silhouette(camera_frames.tolist())


SILHOUETTE = register_mask_source(
    MaskSource(
        "silhouette",
        _silhouette_masks,
        "the dataset has no silhouettes, which masks='silhouette' needs (real data: use "
        "masks='depth', masks computed from the depth frames)",
    )
)

#: Masks computed from the depth frames (floor and background removed, corrupted frames all
#: False: see :mod:`walkintent.masks`); works on real and synthetic data alike.
DEPTH = register_mask_source(
    MaskSource(
        "depth",
        read_depth_masks,
        "the trial has no depth frames, which masks='depth' needs",
        version=DEPTH_SOURCE_VERSION,
        params=source_params(),
        read_flagged=read_depth_masks_flagged,
    )
)
