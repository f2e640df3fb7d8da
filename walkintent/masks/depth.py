"""Leg masks from depth frames: back-projection, floor and background removal, components.

Per frame, every pixel with a reading (depth > 0) is back-projected with the pinhole
intrinsics to a camera-frame point ``P = z · ((u + 0.5 - cx) / fx, (v + 0.5 - cy) / fy, 1)``
(metres, X right, Y down, Z along the optical axis).  The floor is a plane ``n · P + d = 0`` with
``n`` the unit up-vector in camera coordinates and ``d`` the camera's height, so
``height(P) = n · P + d``:

* when the dataset gives ``camera.height_m`` and ``camera.pitch_deg``, the plane is known:
  ``n = (0, -cos(pitch), -sin(pitch))``, ``d = height_m`` (the walker frame of
  :mod:`walkintent.synthetic.camera`);
* otherwise it is fitted (:func:`fit_floor_ransac`): RANSAC on the points of the lower image half
  (where the floor between and around the feet is), seeded so the result is reproducible, then a
  least-squares refinement on the inliers.

A pixel is a *candidate* user pixel when it has a reading, lies more than ``floor_margin_m``
off the floor plane, at most ``max_height_m`` above it, and at most ``max_distance_m`` away from
the camera horizontally (along the floor): the wall/room behind the user is farther.  Of the
candidates, connected components (8-connectivity) that touch the central columns
(``central_fraction`` of the width, the region between the walker's handles) and cover at least
``min_component_fraction`` of the frame are kept; the rest (specks, objects at the side) dropped.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from walkintent.data.schema import CameraInfo


@dataclass(frozen=True)
class DepthMaskConfig:
    """Thresholds of the depth-mask algorithm (metres unless named otherwise).

    The defaults suit the paper's walker: the legs are 0.4-1 m behind the camera, the room
    behind them at 2.5 m or more, the camera 0.45 m above the floor.
    """

    #: Points within this distance of the floor plane are floor (noise + quantisation margin;
    #: the synthetic floor lies within 2 mm of the plane at 1 m, 6 mm at 3 m).  Points *below*
    #: the plane by more than this are not floor either (feet pixels in front of it).
    floor_margin_m: float = 0.015
    #: Points higher than this above the floor are not legs (ceilings, furniture tops).
    max_height_m: float = 1.5
    #: Points farther than this from the camera, along the floor, are background.
    max_distance_m: float = 1.6
    #: Fraction of the width, centred, that a kept component must overlap (between the handles).
    central_fraction: float = 0.5
    #: Components smaller than this fraction of the frame's pixels are specks and dropped.
    min_component_fraction: float = 0.002
    #: RANSAC (only when the camera geometry is unknown): iterations, inlier distance, seed.
    ransac_iterations: int = 200
    ransac_threshold_m: float = 0.02
    ransac_seed: int = 0
    #: RANSAC uses at most this many points of the lower image half (random subsample).
    ransac_max_points: int = 4000


@dataclass(frozen=True)
class Plane:
    """``height(P) = normal · P + offset`` for camera-frame points ``P`` (normal: unit, up)."""

    normal: np.ndarray  # float [3]
    offset: float

    def height(self, points: np.ndarray) -> np.ndarray:
        return points @ self.normal + self.offset


def known_floor(camera: CameraInfo) -> Plane | None:
    """The floor plane from ``height_m`` / ``pitch_deg``, or None when either is missing."""
    if camera.height_m is None or camera.pitch_deg is None:
        return None
    p = np.deg2rad(camera.pitch_deg)
    return Plane(np.array([0.0, -np.cos(p), -np.sin(p)]), float(camera.height_m))


def back_project(depth: np.ndarray, camera: CameraInfo) -> tuple[np.ndarray, np.ndarray]:
    """Camera-frame points float32 ``[..., H, W, 3]`` (metres) and the valid (depth > 0) mask."""
    z = depth.astype(np.float32) * np.float32(camera.depth_scale_mm / 1000.0)
    u = (np.arange(camera.width, dtype=np.float32) + 0.5 - camera.cx) / camera.fx
    v = (np.arange(camera.height, dtype=np.float32) + 0.5 - camera.cy) / camera.fy
    pts = np.stack([z * u[None, :], z * v[:, None], z], axis=-1, dtype=np.float32)
    return pts, depth > 0


def _plane_through(p: np.ndarray) -> tuple[np.ndarray, float] | None:
    n = np.cross(p[1] - p[0], p[2] - p[0])
    norm = float(np.linalg.norm(n))
    if norm < 1e-9:
        return None
    n = n / norm
    return n, float(-n @ p[0])


def fit_floor_ransac(
    depth: np.ndarray, camera: CameraInfo, config: DepthMaskConfig = DepthMaskConfig()
) -> Plane:
    """Fit the floor plane to the lower image half of one or more depth frames.

    RANSAC (``ransac_iterations`` random 3-point planes, generator seeded with ``ransac_seed``)
    keeps the plane with the most points within ``ransac_threshold_m``, then refines it by least
    squares (SVD) on those inliers.  The normal is oriented so the camera (the origin) is above
    the floor (positive height).  Raises ValueError when there are too few valid points.
    """
    depth = np.asarray(depth)
    if depth.ndim == 2:
        depth = depth[None]
    lower = depth[:, camera.height // 2 :]
    pts, valid = back_project(depth, camera)
    pts = pts[:, camera.height // 2 :][valid[:, camera.height // 2 :] & (lower > 0)]
    pts = pts.astype(np.float64)
    if len(pts) < 3:
        raise ValueError("too few depth readings in the lower image half to fit the floor")
    rng = np.random.default_rng(config.ransac_seed)
    if len(pts) > config.ransac_max_points:
        pts = pts[rng.choice(len(pts), config.ransac_max_points, replace=False)]
    best, best_count = None, -1
    for _ in range(config.ransac_iterations):
        plane = _plane_through(pts[rng.choice(len(pts), 3, replace=False)])
        if plane is None:
            continue
        n, d = plane
        count = int((np.abs(pts @ n + d) < config.ransac_threshold_m).sum())
        if count > best_count:
            best, best_count = plane, count
    if best is None:
        raise ValueError("the lower image half is degenerate: no floor plane fits")
    n, d = best
    inl = pts[np.abs(pts @ n + d) < config.ransac_threshold_m]
    if len(inl) >= 3:
        centre = inl.mean(axis=0)
        n = np.linalg.svd(inl - centre, full_matrices=False)[2][-1]
        d = float(-n @ centre)
    if d < 0:  # the camera (origin) must be above the floor
        n, d = -n, -d
    return Plane(np.asarray(n, dtype=np.float64), float(d))


def floor_plane(
    depth: np.ndarray, camera: CameraInfo, config: DepthMaskConfig = DepthMaskConfig()
) -> Plane:
    """The known floor plane, else the one fitted to ``depth`` (all frames together)."""
    return known_floor(camera) or fit_floor_ransac(depth, camera, config)


def central_columns(width: int, fraction: float) -> slice:
    half = max(1, round(width * fraction / 2))
    return slice(max(0, width // 2 - half), min(width, width // 2 + half))


def _ray_maps(camera: CameraInfo, plane: Plane) -> tuple[np.ndarray, np.ndarray]:
    """Per-pixel ``A = n · r`` and ``B = |r|² − A²`` of the pixel's ray ``r = (u', v', 1)``.

    A point is ``P = z · r``, so its height is ``z · A + d`` and its squared distance along the
    floor ``|P|² − (n · P)² = z² · B``: two multiply-adds per pixel instead of back-projecting
    three coordinates (5× faster on a trial, the same result).
    """
    u = (np.arange(camera.width, dtype=np.float64) + 0.5 - camera.cx) / camera.fx
    v = (np.arange(camera.height, dtype=np.float64) + 0.5 - camera.cy) / camera.fy
    n = plane.normal
    a = n[0] * u[None, :] + n[1] * v[:, None] + n[2]
    b = u[None, :] ** 2 + v[:, None] ** 2 + 1.0 - a * a
    return a.astype(np.float32), b.astype(np.float32)


def candidate_masks(
    depth: np.ndarray, camera: CameraInfo, plane: Plane, config: DepthMaskConfig
) -> np.ndarray:
    """bool ``[N, H, W]``: readings above the floor, below the height and distance limits."""
    a, b = _ray_maps(camera, plane)
    z = depth.astype(np.float32) * np.float32(camera.depth_scale_mm / 1000.0)
    height = z * a + np.float32(plane.offset)
    horiz2 = z * z * b
    return (
        (depth > 0)
        & (np.abs(height) > config.floor_margin_m)
        & (height <= config.max_height_m)
        & (horiz2 <= np.float32(config.max_distance_m**2))
    )


def keep_central_components(mask: np.ndarray, config: DepthMaskConfig) -> np.ndarray:
    """One frame: the 8-connected components overlapping the central columns, minus specks."""
    h, w = mask.shape
    n, labels, stats, _ = cv2.connectedComponentsWithStats(mask.view(np.uint8), connectivity=8)
    if n <= 1:
        return np.zeros_like(mask)
    central = np.zeros(n, dtype=bool)
    central[labels[:, central_columns(w, config.central_fraction)].ravel()] = True  # no sort
    big = stats[:, cv2.CC_STAT_AREA] >= config.min_component_fraction * h * w
    keep = central & big
    keep[0] = False
    return keep[labels]


def depth_masks(
    depth: np.ndarray,
    camera: CameraInfo,
    config: DepthMaskConfig = DepthMaskConfig(),
    plane: Plane | None = None,
) -> np.ndarray:
    """Raw (unrepaired, unclassified) user masks bool ``[N, H, W]`` of depth ``[N, H, W]``."""
    depth = np.asarray(depth)
    if depth.ndim == 2:
        return depth_masks(depth[None], camera, config, plane)[0]
    if plane is None:
        plane = floor_plane(depth, camera, config)
    cand = candidate_masks(depth, camera, plane, config)
    return np.stack([keep_central_components(m, config) for m in cand]) if len(cand) else cand
