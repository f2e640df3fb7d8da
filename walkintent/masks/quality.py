"""Per-frame quality control of depth masks: kept, repaired or rejected.

Sunlight drowns the depth sensor's structured light, so whole regions lose their reading (0)
and the mask breaks up or vanishes; such frames are *rejected* (never replaced by a guess).
Pixels without a reading next to the mask (the sensor drops about half of the pixels along a
silhouette's edge) are first given to the mask (a 3×3 dilation into the no-reading pixels only);
that is the sensor's normal behaviour and does not count as a repair.  Minor defects (a lost
patch of a foot, dropouts inside a leg) are then *repaired* with morphology: a closing with a
kernel of ``close_fraction`` of the width, then filling enclosed holes smaller than
``max_hole_fraction`` of the mask.  A frame is

* ``REJECTED`` when, inside the central region (the central ``central_fraction`` columns,
  all rows), less than ``min_valid_fraction`` of the pixels have a reading, or when the repaired
  mask's area is outside ``[min_area_fraction, max_area_fraction]`` of the frame, or its bounding
  box is shorter than ``min_bbox_height_fraction`` of the frame's height;
* ``REPAIRED`` when it is not rejected and the repair changed at least
  ``repair_min_fraction`` of the mask's pixels (and at least one pixel);
* ``KEPT`` otherwise (the repaired mask is returned in both cases: it differs by a few pixels).
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from walkintent.masks.depth import central_columns

KEPT, REPAIRED, REJECTED = 0, 1, 2
STATUS_NAMES = ("kept", "repaired", "rejected")


@dataclass(frozen=True)
class QualityConfig:
    """Thresholds of the quality control (fractions of the frame unless named otherwise)."""

    #: The central region's share of the width (the region between the walker's handles).
    central_fraction: float = 0.5
    #: Reject when fewer of the central region's pixels have a depth reading (sun glare).
    min_valid_fraction: float = 0.75
    #: Reject masks covering less (user missing, washed out) or more (floor/wall leaked in).
    min_area_fraction: float = 0.02
    max_area_fraction: float = 0.6
    #: Reject masks whose bounding box is shorter (legs span most of the frame's height).
    min_bbox_height_fraction: float = 0.3
    #: Closing kernel side, as a fraction of the width (at least 3 px, odd).
    close_fraction: float = 0.03
    #: Fill only enclosed holes smaller than this fraction of the mask's area.
    max_hole_fraction: float = 0.2
    #: A repair that changes at least this fraction of the mask's pixels makes it "repaired".
    repair_min_fraction: float = 0.05


def _kernel(width: int, fraction: float) -> np.ndarray:
    side = max(3, int(round(width * fraction)) | 1)
    return cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (side, side))


_EDGE = np.ones((3, 3), np.uint8)


def fill_dropouts(mask: np.ndarray, depth: np.ndarray) -> np.ndarray:
    """One frame: the mask plus the no-reading pixels 8-adjacent to it."""
    grown = cv2.dilate(mask.astype(np.uint8), _EDGE).astype(bool)
    return mask | (grown & (depth == 0))


def repair_mask(mask: np.ndarray, config: QualityConfig = QualityConfig()) -> np.ndarray:
    """One frame: closing, then filling the small enclosed holes."""
    if not mask.any():
        return mask.copy()
    closed = cv2.morphologyEx(
        mask.astype(np.uint8), cv2.MORPH_CLOSE, _kernel(mask.shape[1], config.close_fraction)
    ).astype(bool)
    # holes: 4-connected background regions that do not touch the border (as
    # scipy.ndimage.binary_fill_holes), labelled in one OpenCV pass with their sizes
    n, labels, stats, _ = cv2.connectedComponentsWithStats((~closed).view(np.uint8), connectivity=4)
    if n > 1:
        border = np.unique(np.concatenate([labels[0], labels[-1], labels[:, 0], labels[:, -1]]))
        small = stats[:, cv2.CC_STAT_AREA] <= config.max_hole_fraction * closed.sum()
        small[0] = False
        small[border] = False
        closed = closed | small[labels]
    return closed


@dataclass
class QualityResult:
    masks: np.ndarray  # bool [N, H, W]: repaired masks, all False where rejected
    status: np.ndarray  # int8 [N]: KEPT, REPAIRED or REJECTED
    valid_fraction: np.ndarray  # float [N]: depth readings in the central region
    area_fraction: np.ndarray  # float [N]

    @property
    def rejected(self) -> np.ndarray:
        return self.status == REJECTED

    def counts(self) -> dict[str, int]:
        return {name: int((self.status == k).sum()) for k, name in enumerate(STATUS_NAMES)}


def classify(
    raw: np.ndarray, depth: np.ndarray, config: QualityConfig = QualityConfig()
) -> QualityResult:
    """Repair and classify raw masks ``[N, H, W]`` given their depth frames ``[N, H, W]``."""
    raw = np.asarray(raw, dtype=bool)
    n, h, w = raw.shape
    cols = central_columns(w, config.central_fraction)
    depth = np.asarray(depth)
    valid = (depth[:, :, cols] > 0).mean(axis=(1, 2))
    raw = np.stack([fill_dropouts(m, z) for m, z in zip(raw, depth, strict=True)]) if n else raw
    fixed = np.stack([repair_mask(m, config) for m in raw]) if n else raw.copy()
    area = fixed.sum(axis=(1, 2))
    changed = (fixed != raw).sum(axis=(1, 2))
    rows = fixed.any(axis=2)
    top = np.where(rows.any(axis=1), rows.argmax(axis=1), h)
    bottom = np.where(rows.any(axis=1), h - rows[:, ::-1].argmax(axis=1), 0)
    bbox_h = np.maximum(bottom - top, 0)
    area_frac = area / float(h * w)
    rejected = (
        (valid < config.min_valid_fraction)
        | (area_frac < config.min_area_fraction)
        | (area_frac > config.max_area_fraction)
        | (bbox_h < config.min_bbox_height_fraction * h)
    )
    big_change = changed >= config.repair_min_fraction * np.maximum(area, 1)
    repaired = ~rejected & (changed > 0) & big_change
    status = np.where(rejected, REJECTED, np.where(repaired, REPAIRED, KEPT)).astype(np.int8)
    fixed[rejected] = False
    return QualityResult(fixed, status, valid, area_frac)
