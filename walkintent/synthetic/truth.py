"""The synthetic generator's per-camera-frame ground truth of a trial: ``truth/kinematics.npz``.

Generator truth, never a model input: the leg points, pelvis and walker motion the simulation
drew the frames from, and the true onsets.  ``walkintent synth`` writes it into every trial
folder; a dataset made before it existed gets it from its seed with
:func:`walkintent.synthetic.backfill.backfill_truth` (``walkintent data truth DIR --seed N``).
Real recordings have no such file and nothing reads it there: :func:`load_truth` returns None.
The generator writes this file and the kinematics read it, so it lives below both.

The file is not part of a trial's fingerprint (:meth:`TrialRecording.fingerprint` hashes the
metadata, labels and frame files only), so adding it changes no cache key.

Arrays (float64; camera frame = X right in the image, Y down, Z along the optical axis, metres;
legs in ``FEET`` order, left then right; time ``t = frame / fps`` from the trial's first frame):

==================  ============  =====================================================
``times_s``         [T]           each camera frame's time
``heel``/``toe``    [T, 2, 3]     heel and toe points of each foot, camera frame
``ankle``           [T, 2, 3]     ankle joint of each leg, camera frame
``knee``/``hip``    [T, 2, 3]     knee and hip joints of each leg, camera frame
``pelvis``          [T, 3]        pelvis centre (between the hips), camera frame
``foot_yaw``        [T, 2]        each foot's heel→toe heading minus the walker's heading (rad)
``pelvis_speed``    [T]           the pelvis's speed along its heading (m/s)
``pelvis_heading``  [T]           its heading in the world (rad, 0 = the start, + = left)
``walker_speed``    [T]           the walker's (camera's) forward speed (m/s)
``walker_yaw``      [T]           the walker's heading in the world (rad)
``walker_yaw_rate`` [T]           its rate (rad/s, + = turning left)
``onsets_s``        [4]           true onsets of ``TRANSITIONS`` (walk, turn, walk after
                                  turn, stop), on the ``times_s`` clock
``version``         []            :data:`TRUTH_VERSION`
==================  ============  =====================================================
"""

from __future__ import annotations

import io
import os
import zipfile
from dataclasses import dataclass, fields
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from walkintent import atomic
from walkintent.data.schema import TRANSITIONS, CameraInfo
from walkintent.errors import RecordingFormatError
from walkintent.synthetic.camera import Geometry
from walkintent.synthetic.motion import to_walker

if TYPE_CHECKING:
    from walkintent.synthetic.generator import Simulation

#: Where the truth lies inside a trial folder.
TRUTH_FILE = "truth/kinematics.npz"
TRUTH_VERSION = 1
_ZIP_EPOCH = (1980, 1, 1, 0, 0, 0)


@dataclass(frozen=True)
class TrialTruth:
    """One trial's ground truth per camera frame (module docstring: units and frames)."""

    times_s: np.ndarray
    heel: np.ndarray
    toe: np.ndarray
    ankle: np.ndarray
    knee: np.ndarray
    hip: np.ndarray
    pelvis: np.ndarray
    foot_yaw: np.ndarray
    pelvis_speed: np.ndarray
    pelvis_heading: np.ndarray
    walker_speed: np.ndarray
    walker_yaw: np.ndarray
    walker_yaw_rate: np.ndarray
    onsets_s: np.ndarray

    @property
    def n_frames(self) -> int:
        return len(self.times_s)

    @property
    def foot(self) -> np.ndarray:
        """[T, 2, 3]: each foot's centroid (mean of heel, toe and ankle), the point a depth
        camera sees best (the shoe's middle)."""
        return (self.heel + self.toe + self.ankle) / 3.0

    def onset(self, name: str) -> float:
        """True onset of transition ``name`` (one of ``TRANSITIONS``), seconds."""
        return float(self.onsets_s[TRANSITIONS.index(name)])

    def arrays(self) -> dict[str, np.ndarray]:
        return {f.name: getattr(self, f.name) for f in fields(self)}


_SHAPES: dict[str, tuple[int, ...]] = {
    "times_s": (),
    "heel": (2, 3),
    "toe": (2, 3),
    "ankle": (2, 3),
    "knee": (2, 3),
    "hip": (2, 3),
    "pelvis": (3,),
    "foot_yaw": (2,),
    "pelvis_speed": (),
    "pelvis_heading": (),
    "walker_speed": (),
    "walker_yaw": (),
    "walker_yaw_rate": (),
}


def truth_from_simulation(sim: Simulation, camera: CameraInfo) -> TrialTruth:
    """The truth of a simulated trial, in the camera frame of ``camera`` (pure)."""
    geometry = Geometry(camera)
    legs, walker, path = sim.legs, sim.walker, sim.path
    t = path.t

    def cam(points: np.ndarray) -> np.ndarray:
        return geometry.to_camera(to_walker(points, walker))

    hip = cam(legs.hip)
    heading = np.stack([np.cos(walker.yaw), np.sin(walker.yaw)], axis=-1)
    if len(t) > 1:
        walker_velocity = np.gradient(walker.xy, t, axis=0)
        yaw_rate = np.gradient(walker.yaw, t)
    else:
        walker_velocity, yaw_rate = np.zeros_like(walker.xy), np.zeros_like(walker.yaw)
    return TrialTruth(
        times_s=np.asarray(t, dtype=np.float64),
        heel=cam(legs.heel),
        toe=cam(legs.toe),
        ankle=cam(legs.ankle),
        knee=cam(legs.knee),
        hip=hip,
        pelvis=hip.mean(axis=1),
        foot_yaw=legs.foot_yaw - walker.yaw[:, None],
        pelvis_speed=np.asarray(path.speed, dtype=np.float64),
        pelvis_heading=np.asarray(path.yaw, dtype=np.float64),
        walker_speed=np.sum(walker_velocity * heading, axis=-1),
        walker_yaw=np.asarray(walker.yaw, dtype=np.float64),
        walker_yaw_rate=yaw_rate,
        onsets_s=np.array([sim.onsets_s[name] for name in TRANSITIONS], dtype=np.float64),
    )


def truth_bytes(truth: TrialTruth) -> bytes:
    """The ``.npz`` file of ``truth``, byte-reproducibly (fixed zip timestamps, sorted keys)."""
    buffer = io.BytesIO()
    arrays = {**truth.arrays(), "version": np.array(TRUTH_VERSION, dtype=np.int64)}
    with zipfile.ZipFile(buffer, "w", zipfile.ZIP_DEFLATED, compresslevel=6) as archive:
        for key in sorted(arrays):
            member = io.BytesIO()
            array = np.array(arrays[key], order="C")  # (ascontiguousarray makes 0-d 1-d)
            np.lib.format.write_array(member, array, allow_pickle=False)
            entry = zipfile.ZipInfo(f"{key}.npy", date_time=_ZIP_EPOCH)
            entry.compress_type = zipfile.ZIP_DEFLATED
            entry.external_attr = 0o644 << 16
            archive.writestr(entry, member.getvalue(), compresslevel=6)
    return buffer.getvalue()


def truth_path(trial_dir: Path | str) -> Path:
    return Path(trial_dir) / TRUTH_FILE


def write_truth(trial_dir: Path | str, truth: TrialTruth) -> Path:
    """Write ``truth`` into ``trial_dir`` atomically (temp name, then rename)."""
    path = truth_path(trial_dir)
    path.parent.mkdir(parents=True, exist_ok=True)
    os.chmod(path.parent, 0o755)
    atomic.write_bytes(path, truth_bytes(truth))
    return path


def load_truth(trial_dir: Path | str) -> TrialTruth | None:
    """The trial's ground truth, or None when the trial has none (real recordings).

    Raises RecordingFormatError naming the file when it is there but unreadable or malformed.
    """
    path = truth_path(trial_dir)
    if not path.is_file():
        return None
    try:
        with np.load(path, allow_pickle=False) as archive:
            data = {key: archive[key] for key in archive.files}
    except (OSError, ValueError, zipfile.BadZipFile, EOFError) as exc:
        raise RecordingFormatError(path, f"cannot be read as a NumPy archive ({exc})") from None
    version = data.get("version")
    if version is None or version.shape != () or int(version) != TRUTH_VERSION:
        raise RecordingFormatError(path, f"truth version {version} is not {TRUTH_VERSION}")
    missing = [f.name for f in fields(TrialTruth) if f.name not in data]
    if missing:
        raise RecordingFormatError(path, f"has no array(s) {', '.join(missing)}")
    n = len(data["times_s"])
    for key, tail in _SHAPES.items():
        if data[key].shape != (n, *tail):
            raise RecordingFormatError(
                path, f"array '{key}' has shape {data[key].shape}, expected {(n, *tail)}"
            )
    if data["onsets_s"].shape != (len(TRANSITIONS),):
        raise RecordingFormatError(path, f"array 'onsets_s' must hold {len(TRANSITIONS)} onsets")
    return TrialTruth(**{f.name: data[f.name].astype(np.float64) for f in fields(TrialTruth)})
