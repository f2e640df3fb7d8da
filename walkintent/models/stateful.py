"""Which networks decode with a state (approach 4), told apart from the one-window ones.

Its own room because it knows both stateful decoders: :mod:`walkintent.models.kinematic` builds
on :mod:`walkintent.models.temporal`'s heads, so neither of the two can ask about the other.
"""

from __future__ import annotations

from typing import Any

from walkintent.models.kinematic import KinematicDecoder
from walkintent.models.temporal import TemporalDecoder

__all__ = ["is_kinematic", "is_stateful"]


def is_stateful(net: Any) -> bool:
    """Whether ``net`` decodes with a state (approach 4: the window encoder's
    :class:`TemporalDecoder` or the kinematic decoder) rather than from one window."""
    return isinstance(net, TemporalDecoder | KinematicDecoder)


def is_kinematic(net: Any) -> bool:
    """Whether ``net`` decodes a kinematic stream (features per tick) instead of frames."""
    return isinstance(net, KinematicDecoder)
