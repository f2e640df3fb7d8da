"""The left/right mirror of a kinematic feature layout: a right turn becomes a left one.

Why: the decoder has to learn a turn's direction from a few windows at its onset (which foot
steps out, the feet's yaw, the lateral drift), and each participant's trials turn each way a
dozen times.  Mirroring a training clip about the walker's sagittal plane gives the same gait
turning the other way, so the decoder cannot tie a direction to one side's quirks of gait or
of measurement (``temporal.mirror``, docs/training.md).

The mirror, for the camera on the walker's axis looking ahead and pitched down only (what the
recording format's ``height_m`` / ``pitch_deg`` describe): the camera's X (right in the image)
changes sign, Y (down) and Z (along the axis) do not, so

* each ``left_*`` feature takes the value of its ``right_*`` twin and the other way round;
* camera-frame x coordinates (``*_foot_x``, ``*_shank_x``) and headings on the floor
  (``*_foot_yaw``: + toward the walker's left) change sign; the lean in the sagittal plane
  (``*_shank_pitch``), y and z keep theirs;
* ``feet_dx`` (left minus right, ahead) changes sign, ``feet_dy`` (left minus right, toward
  the left) and ``feet_distance`` keep theirs;
* the odometry's ``walker_yaw_rate`` and the truth's ``pelvis_y`` / ``pelvis_heading`` change
  sign; speeds and ``pelvis_x`` keep theirs;
* a rate ``d_<name>`` follows ``<name>``;
* the labels turn right and turn left swap.

A feature this module does not know is an error: a new feature must say how it mirrors.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from walkintent.data.schema import FEET, TURN_LEFT, TURN_RIGHT
from walkintent.errors import WalkIntentError

__all__ = ["mirror_labels", "mirror_layout"]

#: Per-leg feature suffixes whose value changes sign in the mirror (the rest keep theirs).
_PER_LEG_FLIPPED = frozenset({"foot_x", "shank_x", "foot_yaw"})
_PER_LEG_KEPT = frozenset({"foot_y", "foot_z", "shank_y", "shank_z", "shank_pitch"})
#: Features of both legs or of the walker: True where the mirror changes the sign.
_SHARED = {
    "feet_dx": True,
    "feet_dy": False,
    "feet_distance": False,
    "walker_speed": False,
    "walker_yaw_rate": True,
    "pelvis_x": False,
    "pelvis_y": True,
    "pelvis_speed": False,
    "pelvis_heading": True,
}
_TWIN = {FEET[0]: FEET[1], FEET[1]: FEET[0]}


def _mirror_of(name: str) -> tuple[str, float]:
    """The feature whose value becomes ``name``'s in the mirror, and the sign it takes."""
    base, rate = (name[2:], "d_") if name.startswith("d_") else (name, "")
    if base in _SHARED:
        return name, -1.0 if _SHARED[base] else 1.0
    leg, _, part = base.partition("_")
    if leg in _TWIN and (part in _PER_LEG_FLIPPED or part in _PER_LEG_KEPT):
        return f"{rate}{_TWIN[leg]}_{part}", -1.0 if part in _PER_LEG_FLIPPED else 1.0
    raise WalkIntentError(
        f"kinematic feature {name!r} has no left/right mirror (walkintent.kinematics.mirror): "
        "set temporal.mirror=0"
    )


def mirror_layout(names: Sequence[str]) -> tuple[np.ndarray, np.ndarray]:
    """``(source, sign)`` such that ``values[..., source] * sign`` is the mirror of feature rows
    ``values[..., :]`` laid out as ``names`` (NaN, "not measured", stays NaN)."""
    index = {name: i for i, name in enumerate(names)}
    source, sign = [], []
    for name in names:
        twin, factor = _mirror_of(name)
        if twin not in index:
            raise WalkIntentError(
                f"kinematic feature {name!r} mirrors to {twin!r}, which the layout lacks"
            )
        source.append(index[twin])
        sign.append(factor)
    return np.asarray(source, dtype=np.int64), np.asarray(sign, dtype=np.float32)


def mirror_labels(labels: np.ndarray) -> np.ndarray:
    """The class labels of the mirrored clip: turn right and turn left swapped (a copy)."""
    out = np.array(labels, copy=True)
    out[labels == TURN_RIGHT] = TURN_LEFT
    out[labels == TURN_LEFT] = TURN_RIGHT
    return out
