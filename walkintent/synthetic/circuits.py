"""The recording protocol: circuits, speeds, trial order, timing and the JOY / VEL labels.

A circuit is 10 s standing, a straight walk (3 m), a 90° turn, a straight walk and 10 s standing.
Every phase must survive the paper's sequence extraction: after down-sampling to 15 Hz, the span
where both JOY and VEL say the phase's class must hold at least ``MIN_AGREE_FRAMES_15HZ`` frames
(40-frame sequences plus margin).  The labels lose at most ``max(VEL lag) - min(JOY delay)`` of
each phase, so turns are slowed by the walker's angular-rate limit and straights last at least
``MIN_PHASE_S`` even at 1.0 m/s (there the straight is a little longer than 3 m).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from walkintent.data.schema import RADII, STOP, TRANSITIONS, TURNS, WALK, Circuit

FPS = 30.0
SPEEDS_MPS = (0.5, 0.7, 1.0)
CIRCUITS = tuple(Circuit(turn, radius) for turn in TURNS for radius in RADII)
LIGHTS = ("indoor_dim", "indoor_bright", "window_side")
SUNLIGHT = "sunlight"
SUNLIGHT_FRACTION = 0.05

STAND_S = 10.0
STRAIGHT_M = 3.0
RAMP_S = 0.6  # the user reaches walking speed within about one step
TURN_RADIUS_M = {"wide": 1.0, "tight": 0.45}
#: Shortest turn at 1.0 m/s; slower commanded speeds turn slower still (``TURN_SLOW_S``).
TURN_MIN_S = {"wide": 4.6, "tight": 5.4}
TURN_SLOW_S = 1.0

#: Observer's joystick reaction (can lead slightly) and the walker's velocity response.
JOY_DELAY_S = (0.25, 0.1, -0.1, 0.5)  # mean, std, min, max
VEL_LAG_S = (0.6, 0.1, 0.35, 0.85)
VEL_AFTER_JOY_S = 0.1  # VEL never switches earlier than this after JOY
MIN_AGREE_FRAMES_15HZ = 46
#: Worst label loss per phase: the latest VEL start minus the earliest JOY end.
MAX_LABEL_LOSS_S = max(VEL_LAG_S[3], JOY_DELAY_S[3] + VEL_AFTER_JOY_S) - JOY_DELAY_S[2]
#: Two 15 Hz frames per agreeing frame, one camera frame of rounding at each end.
MIN_PHASE_S = (2 * MIN_AGREE_FRAMES_15HZ + 2) / FPS + MAX_LABEL_LOSS_S + 0.1


@dataclass(frozen=True)
class TrialSpec:
    """One trial of the schedule: what the participant was asked to do, and in which light."""

    trial_id: str
    participant: int
    index: int  # 1-based position in the participant's session
    circuit: Circuit
    speed_mps: float
    light: str


def schedule(participant: int, trials_per_circuit: int = 2, seed: int = 0) -> list[TrialSpec]:
    """4 circuits × 3 speeds × ``trials_per_circuit`` trials in a seeded per-person order."""
    rng = np.random.default_rng([seed, participant, 1_000_037])
    combos = [(c, v) for c in CIRCUITS for v in SPEEDS_MPS for _ in range(trials_per_circuit)]
    order = rng.permutation(len(combos))
    specs = []
    for k, i in enumerate(order):
        circuit, speed = combos[i]
        sunny = rng.random() < SUNLIGHT_FRACTION
        light = SUNLIGHT if sunny else LIGHTS[int(rng.integers(len(LIGHTS)))]
        specs.append(
            TrialSpec(f"P{participant:02d}_T{k + 1:02d}", participant, k + 1, circuit, speed, light)
        )
    return specs


def straight_s(speed: float) -> float:
    """Duration of a straight: 3 m plus the speed ramp, at least ``MIN_PHASE_S``."""
    return max(STRAIGHT_M / speed + RAMP_S / 2, MIN_PHASE_S)


def turn_s(radius: str, speed: float) -> float:
    """Duration of the 90° turn: the walker's angular-rate limit, slower for tight turns."""
    return max(TURN_MIN_S[radius] + TURN_SLOW_S * (1.0 / speed - 1.0), MIN_PHASE_S)


def turn_speed(radius: str, speed: float) -> float:
    """Pelvis speed along the quarter-circle arc of the turn."""
    return TURN_RADIUS_M[radius] * np.pi / 2 / turn_s(radius, speed)


@dataclass(frozen=True)
class Timeline:
    """True intention onsets (seconds from the first frame); ``stop_s`` is the nominal one."""

    walk_s: float
    turn_s: float
    walk_after_turn_s: float
    stop_s: float


def plan_timeline(circuit: Circuit, speed: float, rng: np.random.Generator) -> Timeline:
    walk = STAND_S + rng.uniform(0.0, 1.0)
    turn = walk + straight_s(speed)
    after = turn + turn_s(circuit.radius, speed)
    return Timeline(walk, turn, after, after + straight_s(speed))


@dataclass(frozen=True)
class LabelDelays:
    """Per transition (``TRANSITIONS`` order): JOY delay and VEL lag after the true onset."""

    joy_s: tuple[float, ...]
    vel_s: tuple[float, ...]


def sample_delays(rng: np.random.Generator) -> LabelDelays:
    joy_mean = rng.uniform(0.2, 0.3)
    vel_mean = rng.uniform(0.45, 0.7)
    joy = np.clip(joy_mean + rng.normal(0, JOY_DELAY_S[1], 4), JOY_DELAY_S[2], JOY_DELAY_S[3])
    vel = np.clip(vel_mean + rng.normal(0, VEL_LAG_S[1], 4), VEL_LAG_S[2], VEL_LAG_S[3])
    vel = np.maximum(vel, joy + VEL_AFTER_JOY_S)
    return LabelDelays(tuple(float(v) for v in joy), tuple(float(v) for v in vel))


def phase_classes(circuit: Circuit) -> tuple[int, ...]:
    """Class before the first transition, then after each one."""
    return (STOP, WALK, circuit.turn_class, WALK, STOP)


def label_timeline(
    onsets_s: dict[str, float], delays: tuple[float, ...], circuit: Circuit, n_frames: int
) -> np.ndarray:
    """Per-frame class indices that switch at each true onset plus its delay."""
    classes = phase_classes(circuit)
    labels = np.full(n_frames, classes[0], dtype=np.int64)
    for k, name in enumerate(TRANSITIONS):
        start = int(round((onsets_s[name] + delays[k]) * FPS))
        labels[max(start, 0) :] = classes[k + 1]
    return labels


def agreement_runs(joy: np.ndarray, vel: np.ndarray, step: int = 2) -> list[tuple[int, int]]:
    """(class, length) of each run of down-sampled frames where JOY and VEL agree, in order."""
    j, v = joy[::step], vel[::step]
    runs: list[tuple[int, int]] = []
    prev = -1
    for a, b in zip(j, v, strict=True):
        cls = int(a) if a == b else -1
        if cls >= 0 and cls == prev:
            runs[-1] = (cls, runs[-1][1] + 1)
        elif cls >= 0:
            runs.append((cls, 1))
        prev = cls
    return runs
