"""The in-memory form of the recording format described in ``docs/data-format.md``.

These small frozen dataclasses are what the reader returns and the writer accepts, so the
synthetic generator and a lab's exporter produce exactly the same thing.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

#: Version 1.0 of the format, as ``dataset.json`` has always written it (the integer ``1``).
FORMAT_VERSION = 1
#: Version 1.1 (backwards compatible): optional per-frame timestamps, lens distortion and the
#: depth-to-colour registration statement.  Written only when one of those is used, so a
#: dataset without them is still written (and cache-keyed) exactly as version 1.0.
FORMAT_VERSION_1_1 = "1.1"
#: Every version this walkintent reads (1 and "1.0" are the same version).
READABLE_VERSIONS: tuple[int | str, ...] = (1, "1.0", FORMAT_VERSION_1_1)

#: Lens distortion models (ROS ``CameraInfo.distortion_model`` and RealSense names) and the
#: number of coefficients each takes, in the order ROS / OpenCV lists them.
DISTORTION_MODELS: dict[str, int] = {
    "plumb_bob": 5,  # k1, k2, t1, t2, k3 (OpenCV's k1, k2, p1, p2, k3)
    "brown_conrady": 5,  # RealSense's name for the same model
    "modified_brown_conrady": 5,
    "inverse_brown_conrady": 5,
    "rational_polynomial": 8,  # k1, k2, t1, t2, k3, k4, k5, k6
    "equidistant": 4,  # fisheye k1..k4 (ROS)
    "kannala_brandt4": 4,  # fisheye k1..k4 (RealSense)
}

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
class Distortion:
    """Lens distortion of the colour camera (format 1.1): ``model`` is a key of
    :data:`DISTORTION_MODELS` and ``coefficients`` holds exactly that many numbers.

    walkintent does not undistort frames (the models learn on the frames as recorded); it keeps
    the facts so that geometry built on the intrinsics (floor fitting, depth masks) can."""

    model: str
    coefficients: tuple[float, ...]


@dataclass(frozen=True)
class CameraInfo:
    """The dataset's camera; the last three fields are format 1.1 (defaults = version 1.0).

    ``depth_registered``: True when every depth pixel lies on the colour pixel of the same
    row and column (the depth stream is already aligned to colour, as version 1.0 assumes);
    False when it is not, in which case ``depth_to_colour`` may give the extrinsics.
    ``depth_to_colour``: the 4x4 rigid transform (row-major, translation in metres) taking a
    point in the depth camera's frame to the colour camera's, or None.
    """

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
    distortion: Distortion | None = None  # format 1.1
    depth_registered: bool = True  # format 1.1 (False needs format 1.1)
    depth_to_colour: tuple[tuple[float, ...], ...] | None = None  # format 1.1, 4x4

    def uses_v1_1(self) -> bool:
        """Whether writing this camera needs format 1.1."""
        return (
            self.distortion is not None
            or not self.depth_registered
            or self.depth_to_colour is not None
        )


@dataclass(frozen=True)
class DatasetInfo:
    name: str
    camera: CameraInfo
    crop_roi: tuple[int, int, int, int]  # x, y, width, height in full-frame pixels
    participants: tuple[Participant, ...]
    synthetic: bool = False
    #: ``1`` (version 1.0) or ``"1.1"``. The writer writes "1.1" when the camera or a trial
    #: uses a 1.1 feature, or when this says "1.1"; the reader gives what the file says
    #: (``1`` for "1.0" too, so a 1.0 dataset's cache keys never change).
    format_version: int | str = FORMAT_VERSION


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
    """Everything one trial holds, as arrays: what ``write_trial`` takes.

    ``T`` is ``meta.n_frames``, the number of colour frames; labels, silhouettes and
    ``rgb_timestamps`` are per colour frame.

    Format 1.1 (optional; either one makes the trial a 1.1 trial):

    * ``rgb_timestamps``: float64 ``[T]``, seconds since the trial's sync pulse (the clock of
      ``contacts.csv``; negative before it), finite and strictly increasing, one per colour
      frame.  With it, preparation picks the colour frame nearest each 1/15 s tick instead of
      every second frame, so dropped frames are handled.
    * ``depth_timestamps``: float64 ``[Td]``, the same clock, one per depth frame; ``depth``
      then holds ``Td`` frames (``Td`` may differ from ``T``: the depth stream drops its own
      frames).  Without it depth frame ``i`` belongs to colour frame ``i`` and ``Td == T``.
      Depth timestamps need colour timestamps.
    """

    meta: TrialMeta
    rgb: np.ndarray  # uint8 [T, H, W, 3], RGB order
    depth: np.ndarray  # uint16 [Td, H, W], camera units (see CameraInfo.depth_scale_mm)
    joy: np.ndarray  # int [T] class indices
    vel: np.ndarray  # int [T] class indices
    contacts: list[FootContact] | None = None
    silhouette: np.ndarray | None = None  # bool [T, H, W]
    extra: dict[str, object] = field(default_factory=dict)
    rgb_timestamps: np.ndarray | None = None  # float64 [T] s since sync (format 1.1)
    depth_timestamps: np.ndarray | None = None  # float64 [Td] s since sync (format 1.1)

    def uses_v1_1(self) -> bool:
        """Whether writing this trial needs format 1.1."""
        return self.rgb_timestamps is not None or self.depth_timestamps is not None
