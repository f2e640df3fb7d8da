"""Frame files: MP4 video, PNG folders and NumPy archives, read and written.

Kept apart from the metadata reader so that every codec detail (OpenCV's BGR order, 16-bit PNG
flags, deterministic zip entries) lives in one place.  Imports go one way: :mod:`.format` uses
this module, never the reverse.
"""

from __future__ import annotations

import io
import math
import zipfile
import zlib
from collections.abc import Iterable, Iterator
from pathlib import Path

import cv2
import numpy as np

from walkintent.data.schema import CameraInfo
from walkintent.errors import RecordingFormatError

#: A fixed timestamp for zip entries, so the same arrays always give the same bytes.
_ZIP_EPOCH = (1980, 1, 1, 0, 0, 0)
MP4_FOURCC = "mp4v"


PNG_NAME_DIGITS = 6


def frame_file_name(index: int) -> str:
    """Name of frame ``index`` in a PNG folder (``000042.png``)."""
    return f"{index:0{PNG_NAME_DIGITS}d}.png"


_frame_name = frame_file_name


# --------------------------------------------------------------------------- checks


def expected_count(n_frames: int, count_from: str | None = None) -> str:
    """Where a stream's frame count comes from, for an error: ``trial.json``'s ``n_frames``, or
    (``count_from``, a file name) a timestamps file's rows (format 1.1's depth stream)."""
    if count_from is None:
        return f"trial.json says n_frames = {n_frames}"
    return f"{count_from} lists {n_frames} timestamps"


def check_stack(
    array: np.ndarray,
    path: Path,
    n_frames: int,
    camera: CameraInfo,
    channels: int | None,
    count_from: str | None = None,
) -> None:
    """Refuse a frame stack whose count or size disagrees with the metadata."""
    if array.shape[0] != n_frames:
        raise RecordingFormatError(
            path, f"holds {array.shape[0]} frames but {expected_count(n_frames, count_from)}"
        )
    expected = (camera.height, camera.width) + ((channels,) if channels else ())
    if array.shape[1:] != expected:
        raise RecordingFormatError(path, f"frames are {array.shape[1:]}, expected {expected}")


# --------------------------------------------------------------------------- MP4


def read_video(path: Path, indices: np.ndarray, n_frames: int, camera: CameraInfo) -> np.ndarray:
    """Decode the requested frames of an MP4 (sequentially: seeking in MP4 is not exact)."""
    capture = cv2.VideoCapture(str(path))
    if not capture.isOpened():
        raise RecordingFormatError(path, "cannot be opened as a video (corrupt or not an MP4)")
    try:
        reported = int(capture.get(cv2.CAP_PROP_FRAME_COUNT))
        if reported > 0 and reported != n_frames:
            raise RecordingFormatError(
                path, f"video has {reported} frames but trial.json says n_frames = {n_frames}"
            )
        out = np.empty((len(indices), camera.height, camera.width, 3), dtype=np.uint8)
        if len(indices) == 0:
            return out
        wanted: dict[int, list[int]] = {}
        for slot, frame in enumerate(indices.tolist()):
            wanted.setdefault(frame, []).append(slot)
        last = max(wanted)
        for frame in range(last + 1):
            if frame not in wanted:
                if not capture.grab():
                    raise RecordingFormatError(path, f"video stops decoding at frame {frame}")
                continue
            ok, bgr = capture.read()
            if not ok or bgr is None:
                raise RecordingFormatError(path, f"video stops decoding at frame {frame}")
            if bgr.shape[:2] != (camera.height, camera.width):
                raise RecordingFormatError(
                    path,
                    f"frames are {bgr.shape[1]}x{bgr.shape[0]}, expected "
                    f"{camera.width}x{camera.height}",
                )
            rgb = cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)
            for slot in wanted[frame]:
                out[slot] = rgb
        if last == n_frames - 1 and capture.grab():
            raise RecordingFormatError(path, f"video has more than n_frames = {n_frames} frames")
        return out
    finally:
        capture.release()


def iter_video(path: Path, n_frames: int, camera: CameraInfo) -> Iterator[np.ndarray]:
    """Decode every frame of an MP4 in order (RGB), refusing a wrong count or size; for checks
    that must see every frame without holding them all."""
    capture = cv2.VideoCapture(str(path))
    if not capture.isOpened():
        raise RecordingFormatError(path, "cannot be opened as a video (corrupt or not an MP4)")
    try:
        frame = 0
        while True:
            ok, bgr = capture.read()
            if not ok or bgr is None:
                break
            if frame >= n_frames:
                raise RecordingFormatError(
                    path, f"video has more than n_frames = {n_frames} frames"
                )
            if bgr.shape[:2] != (camera.height, camera.width):
                raise RecordingFormatError(
                    path,
                    f"frames are {bgr.shape[1]}x{bgr.shape[0]}, expected "
                    f"{camera.width}x{camera.height}",
                )
            yield cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)
            frame += 1
        if frame < n_frames:
            raise RecordingFormatError(
                path,
                f"video stops decoding at frame {frame} but trial.json says n_frames = {n_frames}",
            )
    finally:
        capture.release()


def write_video(path: Path, frames: Iterable[np.ndarray], fps: float, size: tuple[int, int]) -> int:
    """Write RGB uint8 frames as MP4 (``mp4v``); returns the number of frames written."""
    width, height = size
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*MP4_FOURCC), fps, (width, height))
    if not writer.isOpened():
        raise RecordingFormatError(path, "OpenCV cannot write MP4 video here")
    count = 0
    try:
        for frame in frames:
            writer.write(cv2.cvtColor(np.ascontiguousarray(frame), cv2.COLOR_RGB2BGR))
            count += 1
    finally:
        writer.release()
    return count


# --------------------------------------------------------------------------- PNG folders


def read_png_folder(
    folder: Path,
    indices: np.ndarray,
    n_frames: int,
    camera: CameraInfo,
    *,
    depth: bool,
    count_from: str | None = None,
) -> np.ndarray:
    """Read frames ``indices`` from a folder of PNGs named ``000000.png`` …"""
    check_png_names(folder, n_frames, count_from)
    shape = _png_shape(camera, depth)
    out = np.empty((len(indices),) + shape, dtype=np.uint16 if depth else np.uint8)
    for slot, frame in enumerate(indices.tolist()):
        out[slot] = read_png_frame(folder / _frame_name(frame), camera, depth=depth)
    return out


def _png_shape(camera: CameraInfo, depth: bool) -> tuple[int, ...]:
    return (camera.height, camera.width) if depth else (camera.height, camera.width, 3)


def check_png_names(folder: Path, n_frames: int, count_from: str | None = None) -> None:
    """Refuse a PNG folder that does not hold exactly ``000000.png`` … ``n_frames - 1``."""
    names = sorted(p.name for p in folder.glob("*.png"))
    if len(names) != n_frames:
        raise RecordingFormatError(
            folder, f"holds {len(names)} PNG frames but {expected_count(n_frames, count_from)}"
        )
    if names and (names[0] != _frame_name(0) or names[-1] != _frame_name(n_frames - 1)):
        raise RecordingFormatError(
            folder, f"PNG frames must be named {_frame_name(0)} … without gaps"
        )


def read_png_frame(file: Path, camera: CameraInfo, *, depth: bool) -> np.ndarray:
    """One PNG frame, checked: depth uint16 ``[H, W]``, RGB uint8 ``[H, W, 3]`` in RGB order
    (OpenCV decodes to BGR; the file itself holds ordinary RGB, as any viewer shows it)."""
    image = cv2.imread(str(file), cv2.IMREAD_UNCHANGED)
    if image is None:
        raise RecordingFormatError(file, "cannot be read as a PNG image (missing or corrupt)")
    if depth and image.dtype != np.uint16:
        raise RecordingFormatError(file, f"depth PNG must be 16-bit, got {image.dtype}")
    if not depth and (image.dtype != np.uint8 or image.ndim != 3 or image.shape[2] != 3):
        raise RecordingFormatError(file, "RGB PNG must be 8-bit with 3 colour channels")
    shape = _png_shape(camera, depth)
    if image.shape != shape:
        raise RecordingFormatError(file, f"frame is {image.shape}, expected {shape}")
    return image if depth else cv2.cvtColor(image, cv2.COLOR_BGR2RGB)


def write_png_folder(folder: Path, frames: np.ndarray, *, depth: bool) -> None:
    folder.mkdir(parents=True, exist_ok=True)
    for index, frame in enumerate(frames):
        image = frame if depth else cv2.cvtColor(np.ascontiguousarray(frame), cv2.COLOR_RGB2BGR)
        if not cv2.imwrite(
            str(folder / _frame_name(index)), image, [cv2.IMWRITE_PNG_COMPRESSION, 3]
        ):
            raise RecordingFormatError(folder / _frame_name(index), "could not be written")


# --------------------------------------------------------------------------- NumPy archives


def read_npz_array(path: Path, key: str, dtype: type) -> np.ndarray:
    """Load array ``key`` of an ``.npz`` (no pickles), checking its dtype."""
    try:
        with np.load(path, allow_pickle=False) as archive:
            if key not in archive.files:
                raise RecordingFormatError(path, f"has no array '{key}' (found {archive.files})")
            array = archive[key]
    except RecordingFormatError:
        raise
    except (OSError, ValueError, zipfile.BadZipFile, EOFError) as exc:
        raise RecordingFormatError(path, f"cannot be read as a NumPy archive ({exc})") from None
    if array.dtype != dtype:
        raise RecordingFormatError(
            path, f"array '{key}' must be {np.dtype(dtype)}, got {array.dtype}"
        )
    return array


def iter_npz_frames(
    path: Path,
    key: str,
    dtype: type,
    frame_shape: tuple[int, ...],
    n_frames: int,
    chunk: int = 64,
    count_from: str | None = None,
) -> Iterator[np.ndarray]:
    """Stream array ``key`` of an ``.npz`` in chunks of ``chunk`` frames, checking its dtype,
    shape, length and the archive's checksum, without loading it whole (a check of a long
    trial's depth)."""
    expected = (n_frames, *frame_shape)
    try:
        with zipfile.ZipFile(path) as archive:
            name = f"{key}.npy"
            if name not in archive.namelist():
                names = [n.removesuffix(".npy") for n in archive.namelist()]
                raise RecordingFormatError(path, f"has no array '{key}' (found {names})")
            with archive.open(name) as member:
                version = np.lib.format.read_magic(member)
                if version == (1, 0):
                    shape, fortran, found = np.lib.format.read_array_header_1_0(member)
                else:
                    shape, fortran, found = np.lib.format.read_array_header_2_0(member)
                if found != np.dtype(dtype):
                    raise RecordingFormatError(
                        path, f"array '{key}' must be {np.dtype(dtype)}, got {found}"
                    )
                if len(shape) and shape[0] != n_frames:
                    raise RecordingFormatError(
                        path, f"holds {shape[0]} frames but {expected_count(n_frames, count_from)}"
                    )
                if tuple(shape) != expected:
                    raise RecordingFormatError(
                        path, f"frames are {tuple(shape[1:])}, expected {frame_shape}"
                    )
                if fortran:
                    raise RecordingFormatError(path, f"array '{key}' must be in C order")
                per_frame = math.prod(frame_shape) * found.itemsize
                for start in range(0, n_frames, chunk):
                    count = min(chunk, n_frames - start)
                    data = member.read(count * per_frame)
                    if len(data) != count * per_frame:
                        raise RecordingFormatError(
                            path, f"is truncated: array '{key}' ends in frame {start}"
                        )
                    yield np.frombuffer(data, dtype=found).reshape(count, *frame_shape)
                member.read()  # to the end, so that zipfile checks the CRC
    except RecordingFormatError:
        raise
    except (OSError, ValueError, zipfile.BadZipFile, zlib.error, EOFError) as exc:
        raise RecordingFormatError(path, f"cannot be read as a NumPy archive ({exc})") from None


def write_npz_array(path: Path, key: str, array: np.ndarray, compresslevel: int = 1) -> None:
    """Write ``array`` as ``key`` of a deflate-compressed ``.npz``, byte-reproducibly.

    ``numpy.savez_compressed`` stamps the current time into the zip entry and always uses level
    6; a fixed timestamp keeps same-seed datasets byte-identical, and level 1 is several times
    faster for noisy depth at nearly the same size.
    """
    buffer = io.BytesIO()
    np.lib.format.write_array(buffer, np.ascontiguousarray(array), allow_pickle=False)
    entry = zipfile.ZipInfo(f"{key}.npy", date_time=_ZIP_EPOCH)
    entry.compress_type = zipfile.ZIP_DEFLATED
    entry.external_attr = 0o644 << 16
    with zipfile.ZipFile(path, "w", zipfile.ZIP_DEFLATED, compresslevel=compresslevel) as archive:
        archive.writestr(entry, buffer.getvalue(), compresslevel=compresslevel)
