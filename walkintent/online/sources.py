"""Frame sources for the online decoder: a video file or a live camera, and the rate adapter.

A source yields ``(frame, time_s)`` with ``frame`` ``uint8 [H, W, 3]`` **RGB** (OpenCV reads
BGR; it is converted here, once).  Cameras and files run at the camera rate (30 Hz);
:func:`downsample` brings them to the contract's rate with the rule training used
(:func:`~walkintent.data.sequences.downsample_step`: keep camera frames 0, step, 2·step, ...),
so the decoder sees the same frame spacing as the network did.

Timestamps: a file's come from its frame rate (``index / fps``, exact and repeatable); a
camera's from a monotonic clock, zero at its first frame (a camera's nominal rate is not its
real one).
"""

from __future__ import annotations

import time
from collections.abc import Callable, Iterable, Iterator
from pathlib import Path
from types import TracebackType

import cv2
import numpy as np

from walkintent.data.sequences import (
    TIME_EPS,
    assign_frames,
    default_tolerance,
    downsample_step,
    nearest_frames,
    tick_times,
)
from walkintent.errors import WalkIntentError
from walkintent.timing import DEFAULT_BRIDGE_TICKS, check_bridge_ticks, check_tolerance

__all__ = ["FrameSource", "camera_frames", "downsample", "open_source", "video_frames"]

Frame = tuple[np.ndarray, float]


class FrameSource:
    """The RGB frames of one opened ``cv2.VideoCapture``, with its frame rate.

    The capture is opened (and checked) on construction, so a bad file fails before any model
    work; it is released when iteration ends or stops early, on :meth:`close`, or on leaving a
    ``with`` block.  Iterate it once.
    """

    def __init__(
        self,
        capture: cv2.VideoCapture,
        name: str,
        fps: float | None = None,
        clock: Callable[[], float] | None = None,
    ) -> None:
        if not capture.isOpened():
            capture.release()
            hint = "corrupt, or not a video?" if clock is None else "no such camera, or in use?"
            raise WalkIntentError(f"{name}: OpenCV cannot open it ({hint})")
        self.name = name
        self.fps = float(fps) if fps is not None else float(capture.get(cv2.CAP_PROP_FPS) or 0.0)
        if not self.fps > 0:
            capture.release()
            raise WalkIntentError(f"{name}: reports no frame rate; give the source's fps")
        self._capture = capture
        self._clock = clock

    def __iter__(self) -> Iterator[Frame]:
        try:
            index, start = 0, None
            while True:
                ok, bgr = self._capture.read()
                if not ok:
                    break
                if self._clock is None:
                    time_s = index / self.fps
                else:
                    now = self._clock()
                    start = now if start is None else start
                    time_s = now - start
                yield cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB), time_s
                index += 1
            if index == 0:
                raise WalkIntentError(f"{self.name}: no frame could be read")
        finally:
            self.close()

    def close(self) -> None:
        self._capture.release()

    def __enter__(self) -> FrameSource:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        traceback: TracebackType | None,
    ) -> None:
        self.close()


def video_frames(path: Path | str, fps: float | None = None) -> FrameSource:
    """A video file's frames, timed by the file's frame rate (or ``fps``)."""
    path = Path(path)
    if not path.is_file():
        raise WalkIntentError(f"{path}: no such video file")
    return FrameSource(cv2.VideoCapture(str(path)), str(path), fps)


def camera_frames(
    index: int, fps: float | None = None, clock: Callable[[], float] = time.monotonic
) -> FrameSource:
    """A live camera's frames, timed by ``clock``; ``fps`` overrides the rate it reports."""
    return FrameSource(cv2.VideoCapture(int(index)), f"camera {index}", fps, clock)


def open_source(source: Path | str | int, fps: float | None = None) -> FrameSource:
    """An integer (or a string of digits) is a camera index, anything else a video file.

    A video file named only with digits is reached as ``./0``.
    """
    if isinstance(source, int) or (isinstance(source, str) and source.isdigit()):
        return camera_frames(int(source), fps)
    return video_frames(source, fps)


def downsample(
    frames: Iterable[Frame],
    source_fps: float,
    target_fps: float = 15.0,
    *,
    by_time: bool = False,
    tolerance_s: float | None = None,
    bridge_ticks: int = DEFAULT_BRIDGE_TICKS,
) -> Iterator[Frame]:
    """Keep every ``step``-th frame (0, step, 2·step, ...), the training rule.

    ``by_time``: pick by the frames' ``time_s`` instead, as preparation does for recordings
    with timestamps (format 1.1, :func:`~walkintent.data.sequences.timestamp_selection`, the
    same frames): the frame nearest each ``1 / target_fps`` tick from the first frame, within
    ``tolerance_s`` (default one source frame period), one tick per frame; a gap of at most
    ``bridge_ticks`` ticks is filled with the nearest frames, a longer one is skipped.  Causal
    with a look-ahead: a tick is yielded once a frame later than the next tick's tolerance has
    arrived (about 1.5 ticks at 30 fps), later after a gap that may be bridged.
    """
    if not by_time:
        step = downsample_step(source_fps, target_fps)
        for index, frame in enumerate(frames):
            if index % step == 0:
                yield frame
        return
    tolerance = check_tolerance(
        tolerance_s if tolerance_s is not None else default_tolerance(source_fps, target_fps),
        target_fps,
    )
    yield from _by_time(iter(frames), target_fps, tolerance, check_bridge_ticks(bridge_ticks))


#: Ticks before the one being decided that its assignment looks at (conflicts chain back).
_LOOK_BACK = 3


def _by_time(
    frames: Iterator[Frame], target_fps: float, tolerance: float, bridge_ticks: int
) -> Iterator[Frame]:
    buffer: list[Frame] = []
    times: list[float] = []
    start: float | None = None
    tick = 0  # the next tick to decide
    missing: list[int] = []  # ticks missing since the last kept one
    kept_any = False

    def tick_time(k: int) -> float:
        assert start is not None
        return start + k / target_fps

    def decide(k: int, end: int | None) -> tuple[int, bool]:
        lo = max(0, k - _LOOK_BACK)
        hi = k + 2 if end is None else min(k + 2, end)
        ticks_t = start + np.arange(lo, hi, dtype=np.float64) / target_fps
        chosen, ok = assign_frames(np.asarray(times), ticks_t, tolerance)
        return int(chosen[k - lo]), bool(ok[k - lo])

    def settle(k: int, end: int | None = None) -> Iterator[Frame]:
        nonlocal kept_any, missing
        chosen, ok = decide(k, end)
        if not ok:
            missing.append(k)
            return
        if kept_any and 0 < len(missing) <= bridge_ticks:  # a bridged gap: nearest frames
            stamps = np.asarray(times)
            for m in missing:
                yield buffer[int(nearest_frames(stamps, np.array([tick_time(m)]))[0])]
        missing = []
        kept_any = True
        yield buffer[chosen]

    def trim() -> None:
        keep_from = tick_time(min([tick - _LOOK_BACK, *missing]) - 1) - tolerance
        drop = 0
        while drop < len(times) - 2 and times[drop + 1] < keep_from:
            drop += 1
        if drop:
            del buffer[:drop], times[:drop]

    for frame in frames:
        time_s = float(frame[1])
        start = time_s if start is None else start
        buffer.append(frame)
        times.append(time_s)
        while time_s > tick_time(tick + 1) + tolerance + TIME_EPS:
            yield from settle(tick)
            tick += 1
        trim()
    if start is None:
        return
    last = len(tick_times(np.asarray([start, times[-1]]), target_fps, tolerance))
    while tick < last:
        yield from settle(tick, last)
        tick += 1
