"""Decode ROS image messages into NumPy arrays, without cv_bridge.

Colour comes out as uint8 RGB ``[H, W, 3]``; depth as the message's own units (uint16 for
16UC1/mono16, float32 for 32FC1), so the caller applies the scale the map states. Every
failure is a :class:`ValueError` whose text the bag reader puts after the bag and topic.
"""

from __future__ import annotations

import struct
from typing import Any

import cv2
import numpy as np

COLOUR_ENCODINGS = ("rgb8", "bgr8", "rgba8", "bgra8", "mono8")
DEPTH_ENCODINGS = ("16UC1", "mono16", "32FC1")
#: compressedDepth's header: int32 format, then two float32 quantisation parameters.
_COMPRESSED_DEPTH_HEADER = struct.Struct("<iff")


def _plane(msg: Any, dtype: np.dtype, channels: int) -> np.ndarray:
    """The pixel rows of a sensor_msgs/Image, the row padding (``step``) removed."""
    height, width, step = int(msg.height), int(msg.width), int(msg.step)
    data = np.asarray(msg.data, dtype=np.uint8)
    row = width * channels * dtype.itemsize
    if step < row or data.size < step * height:
        raise ValueError(
            f"image data holds {data.size} bytes, expected {height} rows of {step} (>= {row})"
        )
    rows = data[: step * height].reshape(height, step)[:, :row]
    big = bool(getattr(msg, "is_bigendian", 0))
    typed = np.ascontiguousarray(rows).view(dtype.newbyteorder(">" if big else "<"))
    return typed.reshape(height, width, channels).astype(dtype, copy=False)


def colour_image(msg: Any) -> np.ndarray:
    """uint8 RGB ``[H, W, 3]`` of a sensor_msgs/Image."""
    encoding = str(msg.encoding).lower()
    if encoding not in COLOUR_ENCODINGS:
        raise ValueError(
            f"colour encoding {msg.encoding!r} is not supported (expected one of "
            f"{', '.join(COLOUR_ENCODINGS)})"
        )
    channels = {"mono8": 1, "rgb8": 3, "bgr8": 3}.get(encoding, 4)
    pixels = _plane(msg, np.dtype(np.uint8), channels)
    if encoding == "mono8":
        return np.repeat(pixels, 3, axis=2)
    if encoding.startswith("bgr"):
        return np.ascontiguousarray(pixels[..., 2::-1])
    return np.ascontiguousarray(pixels[..., :3])


def depth_image(msg: Any) -> np.ndarray:
    """``[H, W]`` uint16 (16UC1, mono16) or float32 (32FC1) of a sensor_msgs/Image."""
    encoding = str(msg.encoding)
    if encoding.upper() in ("16UC1", "MONO16"):
        return _plane(msg, np.dtype(np.uint16), 1)[..., 0]
    if encoding.upper() == "32FC1":
        return _plane(msg, np.dtype(np.float32), 1)[..., 0]
    raise ValueError(
        f"depth encoding {encoding!r} is not supported (expected one of "
        f"{', '.join(DEPTH_ENCODINGS)})"
    )


def compressed_colour(msg: Any) -> np.ndarray:
    """uint8 RGB of a sensor_msgs/CompressedImage (JPEG or PNG)."""
    data = np.asarray(msg.data, dtype=np.uint8)
    image = cv2.imdecode(data, cv2.IMREAD_COLOR)
    if image is None:
        raise ValueError(f"compressed colour image ({msg.format!r}) cannot be decoded")
    return cv2.cvtColor(image, cv2.COLOR_BGR2RGB)


def compressed_depth(msg: Any) -> np.ndarray:
    """Depth of a compressed_depth_image_transport message (``16UC1; compressedDepth png``).

    16-bit depth is a PNG after a 12-byte header; 32-bit depth is stored quantised as inverse
    depth (``depth = a / (value - b)``, the header's two parameters).
    """
    fmt = str(msg.format)
    if "compressedDepth" not in fmt:
        raise ValueError(
            f"compressed depth format {fmt!r} is not supported (expected compressedDepth png)"
        )
    raw = bytes(np.asarray(msg.data, dtype=np.uint8))
    if len(raw) <= _COMPRESSED_DEPTH_HEADER.size:
        raise ValueError("compressedDepth message is too short")
    _, quant_a, quant_b = _COMPRESSED_DEPTH_HEADER.unpack_from(raw)
    image = cv2.imdecode(
        np.frombuffer(raw[_COMPRESSED_DEPTH_HEADER.size :], np.uint8), cv2.IMREAD_UNCHANGED
    )
    if image is None or image.dtype != np.uint16 or image.ndim != 2:
        raise ValueError("compressedDepth payload is not a 16-bit single-channel PNG")
    if fmt.split(";")[0].strip().upper() == "32FC1":
        values = image.astype(np.float32)
        out = np.zeros_like(values)
        valid = image > 0
        out[valid] = quant_a / (values[valid] - quant_b)
        return out
    return image
