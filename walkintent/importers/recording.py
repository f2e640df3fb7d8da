"""What any source (a bag, a video) gives the import pipeline: stamped frames and label tracks.

Times are integer nanoseconds on the source's own clock (a bag's header stamps); the pipeline
turns them into seconds since each trial's first frame when it writes the trial.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np


@dataclass
class Track:
    """A label (or value) that holds from each stamp until the next one (zero-order hold)."""

    t_ns: np.ndarray  # int64, non-decreasing
    classes: np.ndarray  # int class indices

    def at(self, times_ns: np.ndarray) -> np.ndarray:
        """The class at each time: the last change at or before it (stop before the first)."""
        order = np.argsort(self.t_ns, kind="stable")
        t, c = self.t_ns[order], self.classes[order]
        idx = np.searchsorted(t, times_ns, side="right") - 1
        out = np.zeros(len(times_ns), dtype=np.int64)
        ok = idx >= 0
        out[ok] = c[idx[ok]]
        return out


@dataclass
class Intrinsics:
    width: int
    height: int
    fx: float
    fy: float
    cx: float
    cy: float
    distortion_model: str = ""
    distortion: tuple[float, ...] = ()

    def scaled(self, width: int, height: int) -> Intrinsics:
        """The same lens for frames resized to ``width`` x ``height``."""
        sx, sy = width / self.width, height / self.height
        return Intrinsics(
            width,
            height,
            self.fx * sx,
            self.fy * sy,
            self.cx * sx,
            self.cy * sy,
            self.distortion_model,
            self.distortion,
        )


@dataclass
class Recording:
    """One source's frames (already decoded, registered and resized) and its label tracks."""

    source: Path
    colour_t: np.ndarray  # int64 ns, one per colour frame, sorted
    colour: list[np.ndarray]  # uint8 RGB [H, W, 3]
    depth_t: np.ndarray  # int64 ns, sorted
    depth: list[np.ndarray]  # uint16 [H, W] in units of depth_scale_mm
    depth_scale_mm: float
    intrinsics: Intrinsics | None
    joy: Track | None
    vel: Track | None
    topics: dict[str, str] = field(default_factory=dict)  # role -> topic (or file) name
