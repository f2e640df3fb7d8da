"""Synthetic participants: demographics like the paper's cohort, plus body, clothes and gait.

The paper's 15 volunteers were 9 men and 6 women, 25.27 ± 2.54 years, 65.15 ± 9.22 kg and
168.47 ± 7.42 cm.  The sampled cohort is standardised to exactly these means and deviations
(before clipping to plausible ranges), so any seed gives a cohort with the paper's statistics.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from walkintent.data.schema import Participant

AGE = (25.27, 2.54, 19.0, 40.0)  # mean, std, min, max
MASS_KG = (65.15, 9.22, 42.0, 110.0)
HEIGHT_CM = (168.47, 7.42, 148.0, 198.0)
MALE_FRACTION = 9 / 15
#: Mean height offset of each sex from the cohort mean (9 × 3.5 = 6 × 5.25 keeps the mean).
SEX_HEIGHT_OFFSET_CM = {"M": 3.5, "F": -5.25}

TROUSER_COLOURS = (
    (40, 52, 90),  # denim blue
    (30, 30, 34),  # black
    (95, 90, 80),  # grey
    (120, 100, 70),  # khaki
    (70, 40, 40),  # burgundy
    (40, 70, 50),  # green
    (150, 150, 160),  # light grey
    (25, 35, 60),  # navy
)
SHOE_COLOURS = ((230, 230, 230), (20, 20, 20), (150, 40, 35), (60, 90, 160), (120, 85, 55))
TROUSER_PATTERNS = ("plain", "stripes", "checks")


@dataclass(frozen=True)
class Appearance:
    trouser_rgb: tuple[int, int, int]
    trouser_pattern: str  # "plain" | "stripes" | "checks"
    shoe_rgb: tuple[int, int, int]
    loose: bool  # wide trousers whose hems sway behind the ankles


@dataclass(frozen=True)
class Body:
    """Segment lengths from height (Winter's anthropometric fractions)."""

    thigh_m: float
    shank_m: float
    ankle_m: float  # ankle height above the sole
    foot_m: float
    hip_half_width_m: float
    leg_radius_m: float  # half the shank width at the calf

    @property
    def leg_m(self) -> float:
        return self.thigh_m + self.shank_m + self.ankle_m


@dataclass(frozen=True)
class GaitStyle:
    """Personal gait parameters around the speed-driven model of ``gait.py``."""

    cadence_factor: float
    step_width_m: float  # lateral distance between the feet
    toe_out_rad: float
    clearance_m: float
    pelvis_drop_m: float
    sway_m: float  # lateral pelvis sway while walking
    stand_sway_m: float  # postural sway while standing
    first_foot: int  # 0 = left, 1 = right: the foot that takes the first step


@dataclass(frozen=True)
class SimParticipant:
    info: Participant
    body: Body
    appearance: Appearance
    gait: GaitStyle


def _standardised(rng: np.random.Generator, n: int, mean: float, std: float) -> np.ndarray:
    """``n`` normal samples rescaled to exactly ``mean`` and ``std`` (for n ≥ 3)."""
    x = rng.standard_normal(n)
    if n >= 3:
        x = (x - x.mean()) / x.std()
    return mean + std * x


def _body(height_m: float, rng: np.random.Generator) -> Body:
    scale = rng.normal(1.0, 0.02)
    return Body(
        thigh_m=0.245 * height_m * scale,
        shank_m=0.246 * height_m * scale,
        ankle_m=0.039 * height_m,
        foot_m=0.152 * height_m,
        hip_half_width_m=0.095 * height_m / 1.7,
        leg_radius_m=rng.uniform(0.045, 0.055) * height_m / 1.7,
    )


def _appearance(rng: np.random.Generator) -> Appearance:
    base = np.array(TROUSER_COLOURS[rng.integers(len(TROUSER_COLOURS))], dtype=float)
    tint = np.clip(base * rng.uniform(0.85, 1.15, 3), 0, 255)
    return Appearance(
        trouser_rgb=tuple(int(v) for v in tint),  # type: ignore[arg-type]
        trouser_pattern=TROUSER_PATTERNS[rng.choice(3, p=(0.6, 0.2, 0.2))],
        shoe_rgb=SHOE_COLOURS[rng.integers(len(SHOE_COLOURS))],
        loose=bool(rng.random() < 0.3),
    )


def _gait(body: Body, rng: np.random.Generator) -> GaitStyle:
    return GaitStyle(
        cadence_factor=rng.normal(1.0, 0.05),
        step_width_m=2 * body.hip_half_width_m + rng.uniform(-0.05, 0.0),
        toe_out_rad=np.deg2rad(rng.uniform(3.0, 12.0)),
        clearance_m=rng.uniform(0.04, 0.07),
        pelvis_drop_m=rng.uniform(0.015, 0.03),
        sway_m=rng.uniform(0.01, 0.025),
        stand_sway_m=rng.uniform(0.004, 0.012),
        first_foot=int(rng.integers(2)),
    )


def sample_participants(n: int = 15, seed: int = 0) -> list[SimParticipant]:
    """``n`` participants with ids 1..n, the paper's sex ratio and demographic statistics."""
    if n < 1:
        raise ValueError("need at least one participant")
    rng = np.random.default_rng([seed, 1_000_003])
    n_male = int(round(n * MALE_FRACTION))
    sexes = np.array(["M"] * n_male + ["F"] * (n - n_male))
    rng.shuffle(sexes)
    offsets = np.array([SEX_HEIGHT_OFFSET_CM[s] for s in sexes])
    height = _standardised(rng, n, 0.0, 1.0)
    resid_std = np.sqrt(max(HEIGHT_CM[1] ** 2 - offsets.var(), 1.0))
    height = HEIGHT_CM[0] + (offsets - offsets.mean()) + resid_std * height
    if n >= 3:  # exact cohort statistics, sex offsets included
        height = HEIGHT_CM[0] + HEIGHT_CM[1] * (height - height.mean()) / height.std()
    # Heavier with height (r ≈ 0.6), standardised like the others.
    z_h = (height - height.mean()) / max(height.std(), 1e-9) if n >= 3 else np.zeros(n)
    mass = 0.6 * z_h + 0.8 * rng.standard_normal(n)
    if n >= 3:
        mass = (mass - mass.mean()) / mass.std()
    mass = MASS_KG[0] + MASS_KG[1] * mass
    age = _standardised(rng, n, AGE[0], AGE[1])
    people = []
    for i in range(n):
        h_cm = float(np.clip(height[i], HEIGHT_CM[2], HEIGHT_CM[3]))
        info = Participant(
            id=i + 1,
            sex=str(sexes[i]),
            age=float(np.clip(round(age[i]), AGE[2], AGE[3])),
            mass_kg=round(float(np.clip(mass[i], MASS_KG[2], MASS_KG[3])), 1),
            height_cm=round(h_cm, 1),
        )
        own = np.random.default_rng([seed, i + 1, 1_000_033])
        body = _body(h_cm / 100.0, own)
        people.append(SimParticipant(info, body, _appearance(own), _gait(body, own)))
    return people
