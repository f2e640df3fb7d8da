"""One per-tick leg-kinematics layout, from the generator's truth or from depth.

:data:`LEG_FEATURES` names what a real walker can measure of the legs from its depth camera,
per 15 Hz tick (the model rate), for each leg in ``FEET`` order (left, right):

* ``{leg}_foot_x/_y/_z``: the foot's centroid (the shoe's middle; in the truth the mean of
  heel, toe and ankle), camera frame, metres (X right in the image, Y down, Z along the axis);
* ``{leg}_foot_yaw``: the foot's heel→toe heading on the floor relative to the walker's forward
  axis, radians (+ = toward the walker's left);
* ``{leg}_shank_x/_y/_z``: the shank's centre line at :data:`SHANK_HEIGHT_M` above the floor,
  camera frame, metres;
* ``{leg}_shank_pitch``: the lower leg's lean from vertical in the walker's sagittal plane: of
  the line from the foot point up to the shank point, radians (+ = the shank point ahead of the
  foot, toward the walker).  Both sources form it from their own two points (a depth camera
  sees the trouser's surface, not the knee joint);

then ``feet_dx`` / ``feet_dy`` (left foot minus right foot in the walker frame: x ahead, y left)
and ``feet_distance`` (3-D, metres); and each of those as a rate, ``d_<name>`` (per second, the
backward difference from the previous tick: causal, so the same online).

The walker frame comes from the floor plane (:class:`FloorFrame`): known from the camera's
``height_m`` / ``pitch_deg`` (docs/data-format.md), else fitted to the depth frames.

:data:`ODOMETRY_FEATURES` (the walker's speed and yaw rate) are off by default: they are the
paper's confound (the walker moves after the user does).  :data:`TRUTH_EXTRA_FEATURES` exist only
in the truth (synthetic data): the pelvis, for a reference (ceiling) decoder.

A :class:`KinematicStream` holds one trial at the model rate, row ``i`` = kept frame ``i`` of the
preparation's frame selection (:meth:`walkintent.data.cache.PrepParams.frames`), so row ``i`` is
frame ``i`` of the frame cache's whole-trial entry (:meth:`FrameCache.trial_frames`) and of the
replay's windows; ``ticks`` jumps over a gap (format 1.1) exactly as the entry's ticks do, and no
rate spans a gap (:func:`frame_selection`, :func:`flag_unfilled`).  Two sources give the same
leg features (:mod:`walkintent.kinematics.streams`): the synthetic ``truth/kinematics.npz`` and
the depth frames (:mod:`walkintent.kinematics.depth`); this module is the layout and the core
they share.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from walkintent.data.cache import PrepParams
from walkintent.data.schema import FEET, CameraInfo
from walkintent.masks.depth import Plane, known_floor

if TYPE_CHECKING:
    from walkintent.data.format import TrialRecording
    from walkintent.data.sequences import FrameSelection

#: Height above the floor of the shank point (metres): low enough that the walker's camera
#: (0.45 m up, pitched down) sees it at every phase of the gait, high enough to be off the shoe.
SHANK_HEIGHT_M = 0.25

_PER_LEG = (
    "foot_x",
    "foot_y",
    "foot_z",
    "foot_yaw",
    "shank_x",
    "shank_y",
    "shank_z",
    "shank_pitch",
)
#: The pose part of the layout (no rates).
POSE_FEATURES: tuple[str, ...] = tuple(f"{leg}_{name}" for leg in FEET for name in _PER_LEG) + (
    "feet_dx",
    "feet_dy",
    "feet_distance",
)
#: What a walker can measure of the legs from depth: the pose and its rates.
LEG_FEATURES: tuple[str, ...] = POSE_FEATURES + tuple(f"d_{name}" for name in POSE_FEATURES)
#: The walker's own motion (wheel odometry on a real walker); off by default: the confound.
ODOMETRY_FEATURES: tuple[str, ...] = ("walker_speed", "walker_yaw_rate")
#: Synthetic truth only: the pelvis in the walker frame, its speed, its heading relative to the
#: walker's, and that heading's rate.
TRUTH_EXTRA_FEATURES: tuple[str, ...] = (
    "pelvis_x",
    "pelvis_y",
    "pelvis_speed",
    "pelvis_heading",
    "d_pelvis_heading",
)
N_POSE = len(POSE_FEATURES)
_LEG_SLOTS = {leg: slice(k * len(_PER_LEG), (k + 1) * len(_PER_LEG)) for k, leg in enumerate(FEET)}


@dataclass(frozen=True)
class FloorFrame:
    """The walker frame in camera coordinates: origin on the floor under the camera, x ahead
    (away from the user), y left, z up."""

    origin: np.ndarray  # [3]
    axes: np.ndarray  # [3, 3] rows: x, y, z of the walker frame in camera coordinates

    @classmethod
    def from_plane(cls, plane: Plane) -> FloorFrame:
        """From a floor plane (``height(P) = n · P + d``, ``n`` up): the camera's X axis is the
        walker's left (projected onto the floor), so forward is left × up."""
        up = np.asarray(plane.normal, dtype=np.float64)
        up = up / np.linalg.norm(up)
        x_cam = np.array([1.0, 0.0, 0.0])
        left = x_cam - (x_cam @ up) * up
        left /= np.linalg.norm(left)
        forward = np.cross(left, up)
        return cls(origin=-plane.offset * up, axes=np.stack([forward, left, up]))

    @classmethod
    def from_camera(cls, camera: CameraInfo) -> FloorFrame | None:
        """From ``camera.height_m`` / ``pitch_deg``, or None when either is missing."""
        plane = known_floor(camera)
        return None if plane is None else cls.from_plane(plane)

    def to_walker(self, points: np.ndarray) -> np.ndarray:
        """Camera-frame points [..., 3] to the walker frame [..., 3]."""
        return (np.asarray(points) - self.origin) @ self.axes.T


@dataclass(frozen=True)
class KinematicStream:
    """One trial's features at the model rate (module docstring: the row alignment).

    ``valid[i, j]`` is False where feature ``j`` could not be measured at row ``i`` (no depth,
    a failed or rejected mask, an occluded foot, the first tick or a gap for a rate); the value
    there is NaN, never a guess.
    """

    names: tuple[str, ...]
    times_s: np.ndarray  # float64 [T] seconds from the trial's first colour frame
    values: np.ndarray  # float32 [T, F]
    valid: np.ndarray  # bool [T, F]
    ticks: np.ndarray  # int64 [T] 15 Hz tick of each row (jumps over a gap)
    camera_frames: np.ndarray  # int64 [T] colour frame of each row
    target_fps: float = 15.0

    def __len__(self) -> int:
        return len(self.times_s)

    def column(self, name: str) -> np.ndarray:
        return self.values[:, self.names.index(name)]

    def select(self, names: tuple[str, ...] | list[str]) -> KinematicStream:
        """The same rows with only ``names``, in that order."""
        idx = [self.names.index(n) for n in names]
        return KinematicStream(
            tuple(names),
            self.times_s,
            self.values[:, idx],
            self.valid[:, idx],
            self.ticks,
            self.camera_frames,
            self.target_fps,
        )


# --------------------------------------------------------------------------- the shared core


def pose_vector(
    foot: np.ndarray,
    foot_yaw: np.ndarray,
    shank: np.ndarray,
    shank_pitch: np.ndarray,
    foot_ok: np.ndarray,
    shank_ok: np.ndarray,
    floor: FloorFrame,
) -> tuple[np.ndarray, np.ndarray]:
    """The :data:`POSE_FEATURES` of one or many ticks, and their validity.

    ``foot`` / ``shank`` [..., 2, 3] camera frame, ``foot_yaw`` / ``shank_pitch`` [..., 2],
    ``foot_ok`` / ``shank_ok`` bool [..., 2] per leg; invalid parts come out NaN.
    """
    foot = np.asarray(foot, dtype=np.float64)
    lead = foot.shape[:-2]
    values = np.full((*lead, N_POSE), np.nan)
    valid = np.zeros((*lead, N_POSE), dtype=bool)
    for k, leg in enumerate(FEET):
        part = np.concatenate(
            [foot[..., k, :], foot_yaw[..., k, None], shank[..., k, :], shank_pitch[..., k, None]],
            axis=-1,
        )
        ok = np.concatenate(
            [np.repeat(foot_ok[..., k, None], 4, -1), np.repeat(shank_ok[..., k, None], 4, -1)],
            axis=-1,
        )
        values[..., _LEG_SLOTS[leg]] = np.where(ok, part, np.nan)
        valid[..., _LEG_SLOTS[leg]] = ok
    both = foot_ok[..., 0] & foot_ok[..., 1]
    w = floor.to_walker(foot)
    diff = w[..., 0, :] - w[..., 1, :]
    inter = np.concatenate([diff[..., :2], np.linalg.norm(diff, axis=-1, keepdims=True)], -1)
    values[..., -3:] = np.where(both[..., None], inter, np.nan)
    valid[..., -3:] = both[..., None]
    valid &= np.isfinite(values)  # a value that could not be formed is never valid
    return values, valid


def rates(
    values: np.ndarray, valid: np.ndarray, ticks: np.ndarray, target_fps: float
) -> tuple[np.ndarray, np.ndarray]:
    """Backward differences per second between consecutive ticks (rows [T, F]); invalid on the
    first row, after a gap (a tick jump) and wherever either end is invalid.  Angles are
    differenced on the circle."""
    d = np.full(values.shape, np.nan)
    ok = np.zeros(valid.shape, dtype=bool)
    if len(values) > 1:
        step = np.diff(np.asarray(ticks)) == 1
        delta = values[1:] - values[:-1]
        d[1:] = delta * target_fps
        ok[1:] = valid[1:] & valid[:-1] & step[:, None]
        d[~ok] = np.nan
    return d, ok


def wrap_angle(angle: np.ndarray) -> np.ndarray:
    """Angles to [-pi, pi): a heading difference or rate taken on the circle."""
    return (angle + np.pi) % (2 * np.pi) - np.pi


def _angle_columns(names: tuple[str, ...]) -> list[int]:
    return [i for i, n in enumerate(names) if n.endswith(("_yaw", "_pitch", "heading"))]


def with_rates(
    pose: np.ndarray, pose_ok: np.ndarray, ticks: np.ndarray, target_fps: float
) -> tuple[np.ndarray, np.ndarray]:
    """:data:`LEG_FEATURES` rows from :data:`POSE_FEATURES` rows."""
    d, ok = rates(pose, pose_ok, ticks, target_fps)
    angles = _angle_columns(POSE_FEATURES)
    d[:, angles] = wrap_angle(d[:, angles] / target_fps) * target_fps
    return np.concatenate([pose, d], axis=1), np.concatenate([pose_ok, ok], axis=1)


class RateState:
    """The streaming form of :func:`with_rates`: one tick at a time, the same numbers."""

    def __init__(self, target_fps: float = 15.0) -> None:
        self.target_fps = target_fps
        self._last: tuple[np.ndarray, np.ndarray, int] | None = None
        self._angles = _angle_columns(POSE_FEATURES)

    def step(
        self, pose: np.ndarray, pose_ok: np.ndarray, tick: int
    ) -> tuple[np.ndarray, np.ndarray]:
        """The full :data:`LEG_FEATURES` row of a tick from its pose row."""
        if self._last is None:
            d, ok = np.full(pose.shape, np.nan), np.zeros(pose.shape, dtype=bool)
        else:
            prev, prev_ok, prev_tick = self._last
            both = np.stack([prev, pose])
            d2, ok2 = rates(
                both, np.stack([prev_ok, pose_ok]), np.array([prev_tick, tick]), self.target_fps
            )
            d, ok = d2[1], ok2[1]
            d[self._angles] = wrap_angle(d[self._angles] / self.target_fps) * self.target_fps
        self._last = (pose, pose_ok, tick)
        return np.concatenate([pose, d]), np.concatenate([pose_ok, ok])


# --------------------------------------------------------------------------- the truth source


def _shank_point(ankle_w: np.ndarray, knee_w: np.ndarray) -> np.ndarray:
    """The point of the ankle→knee line at :data:`SHANK_HEIGHT_M` (walker frame)."""
    d = knee_w - ankle_w
    s = (SHANK_HEIGHT_M - ankle_w[..., 2]) / np.where(np.abs(d[..., 2]) > 1e-6, d[..., 2], 1e-6)
    return ankle_w + s[..., None] * d


def lean(foot_w: np.ndarray, shank_w: np.ndarray) -> np.ndarray:
    """``{leg}_shank_pitch``: the lean of foot point → shank point from vertical (walker x-z)."""
    d = shank_w - foot_w
    return np.arctan2(d[..., 0], d[..., 2])


def truth_pose(
    truth_arrays: dict[str, np.ndarray], floor: FloorFrame
) -> tuple[np.ndarray, np.ndarray]:
    """:data:`POSE_FEATURES` rows [T, 19] of truth arrays (heel, toe, ankle, knee [T, 2, 3])."""
    heel, toe, ankle, knee = (truth_arrays[k] for k in ("heel", "toe", "ankle", "knee"))
    foot = (heel + toe + ankle) / 3.0
    heel_w, toe_w = floor.to_walker(heel), floor.to_walker(toe)
    along = toe_w - heel_w
    foot_yaw = np.arctan2(along[..., 1], along[..., 0])
    shank_w = _shank_point(floor.to_walker(ankle), floor.to_walker(knee))
    pitch = lean(floor.to_walker(foot), shank_w)
    shank = shank_w @ floor.axes + floor.origin  # back to the camera frame
    ok = np.ones(foot.shape[:-1], dtype=bool)
    return pose_vector(foot, foot_yaw, shank, pitch, ok, ok, floor)


# --------------------------------------------------------------------------- the rows


def frame_selection(trial: TrialRecording, params: PrepParams | None = None) -> FrameSelection:
    """The preparation's frame selection of ``trial``: a stream's rows are its kept frames."""
    return (params or PrepParams()).frames(trial)


def flag_unfilled(
    values: np.ndarray, valid: np.ndarray, selection: Any, names: tuple[str, ...]
) -> tuple[np.ndarray, np.ndarray]:
    """Rows of ticks that a bridged gap filled with the nearest frame (format 1.1) are kept, so
    the rows stay the frame cache's, but flagged: nothing was measured at that tick.  The rate
    of the row after one is flagged too (its previous tick is not a measurement)."""
    filled = getattr(selection, "filled", None)
    if filled is None or not np.any(filled):
        return values, valid
    bad = np.asarray(filled, dtype=bool)
    rate = np.array([n.startswith("d_") for n in names])
    valid, values = valid.copy(), values.copy()
    valid[bad] = False
    after = np.zeros_like(bad)
    after[1:] = bad[:-1]
    valid[np.ix_(after, rate)] = False
    values[~valid] = np.nan
    return values, valid
