"""``import video``: an RGB video, a depth array (or video) and a labels CSV per trial.

For labs without ROS. Beside each RGB video the map's ``video`` patterns name its depth
(``.npy``/``.npz`` ``[T, H, W]``, uint16 in ``depth.scale_mm`` units or float in
``depth.float_unit_m`` metres; or a grey video whose levels are ``depth.scale_mm`` units) and,
optionally, per-frame times (a CSV with a ``time_s`` column or a ``.npy``); without them frame
``i`` is at ``i / fps`` (the map's ``camera.fps``, else the video's). Depth frame ``i`` belongs
to colour frame ``i``. Labels come from ``labels.file`` (``time_s, joy, vel``, seconds after the
first frame, each row holding until the next).
"""

from __future__ import annotations

import csv
import io
from collections.abc import Callable
from pathlib import Path

import cv2
import numpy as np

from walkintent.data.format import read_text
from walkintent.errors import RecordingFormatError
from walkintent.importers.errors import SourceError
from walkintent.importers.mapping import ImportMap
from walkintent.importers.recording import Intrinsics, Recording
from walkintent.importers.trials import beside

VIDEO_SUFFIXES = (".mp4", ".avi", ".mkv", ".mov")


def _frames(path: Path, size: tuple[int, int] | None, grey: bool) -> tuple[list[np.ndarray], float]:
    capture = cv2.VideoCapture(str(path))
    if not capture.isOpened():
        raise SourceError(path, "cannot be opened as a video")
    fps = float(capture.get(cv2.CAP_PROP_FPS) or 0.0)
    frames: list[np.ndarray] = []
    try:
        while True:
            ok, frame = capture.read()
            if not ok:
                break
            if grey:
                frame = frame[..., 0]
            else:
                frame = cv2.cvtColor(frame, cv2.COLOR_BGR2RGB)
            if size is not None and frame.shape[1::-1] != size:
                mode = cv2.INTER_NEAREST if grey else cv2.INTER_AREA
                frame = cv2.resize(frame, size, interpolation=mode)
            frames.append(frame)
    finally:
        capture.release()
    if not frames:
        raise SourceError(path, "holds no frames that OpenCV can decode")
    return frames, fps


def _size(path: Path) -> tuple[int, int]:
    capture = cv2.VideoCapture(str(path))
    try:
        return int(capture.get(cv2.CAP_PROP_FRAME_WIDTH)), int(
            capture.get(cv2.CAP_PROP_FRAME_HEIGHT)
        )
    finally:
        capture.release()


def _depth(path: Path, imap: ImportMap, size: tuple[int, int]) -> tuple[list[np.ndarray], float]:
    """Depth frames in uint16 units and their scale (mm per unit)."""
    if not path.is_file():
        raise SourceError(path, "depth file does not exist (map key video.depth)")
    if path.suffix in (".npy", ".npz"):
        try:
            loaded = np.load(path, allow_pickle=False)
            if isinstance(loaded, np.lib.npyio.NpzFile):
                names = loaded.files
                array = loaded["depth"] if "depth" in names else loaded[names[0]]
            else:
                array = loaded
        except (ValueError, OSError, IndexError) as exc:
            raise SourceError(path, f"cannot be read as a NumPy array ({exc})") from None
        if array.ndim != 3:
            raise SourceError(path, f"depth must be [T, H, W], got shape {array.shape}")
        if np.issubdtype(array.dtype, np.floating):
            mm = np.asarray(array, np.float64) * (imap.depth.float_unit_m * 1000.0)
            mm[~np.isfinite(mm) | (mm <= 0)] = 0
            array, scale = np.clip(np.rint(mm), 0, 65535).astype(np.uint16), 1.0
        elif imap.depth.scale_mm is None:
            raise SourceError(path, f"integer depth without a scale: set depth.scale_mm in {imap}")
        else:
            array, scale = array.astype(np.uint16), imap.depth.scale_mm
        frames = [
            f if f.shape[::-1] == size else cv2.resize(f, size, interpolation=cv2.INTER_NEAREST)
            for f in array
        ]
        return frames, scale
    if imap.depth.scale_mm is None:
        raise SourceError(path, f"depth video without a scale: set depth.scale_mm in {imap}")
    frames, _ = _frames(path, size, grey=True)
    return [f.astype(np.uint16) for f in frames], imap.depth.scale_mm


def _times(path: Path, n: int) -> np.ndarray:
    if not path.is_file():
        raise SourceError(path, "timestamps file does not exist (map key video.timestamps)")
    if path.suffix == ".npy":
        times = np.load(path, allow_pickle=False).astype(np.float64).ravel()
    else:
        try:
            text = read_text(path)
        except RecordingFormatError as exc:
            raise SourceError(path, exc.problem) from None
        reader = csv.DictReader(io.StringIO(text, newline=""))
        if "time_s" not in (reader.fieldnames or []):
            raise SourceError(path, f"needs a time_s column (header: {reader.fieldnames})")
        try:
            times = np.asarray([float(row["time_s"]) for row in reader], np.float64)
        except ValueError as exc:
            raise SourceError(path, f"time_s is not a number ({exc})") from None
    if times.size != n:
        raise SourceError(path, f"holds {times.size} times but the video has {n} frames")
    if not np.all(np.isfinite(times)) or np.any(np.diff(times) <= 0):
        raise SourceError(path, "times must be finite and strictly increasing")
    return times


def read_video_source(
    source: Path, imap: ImportMap, progress: Callable[[int, int], None] | None = None
) -> Recording:
    """Read one RGB video and the files beside it into a :class:`Recording`."""
    if not source.is_file():
        raise SourceError(source, "does not exist")
    colour, video_fps = _frames(source, imap.camera.size, grey=False)
    if progress is not None:
        progress(len(colour), len(colour))
    height, width = colour[0].shape[:2]
    lens = None
    if imap.camera.intrinsics is not None:  # given at the video's own size
        source_w, source_h = _size(source)
        lens = Intrinsics(source_w, source_h, *imap.camera.intrinsics).scaled(width, height)
    depth_path = beside(source, imap.video.depth)
    depth, scale = _depth(depth_path, imap, (width, height))
    if len(depth) != len(colour):
        raise SourceError(
            depth_path, f"holds {len(depth)} depth frames but {source.name} has {len(colour)}"
        )
    if imap.video.timestamps is not None:
        times = _times(beside(source, imap.video.timestamps), len(colour))
    else:
        fps = imap.camera.fps or video_fps
        if not fps or fps <= 0:
            raise SourceError(source, "no frame rate: set camera.fps or video.timestamps")
        times = np.arange(len(colour)) / fps
    stamps = np.rint(times * 1e9).astype(np.int64)
    if imap.labels_file is None:
        raise SourceError(source, f"no labels: set labels.file in {imap}")
    return Recording(
        source=source,
        colour_t=stamps,
        colour=colour,
        depth_t=stamps.copy(),
        depth=depth,
        depth_scale_mm=float(scale),
        intrinsics=lens,
        joy=None,
        vel=None,
        topics={"depth": str(depth_path.name)},
    )
