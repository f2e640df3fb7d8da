"""Register a depth image to the colour camera from the two lenses and their extrinsics.

Each valid depth pixel is lifted to 3-D with the depth camera's pinhole model, moved into the
colour camera's frame (``X_c = R X_d + t``) and projected with the colour lens; where several
land on one colour pixel the nearest wins (a z-buffer), as librealsense's ``align`` does. Lens
distortion is not undone (the RealSense depth stream has none; colour's is small) — the map
can point at the wrapper's aligned topic instead when that matters.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from walkintent.importers.recording import Intrinsics


def register_depth(
    depth: np.ndarray,
    depth_lens: Intrinsics,
    colour_lens: Intrinsics,
    rotation: Sequence[float] | None,
    translation_m: Sequence[float] | None,
    scale_mm: float,
) -> np.ndarray:
    """uint16 depth ``[H_c, W_c]`` in the colour camera's pixels, in the input's units."""
    if depth.shape != (depth_lens.height, depth_lens.width):
        depth_lens = depth_lens.scaled(depth.shape[1], depth.shape[0])
    rot = np.asarray(rotation if rotation is not None else np.eye(3).ravel(), float).reshape(3, 3)
    trans = np.asarray(translation_m if translation_m is not None else (0, 0, 0), float)
    v, u = np.nonzero(depth)
    z = depth[v, u].astype(np.float64) * (scale_mm / 1000.0)
    points = np.stack(
        [(u - depth_lens.cx) / depth_lens.fx * z, (v - depth_lens.cy) / depth_lens.fy * z, z]
    )
    moved = rot @ points + trans[:, None]
    front = moved[2] > 1e-6
    moved = moved[:, front]
    uc = np.rint(colour_lens.fx * moved[0] / moved[2] + colour_lens.cx).astype(np.int64)
    vc = np.rint(colour_lens.fy * moved[1] / moved[2] + colour_lens.cy).astype(np.int64)
    inside = (uc >= 0) & (uc < colour_lens.width) & (vc >= 0) & (vc < colour_lens.height)
    units = np.rint(moved[2, inside] * 1000.0 / scale_mm)
    flat = vc[inside] * colour_lens.width + uc[inside]
    out = np.full(colour_lens.width * colour_lens.height, np.inf)
    np.minimum.at(out, flat, units)
    out[~np.isfinite(out)] = 0
    return np.clip(out, 0, 65535).astype(np.uint16).reshape(colour_lens.height, colour_lens.width)
