"""The room the camera sees behind the user: a textured floor with tape stripes, and a far wall.

The floor is one pre-rendered texture covering the whole path, warped into each frame with the
homography of the walker's pose, so it translates while walking, swings during the turn and is
still while the walker stands.  The wall is a cylinder of radius ``wall_m`` around the camera
(a panorama remapped by the walker's yaw): it only moves when the walker turns.
"""

from __future__ import annotations

import cv2
import numpy as np

from walkintent.synthetic.camera import Geometry
from walkintent.synthetic.motion import WalkerPose

TAPE_COLOURS = ((230, 200, 40), (235, 235, 235), (40, 90, 200), (200, 50, 40), (40, 160, 80))
FLOOR_KINDS = ("linoleum", "tiles", "planks")


def _smooth_noise(rng: np.random.Generator, shape: tuple[int, int], cell: int) -> np.ndarray:
    """Zero-mean, unit-ish noise with features about ``cell`` pixels wide."""
    low = rng.standard_normal((max(shape[0] // cell, 2) + 1, max(shape[1] // cell, 2) + 1))
    return cv2.resize(low.astype(np.float32), (shape[1], shape[0]), interpolation=cv2.INTER_CUBIC)


def _to_grid(coords: np.ndarray, period: float) -> np.ndarray:
    """Distance from each coordinate to the nearest multiple of ``period``."""
    r = coords % period
    return np.minimum(r, period - r)


def floor_texture(
    rng: np.random.Generator, extent_m: tuple[float, float, float, float], res_m: float
) -> tuple[np.ndarray, np.ndarray]:
    """A floor texture over ``extent_m`` = (x0, y0, x1, y1) world metres.

    Returns the RGB texture and the 3×3 map from texture pixels to world floor points.
    """
    x0, y0, x1, y1 = extent_m
    w, h = int(np.ceil((x1 - x0) / res_m)), int(np.ceil((y1 - y0) / res_m))
    base = np.array(
        [rng.uniform(110, 200), rng.uniform(100, 180), rng.uniform(80, 170)], dtype=np.float32
    )
    tex = np.empty((h, w, 3), dtype=np.float32)
    tex[:] = base
    mottle = _smooth_noise(rng, (h, w), max(int(0.3 / res_m), 2))
    fine = _smooth_noise(rng, (h, w), max(int(0.04 / res_m), 1))
    tex += (14 * mottle + 9 * fine)[..., None]
    xs = x0 + (np.arange(w) + 0.5) * res_m
    ys = y0 + (np.arange(h) + 0.5) * res_m
    kind = FLOOR_KINDS[int(rng.integers(len(FLOOR_KINDS)))]
    if kind == "tiles":
        period = rng.uniform(0.3, 0.6)
        lines = (_to_grid(ys, period)[:, None] < 0.006) | (_to_grid(xs, period)[None] < 0.006)
        tex[lines] *= 0.7
    elif kind == "planks":
        period = rng.uniform(0.12, 0.2)
        tex *= (1.0 + 0.08 * np.sin(2 * np.pi * ys / period))[:, None, None]
        tex[_to_grid(ys, period) < 0.003] *= 0.75
    # Tape across the first straight, across the second, and along both.
    tape = TAPE_COLOURS[int(rng.integers(len(TAPE_COLOURS)))]
    width = rng.uniform(0.04, 0.06)
    for xc in np.arange(x0 + rng.uniform(0.3, 1.2), x1, rng.uniform(0.9, 1.6)):
        tex[:, np.abs(xs - xc) < width / 2] = tape
    for yc in (-0.5, 0.5):
        tex[np.abs(ys - yc + rng.uniform(-0.1, 0.1)) < width / 2] = tape
    tex = np.clip(tex, 0, 255).astype(np.uint8)
    to_world = np.array([[res_m, 0, x0 + res_m / 2], [0, res_m, y0 + res_m / 2], [0, 0, 1.0]])
    return tex, to_world


def wall_panorama(
    rng: np.random.Generator, wall_m: float, top_m: float, res_m: float
) -> np.ndarray:
    """A 360° strip of wall from the floor up to ``top_m``: skirting, doors, furniture."""
    w = int(np.ceil(2 * np.pi * wall_m / res_m))
    h = int(np.ceil(top_m / res_m)) + 2
    zs = top_m - np.arange(h) * res_m  # row 0 is the top
    colour = np.array([rng.uniform(150, 230), rng.uniform(150, 220), rng.uniform(130, 210)])
    pano = np.empty((h, w, 3), dtype=np.float32)
    pano[:] = colour.astype(np.float32)
    pano += (8 * _smooth_noise(rng, (h, w), max(int(0.2 / res_m), 2)))[..., None]
    x = 0.0
    while x < 2 * np.pi * wall_m - 1.0:  # doors, cupboards and plants along the wall
        x += rng.uniform(0.4, 1.5)
        width = rng.uniform(0.3, 0.9)
        c0, c1 = int(x / res_m), int((x + width) / res_m)
        item = rng.uniform(30, 200, 3)
        height = rng.uniform(0.3, top_m)
        pano[zs < height, c0:c1] = item
        pano[zs < height, c0 : c0 + 2] *= 0.5  # frame edge
        x += width
    pano[zs < rng.uniform(0.06, 0.12)] = rng.uniform(20, 120, 3)  # skirting board
    return np.clip(pano, 0, 255).astype(np.uint8)


class Background:
    """Per-frame floor and wall image, and the (static) depth of both, in millimetres."""

    def __init__(
        self,
        geometry: Geometry,
        walker: WalkerPose,
        rng: np.random.Generator,
        wall_m: float,
    ) -> None:
        cam = geometry.camera
        self.size = (cam.width, cam.height)
        self.walker = walker
        rays = geometry.rays()
        walker_rays = rays @ geometry.rotation()  # (x/z, y/z, 1) → walker coordinates per unit Z
        horiz = np.hypot(walker_rays[..., 0], walker_rays[..., 1])
        down = -walker_rays[..., 2]
        z_floor = np.where(down > 0, cam.height_m / np.maximum(down, 1e-9), np.inf)
        self.is_wall = (down <= 0) | (z_floor * horiz > wall_m)
        z_wall = wall_m / np.maximum(horiz, 1e-9)
        self.depth_mm = (np.where(self.is_wall, z_wall, z_floor) * 1000).astype(np.float32)
        self.wall_rows = int(np.nonzero(self.is_wall.any(axis=1))[0].max()) + 1
        # Rows above the first floor pixel are all wall: warping them would be slow and wasted.
        self.floor_row = int(np.nonzero(~self.is_wall.all(axis=1))[0].min())
        self._wall_mask = self.is_wall[: self.wall_rows, :, None]
        # Wall: azimuth and height of each wall pixel on the panorama.
        top = cam.height_m + wall_m * float((walker_rays[0, :, 2] / horiz[0]).max()) + 0.05
        res_w = 2 * np.pi * wall_m / max(cam.width * 8, 600)
        self.pano = wall_panorama(rng, wall_m, top, res_w)
        az = np.arctan2(walker_rays[..., 1], -walker_rays[..., 0])[: self.wall_rows]
        height = cam.height_m + wall_m * walker_rays[..., 2] / np.maximum(horiz, 1e-9)
        height = height[: self.wall_rows]
        self.pano_cols = self.pano.shape[1]
        self._pad = int(np.ceil(np.abs(az).max() / (2 * np.pi) * self.pano_cols)) + 2
        self.pano = np.concatenate(
            [self.pano[:, -self._pad :], self.pano, self.pano[:, : self._pad]], axis=1
        )
        self._map_x = (-az / (2 * np.pi) * self.pano_cols + self._pad).astype(np.float32)
        self._map_y = np.clip((top - height) / res_w, 0, self.pano.shape[0] - 1).astype(np.float32)
        # Floor: a texture over the whole path plus what the camera can see around it.
        reach = wall_m + 0.5
        xy = walker.xy
        extent = (
            float(xy[:, 0].min() - reach),
            float(xy[:, 1].min() - reach),
            float(xy[:, 0].max() + reach),
            float(xy[:, 1].max() + reach),
        )
        res_f = float(np.clip(0.015 * 160 / cam.width, 0.008, 0.04))
        self.floor, to_world = floor_texture(rng, extent, res_f)
        self._floor_h = geometry.floor_homography()
        self._to_world = to_world

    def floor_to_image(self, frame: int) -> np.ndarray:
        """3×3 map from world floor points to pixels for ``frame``'s walker pose."""
        yaw = float(self.walker.yaw[frame])
        px, py = self.walker.xy[frame]
        c, s = np.cos(yaw), np.sin(yaw)
        to_walker = np.array([[c, s, -(c * px + s * py)], [-s, c, s * px - c * py], [0, 0, 1.0]])
        return self._floor_h @ to_walker

    def render(self, frame: int, out: np.ndarray) -> None:
        """Draw the floor and wall of ``frame`` into ``out`` (uint8 [H, W, 3])."""
        r0 = self.floor_row
        below = np.array([[1.0, 0, 0], [0, 1.0, -r0], [0, 0, 1.0]])
        m = below @ self.floor_to_image(frame) @ self._to_world
        cv2.warpPerspective(
            self.floor,
            m,
            (self.size[0], self.size[1] - r0),
            dst=out[r0:],
            flags=cv2.INTER_LINEAR,
            borderMode=cv2.BORDER_REPLICATE,
        )
        shift = float(self.walker.yaw[frame]) / (2 * np.pi) * self.pano_cols
        shift = shift % self.pano_cols
        wall = cv2.remap(
            self.pano,
            self._map_x + np.float32(shift),
            self._map_y,
            cv2.INTER_LINEAR,
            borderMode=cv2.BORDER_REPLICATE,
        )
        np.copyto(out[: self.wall_rows], wall, where=self._wall_mask)
