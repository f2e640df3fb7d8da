"""Where the user's pelvis goes on the floor, and how the walker follows it.

World frame: x, y on the floor (metres), z up; yaw 0 looks along +x, positive yaw turns left.
The walker is in front of the user and moves the same way, with a first-order velocity lag, so
the camera's view of the floor moves a little after the legs do: the confound the paper's VEL
labels carry.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from walkintent.data.schema import Circuit
from walkintent.synthetic.circuits import RAMP_S, Timeline, turn_s, turn_speed


def smoothstep(x: np.ndarray | float) -> np.ndarray:
    x = np.clip(x, 0.0, 1.0)
    return x * x * (3.0 - 2.0 * x)


def commanded_speed(t: np.ndarray, tl: Timeline, circuit: Circuit, speed: float) -> np.ndarray:
    """The speed the user aims for: the trial speed, slower along the turn's arc."""
    drop = speed - turn_speed(circuit.radius, speed)
    into = smoothstep((t - tl.turn_s) / 0.8)
    out = smoothstep((t - tl.walk_after_turn_s) / 0.8)
    return speed - drop * (into - out)


@dataclass(frozen=True)
class Path:
    """The pelvis path at the camera frame times ``t``."""

    t: np.ndarray  # [T] seconds
    xy: np.ndarray  # [T, 2]
    yaw: np.ndarray  # [T] heading
    speed: np.ndarray  # [T] m/s along the heading

    def at(self, times: np.ndarray | float) -> tuple[np.ndarray, np.ndarray]:
        """Position and heading at arbitrary times (linear interpolation)."""
        x = np.interp(times, self.t, self.xy[:, 0])
        y = np.interp(times, self.t, self.xy[:, 1])
        return np.stack([x, y], axis=-1), np.interp(times, self.t, self.yaw)

    def speed_at(self, times: np.ndarray | float) -> np.ndarray:
        return np.interp(times, self.t, self.speed)


def pelvis_path(
    t: np.ndarray,
    tl: Timeline,
    circuit: Circuit,
    speed: float,
    stop_s: float,
    stop_duration_s: float,
) -> Path:
    """Integrate the speed profile: ramp up at the walk onset, slow into the turn, stop over
    ``stop_duration_s`` (one step) from the true stop onset ``stop_s``."""
    ramp = smoothstep((t - tl.walk_s) / RAMP_S)
    brake = 1.0 - smoothstep((t - stop_s) / stop_duration_s)
    u = commanded_speed(t, tl, circuit, speed) * ramp * brake
    sign = -1.0 if circuit.turn == "right" else 1.0
    yaw = sign * np.pi / 2 * smoothstep((t - tl.turn_s) / turn_s(circuit.radius, speed))
    dt = np.diff(t, prepend=t[0])
    u_mid = np.concatenate([[0.0], 0.5 * (u[1:] + u[:-1])])
    yaw_mid = np.concatenate([[0.0], 0.5 * (yaw[1:] + yaw[:-1])])
    step = np.stack([np.cos(yaw_mid), np.sin(yaw_mid)], axis=-1) * (u_mid * dt)[:, None]
    return Path(t, np.cumsum(step, axis=0), yaw, u)


@dataclass(frozen=True)
class WalkerPose:
    """The walker (camera) pose per frame and the user's offset from it."""

    xy: np.ndarray  # [T, 2] world position of the point under the camera
    yaw: np.ndarray  # [T]
    gap: np.ndarray  # [T] distance from the camera's foot point back to the user's pelvis
    lateral: np.ndarray  # [T] the user's sideways offset (walker's left positive)


def follow(path: Path, rng: np.random.Generator) -> WalkerPose:
    """The walker tracks the user with a lagged velocity and a weak spring on the gap."""
    tau = rng.uniform(0.3, 0.6)
    gap0 = rng.uniform(0.62, 0.78)
    spring = rng.uniform(1.0, 1.6)  # 1/s: how fast the walker restores its distance
    dt = float(path.t[1] - path.t[0]) if len(path.t) > 1 else 1 / 30
    n = len(path.t)
    gap = np.empty(n)
    yaw = np.empty(n)
    lag_v, g, w_yaw = 0.0, gap0, float(path.yaw[0])
    for i in range(n):
        lag_v += dt / tau * (path.speed[i] - lag_v)
        v_w = max(0.0, lag_v + spring * (gap0 - g))
        g = max(g + (v_w - path.speed[i]) * dt, 0.4)
        w_yaw += dt / tau * (path.yaw[i] - w_yaw)
        gap[i], yaw[i] = g, w_yaw
    phase = rng.uniform(0, 2 * np.pi, 2)
    lateral = 0.012 * np.sin(2 * np.pi * 0.11 * path.t + phase[0]) + 0.006 * np.sin(
        2 * np.pi * 0.29 * path.t + phase[1]
    )
    ahead = np.stack([np.cos(yaw), np.sin(yaw)], axis=-1)
    left = np.stack([-np.sin(yaw), np.cos(yaw)], axis=-1)
    xy = path.xy + ahead * gap[:, None] - left * lateral[:, None]
    return WalkerPose(xy, yaw, gap, lateral)


def to_walker(points: np.ndarray, walker: WalkerPose) -> np.ndarray:
    """World points [T, ..., 3] into each frame's walker frame (x ahead, y left, z up)."""
    extra = points.ndim - 2
    c = np.cos(walker.yaw).reshape((-1,) + (1,) * extra)
    s = np.sin(walker.yaw).reshape((-1,) + (1,) * extra)
    dx = points[..., 0] - walker.xy[:, 0].reshape((-1,) + (1,) * extra)
    dy = points[..., 1] - walker.xy[:, 1].reshape((-1,) + (1,) * extra)
    return np.stack([c * dx + s * dy, -s * dx + c * dy, points[..., 2]], axis=-1)
