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

from walkintent.data.sequences import check_tolerance, default_tolerance, downsample_step
from walkintent.errors import WalkIntentError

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
) -> Iterator[Frame]:
    """Keep every ``step``-th frame (0, step, 2·step, ...), the training rule.

    ``by_time``: pick by the frames' ``time_s`` instead, as preparation does for recordings
    with timestamps (format 1.1, :func:`~walkintent.data.sequences.timestamp_selection`): the
    frame nearest each ``1 / target_fps`` tick from the first frame, within ``tolerance_s``
    (default half a source frame period); a tick without one is skipped.  Causal: a frame is
    yielded once the next frame shows that no nearer one can come.
    """
    if not by_time:
        step = downsample_step(source_fps, target_fps)
        for index, frame in enumerate(frames):
            if index % step == 0:
                yield frame
        return
    tolerance = check_tolerance(
        tolerance_s if tolerance_s is not None else default_tolerance(source_fps), target_fps
    )
    start: float | None = None
    held: tuple[int, float, Frame] | None = None  # (tick, distance, frame) of the best so far
    for frame in frames:
        time_s = float(frame[1])
        start = time_s if start is None else start
        tick = round((time_s - start) * target_fps)
        distance = abs(time_s - (start + tick / target_fps))
        if held is not None and held[0] != tick:
            yield held[2]
            held = None
        if distance <= tolerance + 1e-9 and (held is None or distance < held[1]):
            held = (tick, distance, frame)
    if held is not None:
        yield held[2]
