"""JOY and VEL labels from the joystick and the walker's velocity, as the map describes them.

JOY: a button mapped to a class wins (in class order stop, walk, turn right, turn left); then
the turn axis, once beyond its threshold, gives a turn (positive = left, as a ROS joystick's axis
0 and REP 103's yaw); then the forward axis beyond its threshold gives walk; else stop. Axis
values inside the dead zone count as 0, and the thresholds apply to the value rescaled from the
dead zone's edge to 1, so a worn stick that rests at 0.08 never walks.

VEL: an angular speed beyond its threshold is a turn (positive z = left, REP 103), else a
forward speed beyond its threshold is walk, else stop.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from walkintent.data.schema import CLASS_INDEX, CLASSES, STOP, TURN_LEFT, TURN_RIGHT, WALK
from walkintent.importers.mapping import JoyMap, VelMap


def _axis(axes: Sequence[float], index: int, dead_zone: float, invert: bool) -> float:
    if index >= len(axes):
        raise ValueError(f"the joystick has {len(axes)} axes, the map asks for axis {index}")
    value = float(axes[index]) * (-1.0 if invert else 1.0)
    if abs(value) <= dead_zone:
        return 0.0
    return float(np.sign(value)) * (abs(value) - dead_zone) / (1.0 - dead_zone)


def joy_class(axes: Sequence[float], buttons: Sequence[int], joy: JoyMap) -> int:
    """The JOY class of one joystick message."""
    for name in CLASSES:
        index = joy.buttons.get(name)
        if index is None:
            continue
        if index >= len(buttons):
            raise ValueError(
                f"the joystick has {len(buttons)} buttons, the map asks for button {index}"
            )
        if buttons[index]:
            return CLASS_INDEX[name]
    turn = _axis(axes, joy.turn_axis, joy.dead_zone, joy.invert_turn)
    if turn >= joy.turn_threshold:
        return TURN_LEFT
    if turn <= -joy.turn_threshold:
        return TURN_RIGHT
    forward = _axis(axes, joy.forward_axis, joy.dead_zone, joy.invert_forward)
    return WALK if forward >= joy.walk_threshold else STOP


def vel_class(linear_x: float, angular_z: float, vel: VelMap) -> int:
    """The VEL class of one velocity sample."""
    if angular_z >= vel.angular_threshold:
        return TURN_LEFT
    if angular_z <= -vel.angular_threshold:
        return TURN_RIGHT
    return WALK if linear_x >= vel.linear_threshold else STOP


def counts(classes: np.ndarray) -> dict[str, int]:
    """Frames per class name."""
    found = np.bincount(np.asarray(classes, dtype=np.int64), minlength=len(CLASSES))
    return {name: int(n) for name, n in zip(CLASSES, found, strict=True)}
