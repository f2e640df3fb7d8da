"""From a window of RGB frames to the network's input image (pure NumPy/OpenCV).

A window is ``k`` (4) consecutive 15 Hz frames, ``uint8 [k, H, W, 3]``.  The paper's two input
forms summarise it in one RGB image, float32 HWC in [0, 1]:

* ``dif`` — the motion: last − first frame, signed in [−255, 255], mapped as ``(d + 255) / 510``
  so that 0.5 means "no change";
* ``add`` — the motion blur: the sum of the frames, in [0, 255·k], mapped as ``s / (255·k)``
  (``s / 1020`` for 4 frames).

The optional crop to the dataset's ROI ``(x, y, w, h)`` comes first, then the image is resized
so that its larger side equals the model resolution (``cv2.INTER_AREA`` when shrinking,
``INTER_LINEAR`` when enlarging) and padded centred to a square with the form's "no content"
value (0 for ``add``, 0.5 for ``dif``).  The form is computed at source resolution before the
resize: both interpolations are linear, so this equals resizing each frame first, for a quarter
of the work.

Segmentation targets (approach 3) follow the same geometry.  The mask of a window is the UNION of
the per-frame leg masks of its ``k`` frames (the legs wherever they were during the window, as
``dif`` and ``add`` show the motion over the window).  It is cropped to the same ROI, then
resized exactly like the image (same target size, ``INTER_AREA`` when shrinking,
``INTER_LINEAR`` when enlarging, applied to the 0/1 mask as float) and thresholded at 0.5: an
output pixel is leg when at least half of the source pixels it covers are (``>= 0.5``; a
tie at an exact half counts as leg).  The centred padding is 0 = background.  The result is a
float32 ``[size, size]`` of exact 0.0 / 1.0, pixel-aligned with :func:`make_input`'s image.
"""

from __future__ import annotations

from collections.abc import Sequence

import cv2
import numpy as np

from walkintent.errors import ConfigError
from walkintent.image_size import DEFAULT_IMAGE_SIZE
from walkintent.vocab import INPUT_FORMS

Roi = tuple[int, int, int, int]


def check_form(form: str) -> str:
    if form not in INPUT_FORMS:
        raise ConfigError(f"unknown input form {form!r}; expected one of {', '.join(INPUT_FORMS)}")
    return form


def pad_value(form: str) -> float:
    """The value meaning "no content" in an input form (padding, affine fill)."""
    return 0.5 if check_form(form) == "dif" else 0.0


def combine(frames: np.ndarray, form: str) -> np.ndarray:
    """The ``dif`` or ``add`` image of a window ``[..., k, H, W, C]`` → float32 ``[..., H, W, C]``.

    Works on a single window or a batch of windows (leading axes).
    """
    check_form(form)
    if frames.ndim < 4:
        raise ValueError(f"expected frames [..., k, H, W, C], got shape {frames.shape}")
    k = frames.shape[-4]
    if form == "dif":
        d = frames[..., -1, :, :, :].astype(np.float32) - frames[..., 0, :, :, :]
        d += 255.0
        d *= 1.0 / 510.0
        return d
    s = frames.sum(axis=-4, dtype=np.uint16 if k <= 257 else np.uint32).astype(np.float32)
    s *= 1.0 / (255.0 * k)
    return s


def crop(images: np.ndarray, roi: Roi | Sequence[int]) -> np.ndarray:
    """A view of ``images[..., y:y+h, x:x+w, :]``; the ROI must lie inside the frame."""
    x, y, w, h = (int(v) for v in roi)
    height, width = images.shape[-3], images.shape[-2]
    if w <= 0 or h <= 0 or x < 0 or y < 0 or x + w > width or y + h > height:
        raise ConfigError(
            f"crop ROI (x={x}, y={y}, w={w}, h={h}) does not fit in {width}x{height} frames"
        )
    return images[..., y : y + h, x : x + w, :]


def fit_size(height: int, width: int, size: int) -> tuple[int, int]:
    """(h, w) after resizing so that the larger side is ``size``, aspect kept."""
    scale = size / max(height, width)
    return max(1, min(size, round(height * scale))), max(1, min(size, round(width * scale)))


def resize_pad(image: np.ndarray, size: int, fill: float) -> np.ndarray:
    """Resize ``[H, W, C]`` so the larger side is ``size`` and pad centred to ``size × size``."""
    h, w = image.shape[:2]
    nh, nw = fit_size(h, w, size)
    if (nh, nw) != (h, w):
        interp = cv2.INTER_AREA if nh * nw < h * w else cv2.INTER_LINEAR
        image = cv2.resize(image, (nw, nh), interpolation=interp)
        if image.ndim == 2:
            image = image[:, :, None]
    if (nh, nw) == (size, size):
        return np.ascontiguousarray(image)
    out = np.full((size, size, image.shape[2]), fill, dtype=image.dtype)
    top, left = (size - nh) // 2, (size - nw) // 2
    out[top : top + nh, left : left + nw] = image
    return out


def make_input(
    frames: np.ndarray,
    form: str,
    size: int = DEFAULT_IMAGE_SIZE,
    roi: Roi | Sequence[int] | None = None,
) -> np.ndarray:
    """One window ``uint8 [k, H, W, 3]`` → model input float32 ``[size, size, 3]`` in [0, 1]
    (:func:`make_inputs` of a batch of one, so a window is prepared the same way alone or
    batched)."""
    if frames.ndim != 4:
        raise ValueError(f"expected one window [k, H, W, C], got shape {frames.shape}")
    return make_inputs(frames[None], form, size, roi)[0]


def make_inputs(
    windows: np.ndarray,
    form: str,
    size: int = DEFAULT_IMAGE_SIZE,
    roi: Roi | Sequence[int] | None = None,
) -> np.ndarray:
    """A batch of windows ``uint8 [N, k, H, W, 3]`` → float32 ``[N, size, size, 3]``."""
    if roi is not None:
        windows = crop(windows, roi)
    combined = combine(windows, form)
    fill = pad_value(form)
    out = np.empty((len(windows), size, size, combined.shape[-1]), dtype=np.float32)
    for i, image in enumerate(combined):
        out[i] = resize_pad(image, size, fill)
    return out


#: Threshold applied to the resized 0/1 mask (a pixel is leg when its coverage is >= this).
MASK_THRESHOLD = 0.5


def window_union(masks: np.ndarray) -> np.ndarray:
    """The union over the window axis of bool masks ``[..., k, H, W]`` → bool ``[..., H, W]``."""
    if masks.ndim < 3:
        raise ValueError(f"expected masks [..., k, H, W], got shape {masks.shape}")
    return np.any(masks, axis=-3)


def resize_mask(mask: np.ndarray, size: int) -> np.ndarray:
    """A bool/0-1 mask ``[H, W]`` → float32 ``[size, size]`` in {0, 1}, aligned with
    :func:`resize_pad` of an image of the same size (threshold at :data:`MASK_THRESHOLD`)."""
    resized = resize_pad(mask.astype(np.float32)[:, :, None], size, 0.0)[:, :, 0]
    return (resized >= MASK_THRESHOLD).astype(np.float32)


def make_mask(
    masks: np.ndarray, size: int = DEFAULT_IMAGE_SIZE, roi: Roi | Sequence[int] | None = None
) -> np.ndarray:
    """The target of one window: bool ``[k, H, W]`` → float32 ``[size, size]`` in {0, 1}.

    Union of the ``k`` masks, crop to ``roi``, resize + threshold and centred zero padding (see
    the module docstring), the same geometry as :func:`make_input`.
    """
    union = window_union(masks)
    if roi is not None:
        union = crop(union[:, :, None], roi)[:, :, 0]
    return resize_mask(union, size)
