"""Match depth frames to colour frames by header stamp, and find the frames the camera dropped.

Real cameras drop frames, so nothing here counts on indices: each colour frame takes the depth
frame nearest in time, within a tolerance (half a nominal period unless the map says), and a
depth frame is used once (the colour frame closer to it keeps it). A gap between consecutive
colour stamps longer than ``drop_factor`` nominal periods is a drop of ``round(gap / period)
- 1`` frames; these are counted per trial and the per-frame timestamps let the 15 Hz
resampling of format 1.1 pick the nearest frames around them.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from walkintent.data.format import BASE_RATE_HZ


@dataclass(frozen=True)
class Matched:
    colour: np.ndarray  # indices into the recording's colour frames
    depth: np.ndarray  # the matched depth frame of each
    unmatched: int  # colour frames in the span without a depth frame close enough


def nominal_fps(colour_t: np.ndarray, given: float | None) -> float:
    """The map's rate, or the median frame period's, rounded to a multiple of 15 Hz."""
    if given is not None:
        return given
    periods = np.diff(colour_t)
    periods = periods[periods > 0]
    if periods.size == 0:
        return 30.0
    measured = 1e9 / float(np.median(periods))
    return max(BASE_RATE_HZ, BASE_RATE_HZ * round(measured / BASE_RATE_HZ))


def match_depth(colour_t: np.ndarray, depth_t: np.ndarray, max_offset_ns: float) -> Matched:
    """Pair each colour stamp with its nearest depth stamp within ``max_offset_ns``."""
    pos = np.searchsorted(depth_t, colour_t)
    left = np.clip(pos - 1, 0, len(depth_t) - 1)
    right = np.clip(pos, 0, len(depth_t) - 1)
    take_right = np.abs(depth_t[right] - colour_t) < np.abs(depth_t[left] - colour_t)
    nearest = np.where(take_right, right, left)
    offset = np.abs(depth_t[nearest] - colour_t)
    ok = offset <= max_offset_ns
    # One depth frame per colour frame: the closest colour frame keeps a shared one.
    best: dict[int, int] = {}
    for i in np.flatnonzero(ok):
        j = int(nearest[i])
        if j not in best or offset[i] < offset[best[j]]:
            best[j] = int(i)
    colour_idx = np.asarray(sorted(best.values()), dtype=np.int64)
    depth_idx = nearest[colour_idx].astype(np.int64)
    return Matched(colour_idx, depth_idx, int(len(colour_t) - len(colour_idx)))


def dropped_frames(t_ns: np.ndarray, fps: float, factor: float = 1.5) -> tuple[int, int]:
    """(gaps, frames missing in them): gaps longer than ``factor`` nominal periods."""
    period = 1e9 / fps
    gaps = np.diff(np.asarray(t_ns, dtype=np.int64)).astype(np.float64)
    long = gaps[gaps > factor * period]
    return int(long.size), int(np.sum(np.rint(long / period) - 1))
