"""The 15 Hz tick every window is cut at, and the timing settings the config shares with the
data layer: how far a frame's timestamp may be from its tick, and how many missing ticks a
sequence may bridge.

:mod:`walkintent.data.sequences` applies them (see its doc); the config checks the same values
with the same functions as it merges them, and this module imports nothing heavy for that.
"""

from __future__ import annotations

from walkintent.errors import ConfigError

__all__ = ["BASE_TARGET_FPS", "DEFAULT_BRIDGE_TICKS", "check_bridge_ticks", "check_tolerance"]

#: The rate the models see (the camera rate must be a multiple of it).
BASE_TARGET_FPS = 15.0
#: Ticks of a gap that sequences and windows may bridge by default (``data.bridge_ticks``):
#: two missing 1/15 s ticks (133 ms) are filled with the nearest frames, a longer gap splits.
DEFAULT_BRIDGE_TICKS = 2


def check_tolerance(tolerance_s: float, target_fps: float) -> float:
    """``tolerance_s``, refused unless ``0 < tolerance_s < one tick`` (a frame is then within
    the tolerance of two ticks at most, and :func:`timestamp_selection` gives it to one)."""
    if not (0 < tolerance_s < 1.0 / target_fps):
        raise ConfigError(
            f"the 15 Hz selection tolerance must be positive and less than one tick "
            f"({1.0 / target_fps:g} s at {target_fps:g} Hz), got {tolerance_s!r}"
        )
    return float(tolerance_s)


def check_bridge_ticks(bridge_ticks: int) -> int:
    """``bridge_ticks``, refused unless a whole number >= 0."""
    if isinstance(bridge_ticks, bool) or not isinstance(bridge_ticks, int) or bridge_ticks < 0:
        raise ConfigError(
            f"the gaps bridged must be a whole number of ticks >= 0, got {bridge_ticks!r}"
        )
    return bridge_ticks
