"""A footstep-driven gait model: leg joint positions per camera frame, and the foot contacts.

Step length grows with speed (``0.5 · speed^0.68`` m, scaled by leg length) so that cadence stays
in the realistic 1.6–2.0 steps/s over the protocol's speeds.  Each step is 20 % double support
and 80 % swing of one foot (stance ≈ 60 % of the gait cycle).  Feet are placed beside the pelvis
path, rotated to the heading at landing, so on a turn they turn with the pelvis and the inner foot
takes shorter steps; on stop the last two steps bring the feet side by side.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from walkintent.data.schema import FEET, FootContact
from walkintent.synthetic.circuits import Timeline
from walkintent.synthetic.motion import Path, smoothstep
from walkintent.synthetic.participants import Body, GaitStyle

DOUBLE_SUPPORT = 0.2  # fraction of a step with both feet down
SIDE = (1.0, -1.0)  # lateral sign of FEET: left foot on the left (+y)
REFERENCE_LEG_M = 0.88


def step_length(speed: np.ndarray | float, leg_m: float) -> np.ndarray:
    return 0.5 * np.power(np.maximum(speed, 0.05), 0.68) * leg_m / REFERENCE_LEG_M


def cadence(speed: np.ndarray | float, body: Body, style: GaitStyle) -> np.ndarray:
    """Steps per second; a floor keeps slow turns stepping rather than shuffling."""
    raw = np.asarray(speed) / step_length(speed, body.leg_m) * style.cadence_factor
    return np.clip(raw, 1.4, 2.3)


@dataclass(frozen=True)
class Step:
    foot: int  # index into FEET
    start_s: float  # previous heel strike: the heel of this foot starts rising
    lift_s: float  # toe off
    land_s: float  # heel strike
    xy: np.ndarray  # [2] landing position of the ankle's floor point
    yaw: float


def step_boundaries(
    tl: Timeline, speed_of: Callable[[float], float], body: Body, style: GaitStyle
) -> tuple[np.ndarray, float]:
    """Heel-strike times from the walk onset on, and the true stop onset.

    The stop onset is the first heel strike at or after the nominal one; two more steps follow
    (the braking step and the closing step).
    """
    times = [tl.walk_s]
    while times[-1] < tl.stop_s:
        times.append(times[-1] + 1.0 / float(cadence(speed_of(times[-1]), body, style)))
    stop_s = times[-1]
    dur = 1.0 / float(cadence(speed_of(stop_s), body, style))
    times += [stop_s + dur, stop_s + 2 * dur]
    return np.array(times), dur


def plan_steps(
    bounds: np.ndarray, path: Path, body: Body, style: GaitStyle, turn_sign: float
) -> list[Step]:
    """Landing pose of each step: half a step ahead of the pelvis, beside it, toes out."""
    steps = []
    yaw_rate = np.gradient(path.yaw, path.t)
    peak_rate = max(float(np.abs(yaw_rate).max()), 1e-6)
    for k in range(len(bounds) - 1):
        foot = (style.first_foot + k) % 2
        start, land = float(bounds[k]), float(bounds[k + 1])
        dur = land - start
        xy, heading = path.at(land)
        _, ahead = path.at(land + 0.15)  # feet anticipate the turn a little
        turning = abs(float(np.interp(land, path.t, yaw_rate))) / peak_rate
        inner = SIDE[foot] == turn_sign
        asym = 1.0 - 0.35 * turning if inner else 1.0 + 0.1 * turning
        forward = 0.5 * float(path.speed_at(land)) * dur * asym
        fwd = np.array([np.cos(heading), np.sin(heading)])
        left = np.array([-np.sin(heading), np.cos(heading)])
        target = xy + forward * fwd + SIDE[foot] * style.step_width_m / 2 * left
        yaw = float(ahead) + SIDE[foot] * style.toe_out_rad
        steps.append(Step(foot, start, start + DOUBLE_SUPPORT * dur, land, target, yaw))
    return steps


def contacts(steps: list[Step], sync_s: float) -> list[FootContact]:
    """Toe offs and heel strikes in time order, in seconds after the sync pulse."""
    events = [(s.lift_s, s.foot, "toe_off") for s in steps]
    events += [(s.land_s, s.foot, "heel_strike") for s in steps]
    events.sort()
    return [FootContact(round(t - sync_s, 4), FEET[f], e) for t, f, e in events]


@dataclass(frozen=True)
class LegPoses:
    """World-frame joint positions per frame, legs in ``FEET`` order."""

    hip: np.ndarray  # [T, 2, 3]
    knee: np.ndarray
    ankle: np.ndarray
    heel: np.ndarray
    toe: np.ndarray
    foot_yaw: np.ndarray  # [T, 2]
    phase: np.ndarray  # [T] steps taken (continuous), constant while standing


def _foot_track(
    t: np.ndarray, steps: list[Step], start_xy: np.ndarray, start_yaw: float, style: GaitStyle
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Floor point, yaw, lift height and pitch (toe up positive) of one foot per frame."""
    n = len(t)
    if not steps:
        return np.tile(start_xy, (n, 1)), np.full(n, start_yaw), np.zeros(n), np.zeros(n)
    starts = np.array([s.start_s for s in steps])
    lifts = np.array([s.lift_s for s in steps])
    lands = np.array([s.land_s for s in steps])
    to_xy = np.array([s.xy for s in steps])
    to_yaw = np.array([s.yaw for s in steps])
    from_xy = np.vstack([start_xy[None], to_xy[:-1]])
    from_yaw = np.concatenate([[start_yaw], to_yaw[:-1]])
    # The step whose heel rise has begun most recently (or -1 before the first).
    k = np.searchsorted(starts, t, side="right") - 1
    kc = np.clip(k, 0, None)
    before = k < 0
    rising = ~before & (t < lifts[kc])
    swing = ~before & (t >= lifts[kc]) & (t < lands[kc])
    prog = np.clip((t - lifts[kc]) / (lands[kc] - lifts[kc]), 0.0, 1.0)
    done = ~before & (t >= lands[kc])
    glide = smoothstep(prog)
    xy = np.where(
        swing[:, None], from_xy[kc] + glide[:, None] * (to_xy[kc] - from_xy[kc]), from_xy[kc]
    )
    xy = np.where(done[:, None], to_xy[kc], xy)
    xy = np.where(before[:, None], start_xy, xy)
    yaw = np.where(swing, from_yaw[kc] + glide * (to_yaw[kc] - from_yaw[kc]), from_yaw[kc])
    yaw = np.where(done, to_yaw[kc], np.where(before, start_yaw, yaw))
    height = np.where(swing, style.clearance_m * np.sin(np.pi * prog), 0.0)
    rise = np.clip((t - starts[kc]) / (lifts[kc] - starts[kc]), 0.0, 1.0)
    pitch = np.where(rising, -0.35 * rise, 0.0)
    swing_pitch = -0.35 * (1 - prog) ** 2 + 0.25 * np.sin(np.pi * prog) * prog
    pitch = np.where(swing, swing_pitch, pitch)
    return xy, yaw, height, pitch


def _foot_points(
    xy: np.ndarray, yaw: np.ndarray, height: np.ndarray, pitch: np.ndarray, body: Body
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Heel, toe and ankle [T, 3]; a raised heel pivots about the toe, a raised toe about the
    heel.  ``xy`` is the floor point under the ankle of the flat foot."""
    length = body.foot_m
    d = np.stack([np.cos(yaw), np.sin(yaw)], axis=-1)
    heel_flat = xy - 0.25 * length * d
    toe_flat = heel_flat + length * d
    cp, sp = np.cos(pitch), np.sin(pitch)
    toe_pivot = pitch < 0
    toe_xy = np.where(toe_pivot[:, None], toe_flat, heel_flat + length * cp[:, None] * d)
    toe_z = np.where(toe_pivot, height, height + length * sp)
    heel_xy = np.where(toe_pivot[:, None], toe_flat - length * cp[:, None] * d, heel_flat)
    heel_z = np.where(toe_pivot, height - length * sp, height)
    heel = np.concatenate([heel_xy, heel_z[:, None]], axis=-1)
    toe = np.concatenate([toe_xy, np.maximum(toe_z, 0.0)[:, None]], axis=-1)
    along = (toe - heel) / length
    up = np.concatenate([-sp[:, None] * d, cp[:, None]], axis=-1)
    ankle = heel + 0.25 * length * along + body.ankle_m * up
    return heel, toe, ankle


def _knee(hip: np.ndarray, ankle: np.ndarray, yaw: np.ndarray, body: Body) -> np.ndarray:
    """Two-link inverse kinematics; the knee bends toward the foot's forward direction."""
    l1, l2 = body.thigh_m, body.shank_m
    d = ankle - hip
    dist = np.linalg.norm(d, axis=-1, keepdims=True)
    u = d / np.maximum(dist, 1e-6)
    reach = np.clip(dist, 0.3 * (l1 + l2), 0.999 * (l1 + l2))
    fwd = np.stack([np.cos(yaw), np.sin(yaw), np.zeros_like(yaw)], axis=-1)
    n = fwd - np.sum(fwd * u, axis=-1, keepdims=True) * u
    n /= np.maximum(np.linalg.norm(n, axis=-1, keepdims=True), 1e-6)
    cos_a = np.clip((l1**2 + reach**2 - l2**2) / (2 * l1 * reach), -1.0, 1.0)
    return hip + l1 * (cos_a * u + np.sqrt(1 - cos_a**2) * n)


def leg_poses(
    path: Path,
    steps: list[Step],
    bounds: np.ndarray,
    body: Body,
    style: GaitStyle,
    rng: np.random.Generator,
) -> LegPoses:
    t = path.t
    xy0, yaw0 = path.at(t[0])
    left0 = np.array([-np.sin(yaw0), np.cos(yaw0)])
    heels, toes, ankles, yaws = [], [], [], []
    for foot in range(2):
        start_xy = xy0 + SIDE[foot] * style.step_width_m / 2 * left0
        start_yaw = float(yaw0) + SIDE[foot] * style.toe_out_rad
        own = [s for s in steps if s.foot == foot]
        fxy, fyaw, fh, fp = _foot_track(t, own, start_xy, start_yaw, style)
        heel, toe, ankle = _foot_points(fxy, fyaw, fh, fp, body)
        heels.append(heel), toes.append(toe), ankles.append(ankle), yaws.append(fyaw)
    phase = np.interp(t, bounds, np.arange(len(bounds), dtype=float))
    active = smoothstep((t - bounds[0]) / (bounds[1] - bounds[0])) - smoothstep(
        (t - bounds[-3]) / (bounds[-1] - bounds[-3])
    )
    s0 = SIDE[style.first_foot]
    fwd = np.stack([np.cos(path.yaw), np.sin(path.yaw)], axis=-1)
    left = np.stack([-np.sin(path.yaw), np.cos(path.yaw)], axis=-1)
    # Lateral sway toward the stance foot while walking; postural sway while standing.
    sway = -s0 * style.sway_m * np.sin(np.pi * phase) * active
    f1, f2 = rng.uniform(0.12, 0.25, 2)
    p1, p2 = rng.uniform(0, 2 * np.pi, 2)
    still = style.stand_sway_m * (1.0 - active)
    sway = sway + still * np.sin(2 * np.pi * f1 * t + p1)
    surge = still * np.sin(2 * np.pi * f2 * t + p2)
    centre = path.xy + left * sway[:, None] + fwd * surge[:, None]
    drop = active * (0.008 + style.pelvis_drop_m * (0.5 + 0.5 * np.cos(2 * np.pi * phase)))
    z = body.leg_m * 0.995 - drop
    pelvis_yaw = path.yaw - s0 * 0.08 * np.sin(np.pi * phase) * active
    hip = np.empty((len(t), 2, 3))
    for foot in range(2):
        off = SIDE[foot] * body.hip_half_width_m
        hip[:, foot, 0] = centre[:, 0] - np.sin(pelvis_yaw) * off
        hip[:, foot, 1] = centre[:, 1] + np.cos(pelvis_yaw) * off
        hip[:, foot, 2] = z
    ankle = np.stack(ankles, axis=1)
    foot_yaw = np.stack(yaws, axis=1)
    knee = _knee(hip, ankle, foot_yaw, body)
    return LegPoses(
        hip, knee, ankle, np.stack(heels, axis=1), np.stack(toes, axis=1), foot_yaw, phase
    )
