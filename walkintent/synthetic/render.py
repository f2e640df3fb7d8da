"""Draw the user's legs over the room: RGB, depth and the leg silhouette of every frame.

Each leg is a thigh, a two-part shank (the trouser leg, wide and swaying for loose trousers) and
a shoe, drawn as shaded convex polygons with sub-pixel precision.  All geometry is projected for
the whole trial at once with NumPy; the per-frame loop only calls OpenCV's drawing and warping.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from walkintent.synthetic.camera import Geometry
from walkintent.synthetic.depth import DepthSensor
from walkintent.synthetic.gait import LegPoses
from walkintent.synthetic.lighting import NOISE_BANK, Glare, Light
from walkintent.synthetic.motion import WalkerPose, to_walker
from walkintent.synthetic.participants import Appearance, Body
from walkintent.synthetic.scene import Background

SHIFT = 4  # OpenCV sub-pixel bits
ONE = 1 << SHIFT
SHOE_HALF_WIDTH_M = 0.045
HEM_RAISE_M = -0.01  # the hem covers the top of the shoe


@dataclass
class Frames:
    rgb: np.ndarray  # uint8 [T, H, W, 3]
    depth: np.ndarray  # uint16 [T, H, W]
    silhouette: np.ndarray  # bool [T, H, W]


def _trailing(x: np.ndarray, tau_frames: float) -> np.ndarray:
    """First-order low-pass along the time axis: where loose cloth lags the leg."""
    out = np.empty_like(x)
    acc = x[0].copy()
    a = 1.0 / max(tau_frames, 1.0)
    for i in range(len(x)):
        acc += a * (x[i] - acc)
        out[i] = acc
    return out


def _quad(a: np.ndarray, b: np.ndarray, wa: np.ndarray, wb: np.ndarray, side: float) -> np.ndarray:
    """Corners [..., 4, 2] of a tapered band from pixel ``a`` to ``b``; the first two corners
    are on the lit side."""
    d = b - a
    n = np.stack([-d[..., 1], d[..., 0]], axis=-1)
    n /= np.maximum(np.linalg.norm(n, axis=-1, keepdims=True), 1e-6)
    n *= np.where(n[..., :1] * side > 0, -1.0, 1.0)
    return np.stack(
        [
            a + n * wa[..., None],
            b + n * wb[..., None],
            b - n * wb[..., None],
            a - n * wa[..., None],
        ],
        axis=-2,
    )


def _fixed(points: np.ndarray, limit: float) -> np.ndarray:
    return np.rint(np.clip(points, -limit, limit) * ONE).astype(np.int32)


class LegRenderer:
    """Projects one trial's leg poses and draws them frame by frame."""

    def __init__(
        self,
        geometry: Geometry,
        walker: WalkerPose,
        legs: LegPoses,
        body: Body,
        look: Appearance,
        light: Light,
    ) -> None:
        cam = geometry.camera
        self.geometry, self.light = geometry, light
        limit = 4.0 * max(cam.width, cam.height)
        up = np.array([0.0, 0.0, 1.0])
        hem = legs.ankle + HEM_RAISE_M * up
        if look.loose:
            lag = _trailing(hem, tau_frames=4.0)
            hem = hem + 0.9 * (lag - hem) * np.array([1.0, 1.0, 0.0])
        r = body.leg_radius_m
        r_hem = 2.0 * r if look.loose else 1.05 * r
        mid = 0.5 * (legs.knee + hem)
        names = ("hip", "knee", "mid", "hem", "heel", "toe", "ankle")
        world = np.stack([legs.hip, legs.knee, mid, hem, legs.heel, legs.toe, legs.ankle], axis=2)
        cam_pts = geometry.to_camera(to_walker(world.reshape(len(world), -1, 3), walker))
        px, z = geometry.project(cam_pts)
        px = px.reshape(world.shape[:3] + (2,))
        z = z.reshape(world.shape[:3])
        p = {n: px[:, :, k] for k, n in enumerate(names)}
        zz = {n: z[:, :, k] for k, n in enumerate(names)}
        f = cam.fx

        def width(radius: float, name: str) -> np.ndarray:
            return radius * f / zz[name]

        segs = [
            ("hip", "knee", 1.45 * r, 1.15 * r),
            ("knee", "mid", 1.15 * r, 0.5 * (1.15 * r + r_hem) + 0.1 * r),
            ("mid", "hem", 0.5 * (1.15 * r + r_hem) + 0.1 * r, r_hem),
        ]
        quads = [_quad(p[a], p[b], width(ra, a), width(rb, b), light.side) for a, b, ra, rb in segs]
        self.limbs = _fixed(np.stack(quads, axis=2), limit)  # [T, 2, 3, 4, 2]
        self.limb_mm = np.stack([0.5 * (zz[a] + zz[b]) for a, b, _, _ in segs], axis=2) * 1000
        lit = []
        for q in quads:
            a0, b0, b1, a1 = (q[..., k, :] for k in range(4))
            lit.append(np.stack([a0, b0, b0 + 0.7 * (b1 - b0), a0 + 0.7 * (a1 - a0)], axis=-2))
        self.lit = _fixed(np.stack(lit, axis=2), limit)
        self.knee_px = _fixed(p["knee"], limit)
        self.knee_r = np.rint(width(1.15 * r, "knee") * ONE).astype(np.int32)
        shoe = [
            _quad(
                p["heel"],
                p["toe"],
                width(0.8 * SHOE_HALF_WIDTH_M, "heel"),
                width(SHOE_HALF_WIDTH_M, "toe"),
                light.side,
            ),
            _quad(
                p["ankle"],
                p["toe"],
                width(0.8 * SHOE_HALF_WIDTH_M, "ankle"),
                width(SHOE_HALF_WIDTH_M, "toe"),
                light.side,
            ),
        ]
        self.shoe = _fixed(np.concatenate(shoe, axis=2), limit)  # [T, 2, 8, 2]
        self.shoe_mm = (zz["heel"] + zz["toe"] + zz["ankle"]) / 3 * 1000
        self.order = np.argsort(-z.mean(axis=2), axis=1)  # far leg first
        self.trouser = np.array(look.trouser_rgb, dtype=float)
        self.shoe_rgb = np.array(look.shoe_rgb, dtype=float)
        self.pattern = look.trouser_pattern
        self.hem_px = _fixed(p["hem"], limit)
        self.shadow = self._shadows(world, walker, r, limit)

    def _shadows(self, world: np.ndarray, walker: WalkerPose, r: float, limit: float) -> np.ndarray:
        """Floor polygons [T, 2, 2, 4, 2] of each leg's shank and shoe, cast along the light."""
        d = self.light.shadow_dir
        pts = to_walker(world[:, :, [1, 3, 4, 5]].reshape(len(world), -1, 3), walker)
        on_floor = pts - pts[..., 2:3] / d[2] * d
        px, z = self.geometry.project(self.geometry.to_camera(on_floor))
        px = px.reshape(world.shape[:2] + (4, 2))
        z = z.reshape(world.shape[:2] + (4,))
        f = self.geometry.camera.fx
        w = np.array([1.1 * r, r, 0.8 * SHOE_HALF_WIDTH_M, SHOE_HALF_WIDTH_M]) * f / z
        shank = _quad(px[:, :, 0], px[:, :, 1], w[..., 0], w[..., 1], 1.0)
        foot = _quad(px[:, :, 2], px[:, :, 3], w[..., 2], w[..., 3], 1.0)
        return _fixed(np.stack([shank, foot], axis=2), limit)

    def draw_shadow(self, i: int, mask: np.ndarray) -> None:
        for leg in range(2):
            for q in self.shadow[i, leg]:
                cv2.fillConvexPoly(mask, q, 255, cv2.LINE_8, SHIFT)

    def draw(self, i: int, img: np.ndarray, legs_mm: np.ndarray) -> None:
        """Legs of frame ``i`` into ``img`` (uint8 RGB) and their depth into ``legs_mm``."""
        dark = tuple(self.trouser * 0.75)
        bright = tuple(np.minimum(self.trouser * 1.2 + 8, 255))
        line = tuple(np.minimum(self.trouser * 1.6 + 30, 255))
        shoe_dark, shoe_lit = tuple(self.shoe_rgb * 0.7), tuple(self.shoe_rgb)
        aa = cv2.LINE_AA
        for leg in self.order[i]:
            limbs, lit = self.limbs[i, leg], self.lit[i, leg]
            # Thigh first (behind), then the shoe, then the trouser leg over the shoe's top.
            cv2.fillConvexPoly(img, limbs[0], dark, aa, SHIFT)
            cv2.fillConvexPoly(img, lit[0], bright, aa, SHIFT)
            cv2.fillConvexPoly(legs_mm, limbs[0], float(self.limb_mm[i, leg, 0]), cv2.LINE_8, SHIFT)
            shoe = cv2.convexHull(self.shoe[i, leg])
            cv2.fillConvexPoly(img, shoe, shoe_dark, aa, SHIFT)
            cv2.fillConvexPoly(img, self.shoe[i, leg, :4], shoe_lit, aa, SHIFT)
            cv2.fillConvexPoly(legs_mm, shoe, float(self.shoe_mm[i, leg]), cv2.LINE_8, SHIFT)
            for k in (1, 2):
                cv2.fillConvexPoly(img, limbs[k], dark, aa, SHIFT)
                cv2.fillConvexPoly(img, lit[k], bright, aa, SHIFT)
                mm = float(self.limb_mm[i, leg, k])
                cv2.fillConvexPoly(legs_mm, limbs[k], mm, cv2.LINE_8, SHIFT)
            knee, kr = tuple(self.knee_px[i, leg].tolist()), int(self.knee_r[i, leg])
            cv2.circle(img, knee, kr, dark, -1, aa, SHIFT)
            cv2.circle(legs_mm, knee, kr, float(self.limb_mm[i, leg, 0]), -1, cv2.LINE_8, SHIFT)
            if self.pattern == "stripes":
                cv2.line(img, knee, tuple(self.hem_px[i, leg].tolist()), line, 1, aa, SHIFT)
            elif self.pattern == "checks":
                for k in (1, 2):
                    a, b = limbs[k][0].tolist(), limbs[k][3].tolist()
                    cv2.line(img, tuple(a), tuple(b), line, 1, aa, SHIFT)


def render_frames(
    background: Background,
    legs: LegRenderer,
    light: Light,
    sensor: DepthSensor,
    n_frames: int,
    rng: np.random.Generator,
    glare: Glare | None = None,
) -> Frames:
    """Compose every frame: room, leg shadows, legs, light, sensor noise, glare, depth."""
    w, h = background.size
    rgb = np.empty((n_frames, h, w, 3), dtype=np.uint8)
    depth = np.empty((n_frames, h, w), dtype=np.uint16)
    sil = np.empty((n_frames, h, w), dtype=bool)
    img = np.empty((h, w, 3), dtype=np.uint8)
    mask = np.empty((h, w), dtype=np.uint8)
    legs_mm = np.empty((h, w), dtype=np.float32)
    blur = max(3, (w // 24) | 1)
    shade = np.float32(light.shadow / 255.0)
    pick = rng.integers(0, NOISE_BANK, n_frames)
    for i in range(n_frames):
        background.render(i, img)
        mask.fill(0)
        legs.draw_shadow(i, mask)
        legs_mm.fill(0)
        legs.draw(i, img, legs_mm)
        silhouette = legs_mm > 0
        soft = cv2.blur(mask, (blur, blur))
        soft[silhouette] = 0
        factor = 1.0 - shade * soft.astype(np.float32)
        out = img.astype(np.float32)
        out *= light.gain
        out *= factor[..., None]
        out += light.noise[pick[i]]
        blind = None
        if glare is not None:
            g = glare.frame(i)
            out += (220.0 * g)[..., None]
            blind = g > 0.45
        np.clip(out, 0, 255, out=out)
        rgb[i] = out
        sil[i] = silhouette
        depth[i] = sensor.measure(legs_mm, silhouette, rng, blind)
    return Frames(rgb, depth, sil)
