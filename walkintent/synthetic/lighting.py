"""Light conditions of a trial: brightness, colour cast, side light, shadows and sun glare.

``sunlight`` trials also get glare: slowly drifting blobs that saturate the RGB image and blind
the depth sensor (its structured light drowns in the sun's infrared), at times over most of the
legs, so a depth-based leg mask cannot be trusted there.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from walkintent.data.schema import CameraInfo

NOISE_BANK = 8  # pre-drawn sensor-noise frames, picked at random per frame


@dataclass(frozen=True)
class Light:
    name: str
    gain: np.ndarray  # float32 [H, W, 3]: brightness × colour cast × side light
    shadow: float  # how much a leg's shadow darkens the floor, 0..1
    shadow_dir: np.ndarray  # [3] direction the light travels (walker frame, z < 0)
    noise: np.ndarray  # float32 [NOISE_BANK, H, W, 3]
    side: float  # +1 / -1: the image side the light comes from (for limb shading)


def make_light(name: str, camera: CameraInfo, rng: np.random.Generator) -> Light:
    h, w = camera.height, camera.width
    side = float(rng.choice([-1.0, 1.0]))
    x = np.linspace(-1.0, 1.0, w, dtype=np.float32)[None, :, None]
    if name == "indoor_dim":
        level, cast, slope, shadow, sigma = rng.uniform(0.5, 0.68), (1.08, 0.95, 0.78), 0.1, 0.2, 4
    elif name == "indoor_bright":
        level, cast, slope, shadow, sigma = rng.uniform(0.9, 1.1), (0.97, 1.0, 1.05), 0.05, 0.35, 2
    elif name == "window_side":
        level, cast, slope, shadow, sigma = rng.uniform(0.75, 0.95), (0.95, 1.0, 1.1), 0.35, 0.5, 3
    else:  # sunlight
        level, cast, slope, shadow, sigma = rng.uniform(1.15, 1.35), (1.1, 1.02, 0.9), 0.25, 0.7, 3
    cast_v = np.asarray(cast, dtype=np.float32) * rng.uniform(0.95, 1.05, 3).astype(np.float32)
    gain = level * cast_v[None, None, :] * (1.0 + slope * side * -x)
    gain = np.broadcast_to(gain, (h, w, 3)).astype(np.float32)
    noise = rng.normal(0.0, sigma, (NOISE_BANK, h, w, 3)).astype(np.float32)
    direction = np.array([rng.uniform(-0.6, 0.2), side * rng.uniform(0.1, 0.6), -1.0])
    return Light(name, gain, shadow, direction, noise, side)


class Glare:
    """Drifting sun-glare blobs for ``sunlight`` trials: a soft mask per frame in [0, 1]."""

    def __init__(self, camera: CameraInfo, n_frames: int, rng: np.random.Generator) -> None:
        self.size = (camera.width, camera.height)
        every = 45  # a new random blob field every 1.5 s, blended in between
        self.every = every
        self.keys = rng.standard_normal((n_frames // every + 2, 5, 5)).astype(np.float32)
        # Coverage swings between a little and most of the image.
        t = np.arange(n_frames)
        phase = rng.uniform(0, 2 * np.pi)
        self.threshold = (0.3 + 0.9 * np.sin(2 * np.pi * t / rng.uniform(150, 300) + phase)).astype(
            np.float32
        )

    def frame(self, i: int) -> np.ndarray:
        k, a = divmod(i, self.every)
        w = np.float32(a / self.every)
        low = (1 - w) * self.keys[k] + w * self.keys[k + 1]
        field = cv2.resize(low, self.size, interpolation=cv2.INTER_CUBIC)
        return np.clip((field - self.threshold[i]) * 2.5, 0.0, 1.0)
