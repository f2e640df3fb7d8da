"""The in-memory form of the recording format described in ``docs/data-format.md``.

These small frozen dataclasses are what the reader returns and the writer accepts, so the
synthetic generator and a lab's exporter produce exactly the same thing.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

FORMAT_VERSION = 1

#: The four intentions, in class-index order (0 = stop, 1 = walk, 2 = TR, 3 = TL, as the paper).
CLASSES: tuple[str, ...] = ("stop", "walk", "turn_right", "turn_left")
CLASS_INDEX: dict[str, int] = {name: i for i, name in enumerate(CLASSES)}
STOP, WALK, TURN_RIGHT, TURN_LEFT = range(4)

TURNS = ("right", "left")
RADII = ("wide", "tight")
FEET = ("left", "right")
CONTACT_EVENTS = ("heel_strike", "toe_off")
#: Transitions of a circuit, in the order they happen (keys of ``TrialMeta.true_onsets``).
TRANSITIONS = ("walk", "turn", "walk_after_turn", "stop")


@dataclass(frozen=True)
class Participant:
    id: int
    sex: str | None = None  # "M", "F" or None when not recorded
    age: float | None = None
    mass_kg: float | None = None
    height_cm: float | None = None


@dataclass(frozen=True)
class CameraInfo:
    fps: float
    width: int
    height: int
    fx: float
    fy: float
    cx: float
    cy: float
    depth_scale_mm: float = 1.0
    height_m: float | None = None  # camera height above the floor, when known
    pitch_deg: float | None = None  # downward pitch of the optical axis, when known


@dataclass(frozen=True)
class DatasetInfo:
    name: str
    camera: CameraInfo
    crop_roi: tuple[int, int, int, int]  # x, y, width, height in full-frame pixels
    participants: tuple[Participant, ...]
    synthetic: bool = False
    format_version: int = FORMAT_VERSION


@dataclass(frozen=True)
class Circuit:
    turn: str  # "right" | "left"
    radius: str  # "wide" | "tight"

    @property
    def turn_class(self) -> int:
        return TURN_RIGHT if self.turn == "right" else TURN_LEFT


@dataclass(frozen=True)
class FootContact:
    time_s: float  # seconds after the sync pulse
    foot: str  # "left" | "right"
    event: str  # "heel_strike" | "toe_off"


@dataclass(frozen=True)
class TrialMeta:
    trial_id: str
    participant: int
    circuit: Circuit
    speed_mps: float
    light: str
    n_frames: int
    sync_frame: int = 0
    true_onsets: dict[str, int] | None = None  # evaluation only (synthetic data)


@dataclass
class TrialData:
    """Everything one trial holds, as arrays: what ``write_trial`` takes."""

    meta: TrialMeta
    rgb: np.ndarray  # uint8 [T, H, W, 3], RGB order
    depth: np.ndarray  # uint16 [T, H, W], camera units (see CameraInfo.depth_scale_mm)
    joy: np.ndarray  # int [T] class indices
    vel: np.ndarray  # int [T] class indices
    contacts: list[FootContact] | None = None
    silhouette: np.ndarray | None = None  # bool [T, H, W]
    extra: dict[str, object] = field(default_factory=dict)
