"""A structured-light depth sensor model: quantised disparity, fixed-pattern noise, dropouts.

Depth is measured through disparity, so it comes in steps that grow with the square of the
distance (``DISPARITY_MM`` gives about 4 mm at 1 m, 36 mm at 3 m).  The noise is mostly a fixed,
smooth pattern (the projector's speckle seen through the lens) plus a flicker of one step on a
small fraction of pixels, which is realistic and still lets deflate compress the frames well.
Silhouette edges and far surfaces lose their reading (0) on a fixed subset of pixels.
"""

from __future__ import annotations

import cv2
import numpy as np

from walkintent.data.schema import CameraInfo

DISPARITY_MM = 250_000.0  # disparity units × millimetres
PATTERN_STD = 0.3  # fixed-pattern noise, disparity units
PATTERN_CELLS = 7  # its blobs across the frame (coarse: cheap to compress, like real speckle)
FLICKER_FRACTION = 0.006
EDGE_DROPOUT = 0.5
FAR_MM = (3000.0, 5000.0)  # readings fade out between these distances
MIN_MM = 280.0


def _blobs(rng: np.random.Generator, h: int, w: int, cells: int) -> np.ndarray:
    """Smooth unit-variance-ish noise with about ``cells`` blobs across the frame."""
    low = rng.standard_normal((cells + 1, cells + 1)).astype(np.float32)
    return cv2.resize(low, (w, h), interpolation=cv2.INTER_CUBIC)


class DepthSensor:
    def __init__(
        self, camera: CameraInfo, background_mm: np.ndarray, rng: np.random.Generator
    ) -> None:
        h, w = camera.height, camera.width
        self.pattern = PATTERN_STD * _blobs(rng, h, w, PATTERN_CELLS)
        self.edge_drop = rng.random((h, w)) < EDGE_DROPOUT
        far = np.clip((background_mm - FAR_MM[0]) / (FAR_MM[1] - FAR_MM[0]), 0.0, 1.0)
        self.background = self.quantise(background_mm)
        # Far dropouts come in patches (low reflectance, oblique surfaces), not salt noise.
        self.background[(far > 0) & (0.5 + 0.3 * _blobs(rng, h, w, 3 * PATTERN_CELLS) < far)] = 0
        self.n_flicker = int(FLICKER_FRACTION * h * w)
        self.kernel = np.ones((3, 3), np.uint8)

    def quantise(self, z_mm: np.ndarray) -> np.ndarray:
        """uint16 millimetres through rounded disparity (0 stays 0: no reading)."""
        disp = np.rint(DISPARITY_MM / np.maximum(z_mm, 1.0) + self.pattern)
        z = DISPARITY_MM / np.maximum(disp, 1.0)
        z[(z_mm <= MIN_MM) | (z_mm >= 65535)] = 0
        return z.astype(np.uint16)

    def measure(
        self,
        legs_mm: np.ndarray,
        silhouette: np.ndarray,
        rng: np.random.Generator,
        blind: np.ndarray | None = None,
    ) -> np.ndarray:
        """One depth frame: the legs (``legs_mm``, where ``silhouette``) over the background.

        ``blind`` marks pixels the sun washes out (no reading).
        """
        out = self.background.copy()
        if silhouette.any():
            legs = self.quantise(legs_mm)
            np.copyto(out, legs, where=silhouette)
            mask = silhouette.view(np.uint8)
            edge = (cv2.dilate(mask, self.kernel) != cv2.erode(mask, self.kernel)) & self.edge_drop
            out[edge] = 0
        flat = out.reshape(-1)
        idx = rng.integers(0, flat.size, self.n_flicker)
        vals = flat[idx].astype(np.float32)
        step = rng.choice(np.array([-1.0, 1.0], dtype=np.float32), self.n_flicker)
        disp = np.rint(DISPARITY_MM / np.maximum(vals, 1.0)) + step
        flicked = (DISPARITY_MM / np.maximum(disp, 1.0)).astype(np.uint16)
        flat[idx] = np.where(vals > 0, flicked, 0)
        if blind is not None:
            out[blind] = 0
        return out
