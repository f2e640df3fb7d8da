"""Leg kinematics from one depth frame and its leg mask: feet and shanks, left and right tracked.

Per frame (:meth:`LegGeometry.measure`, vectorised over the frame's pixels; the same call serves
a live walker one frame at a time and a whole trial frame by frame, :class:`LegKinematics`):

1. every mask pixel with a reading is back-projected, ``P = z · ((u + 0.5 - cx) / fx,
   (v + 0.5 - cy) / fy, 1)`` with ``z = depth × depth_scale_mm / 1000`` (docs/data-format.md;
   a depth of 0 is "no reading" and never used), and its height above the floor plane taken
   (:mod:`walkintent.masks.depth`: known from the camera, else fitted);
2. **foot pixels** are the mask pixels lower than ``foot_top_m`` and nearer than
   ``max_foot_distance_m`` along the floor; a 3×3 opening drops the one-pixel seams of floor
   readings along the mask's edges;
3. they are split into the **two feet** by two-means on their floor positions, started from the
   left and right tracks' predictions (else from the lateral order), and the clusters are given
   to left and right by the cheaper assignment: squared distance to each track plus a cost for
   putting the left foot to the right of the right foot (so tracking carries the feet through a
   crossing, while a track that went wrong falls back to the sides).  Clusters closer than
   ``min_separation_m`` are one visible foot: it goes to the nearer track, unless it is wider
   than one foot (two feet merged), in which case both are flagged; without a track it is
   flagged (which foot it is would be a guess);
4. each foot keeps the pixels within ``depth_spread_m`` of its median depth (one surface), and
   its 3-D point is that **median depth** on the **mean ray** of its pixels: robust statistics,
   never one pixel.  Its **yaw** comes from the shoe's outline (the foot pixels below
   ``shoe_top_m``): its image principal axis, mapped onto the floor plane raised by
   ``sole_height_m``; NaN (invalid) when the outline is too compact or the shoe is lifted;
5. each **shank** is the leg's pixels between the ``shank_band_m`` heights, given to a foot by
   the walker's lateral axis; its point is their median, its pitch the lean of the line from
   the foot point up to it.

A foot or shank with too few pixels, or whose surroundings in the mask have too few readings
(sun glare: the quality control's repair fills such holes into the mask), is flagged invalid
and its features NaN; so is every feature of a frame whose mask the quality control rejected.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import TYPE_CHECKING, Any

import cv2
import numpy as np

from walkintent.data.schema import CameraInfo
from walkintent.errors import ConfigError
from walkintent.kinematics.features import (
    LEG_FEATURES,
    N_POSE,
    SHANK_HEIGHT_M,
    FloorFrame,
    KinematicStream,
    RateState,
    flag_unfilled,
    frame_selection,
    lean,
    pose_vector,
)
from walkintent.masks.depth import (
    DepthMaskConfig,
    Plane,
    _ray_maps,
    floor_plane,
    keep_central_components,
)
from walkintent.masks.quality import QualityConfig, classify

if TYPE_CHECKING:
    from walkintent.data.cache import PrepParams
    from walkintent.data.format import TrialRecording

GEOMETRY_VERSION = 1
_OPEN = np.ones((3, 3), np.uint8)


@dataclass(frozen=True)
class GeometryConfig:
    """Thresholds of the leg geometry (metres unless named otherwise)."""

    #: Mask pixels lower than this are foot pixels: the shoe (about 9 cm high at the ankle) and
    #: the trouser hem around the ankle.  Chosen on train participants of the synthetic default
    #: (10 trials of participants 1-7): 0.11 / 0.12 / 0.13 m gave a median foot error of
    #: 1.9 / 1.55 / 1.6 cm, p90 3.5 / 3.0 / 5.3 cm; 0.10 gave 3.1 cm (4 trials).
    foot_top_m: float = 0.12
    #: Points this far *below* the floor plane are still foot (a toe's reading can land there).
    foot_bottom_m: float = -0.30
    #: Foot pixels below this height are the shoe (no trouser): its outline gives the yaw.
    shoe_top_m: float = 0.05
    #: ... when they are at least this share of the foot's pixels (else the shoe is lifted).
    min_shoe_fraction: float = 0.5
    #: Height of the plane the shoe's outline is mapped onto (about its middle).
    sole_height_m: float = 0.03
    #: The shoe's outline must be this many times longer than wide to give a yaw.
    min_elongation: float = 1.6
    #: The shank's band of heights (its point and its pitch).
    shank_band_m: tuple[float, float] = (SHANK_HEIGHT_M - 0.07, SHANK_HEIGHT_M + 0.07)
    #: A foot or shank region smaller than this fraction of the frame is a speck (at least 4 px).
    min_region_fraction: float = 0.0008
    #: A region where fewer of the pixels have a reading is flagged (sun glare, edges).
    min_reading_fraction: float = 0.5
    #: Foot pixels are at most this far from the camera along the floor (the room is farther).
    max_foot_distance_m: float = 1.3
    #: A foot's pixels lie within this distance of its median depth.
    depth_spread_m: float = 0.10
    #: Two-means iterations that split the foot pixels into the two feet.
    kmeans_iterations: int = 6
    #: Two foot clusters closer than this (floor positions) are one visible foot.
    min_separation_m: float = 0.08
    #: One foot region wider than this across the walker (10th-90th percentile) is two feet
    #: that cannot be told apart: both are flagged.
    one_foot_width_m: float = 0.10
    #: Shank pixels farther than this across the walker from their foot are not its shank.
    shank_reach_m: float = 0.12
    #: A track's prediction moves with its last velocity for at most this long.
    predict_horizon_s: float = 0.2
    #: What putting the left foot to the right of the right foot costs, as a distance.
    crossing_cost_m: float = 0.3
    #: Tracks older than this are forgotten (then the lateral order decides left and right).
    track_max_age_s: float = 1.0

    def key(self) -> dict[str, Any]:
        return {"version": GEOMETRY_VERSION, **asdict(self)}


@dataclass
class _Track:
    position: np.ndarray  # walker-frame foot point [3]
    velocity: np.ndarray  # [3] per second
    time_s: float


class LegGeometry:
    """Per-frame leg geometry of one camera (state: the left/right tracks)."""

    def __init__(
        self, camera: CameraInfo, plane: Plane, config: GeometryConfig = GeometryConfig()
    ) -> None:
        self.camera, self.plane, self.config = camera, plane, config
        self.floor = FloorFrame.from_plane(plane)
        u = (np.arange(camera.width, dtype=np.float64) + 0.5 - camera.cx) / camera.fx
        v = (np.arange(camera.height, dtype=np.float64) + 0.5 - camera.cy) / camera.fy
        uu, vv = np.meshgrid(u, v)
        self.rays = np.stack([uu, vv, np.ones_like(uu)], axis=-1)  # [H, W, 3]
        self.height_per_z = (self.rays @ plane.normal).astype(np.float32)  # n · r
        #: squared distance along the floor per squared z: |r|² − (n · r)²
        self.horizontal2_per_z2 = (
            np.sum(self.rays**2, axis=-1) - self.height_per_z.astype(np.float64) ** 2
        ).astype(np.float32)
        self.scale = np.float32(camera.depth_scale_mm / 1000.0)
        self.min_px = max(4, int(round(config.min_region_fraction * camera.width * camera.height)))
        self.tracks: list[_Track | None] = [None, None]

    def reset(self) -> None:
        self.tracks = [None, None]

    # -- one frame ------------------------------------------------------------------------------

    def measure(
        self, depth: np.ndarray, mask: np.ndarray, time_s: float, usable: bool = True
    ) -> tuple[np.ndarray, np.ndarray]:
        """:data:`~walkintent.kinematics.features.POSE_FEATURES` of one frame and their
        validity; ``usable=False`` (a rejected mask) flags everything and keeps the tracks."""
        if not usable or not mask.any():
            return np.full(N_POSE, np.nan), np.zeros(N_POSE, dtype=bool)
        cfg = self.config
        z = depth.astype(np.float32) * self.scale
        height = z * self.height_per_z + np.float32(self.plane.offset)
        reading = depth > 0
        near = z * z * self.horizontal2_per_z2 <= np.float32(cfg.max_foot_distance_m**2)
        low = mask & reading & near & (height < cfg.foot_top_m) & (height > cfg.foot_bottom_m)
        # An opening drops the one-pixel seams of floor readings the mask's edges carry.
        low = cv2.morphologyEx(low.view(np.uint8), cv2.MORPH_OPEN, _OPEN).view(bool)
        feet = [None if r is None else self._consistent(r, z) for r in self._feet(low, z, time_s)]
        foot = np.full((2, 3), np.nan)
        foot_yaw = np.full(2, np.nan)
        foot_ok = np.zeros(2, dtype=bool)
        for k, region in enumerate(feet):
            if region is None or not self._enough_readings(region, mask, reading):
                continue
            foot[k], foot_yaw[k] = self._foot_point(region, z, height)
            foot_ok[k] = True
        self._update_tracks(foot, foot_ok, time_s)
        shank, pitch, shank_ok = self._shanks(mask & reading, height, z, foot, foot_ok)
        return pose_vector(foot, foot_yaw, shank, pitch, foot_ok, shank_ok, self.floor)

    def _points(self, rows: np.ndarray, cols: np.ndarray, z: np.ndarray) -> np.ndarray:
        return self.rays[rows, cols] * z[:, None]

    def _predicted(self, time_s: float) -> list[np.ndarray | None]:
        out: list[np.ndarray | None] = []
        for track in self.tracks:
            if track is None or not 0 <= time_s - track.time_s <= self.config.track_max_age_s:
                out.append(None)
            else:
                ahead = min(time_s - track.time_s, self.config.predict_horizon_s)
                out.append(track.position + track.velocity * ahead)
        return out

    def _feet(
        self, low: np.ndarray, z: np.ndarray, time_s: float
    ) -> list[tuple[np.ndarray, np.ndarray] | None]:
        """The foot pixels ``(rows, cols)`` of each leg in ``FEET`` order (None = missing).

        Two-means on the pixels' floor positions (walker x, y), started from the tracks'
        predictions, else from the lateral order (the left foot is on the walker's left).
        Two clusters closer than ``min_separation_m`` are one visible foot: it goes to the
        nearer track (flagged missing without one: which foot it is would be a guess).
        """
        cfg = self.config
        rows, cols = np.nonzero(low)
        if len(rows) < self.min_px:
            return [None, None]
        w = self.floor.to_walker(self._points(rows, cols, z[rows, cols]))[:, :2]
        predicted = self._predicted(time_s)
        if predicted[0] is not None and predicted[1] is not None:
            centres = np.stack([predicted[0][:2], predicted[1][:2]])
        else:
            lo, hi = np.percentile(w[:, 1], [10, 90])
            middle = np.median(w[:, 0])
            centres = np.array([[middle, hi], [middle, lo]])
            if predicted[0] is not None or predicted[1] is not None:
                k = 0 if predicted[0] is not None else 1
                centres[k] = predicted[k][:2]
        # The nearer centre of each pixel: |w - c0|² <= |w - c1|²  <=>  w · (c1 - c0) <= ...
        first = _nearer_first(w, centres)
        for _ in range(cfg.kmeans_iterations):
            count = int(first.sum())
            if count in (0, len(w)):
                break
            centres = np.stack([w[first].mean(axis=0), w[~first].mean(axis=0)])
            again = _nearer_first(w, centres)
            if np.array_equal(again, first):
                break
            first = again
        parts = [first, ~first]
        sizes = [int(p.sum()) for p in parts]
        apart = np.linalg.norm(centres[0] - centres[1]) >= cfg.min_separation_m
        if apart and min(sizes) >= self.min_px:
            if self._swap(centres, predicted):
                parts = parts[::-1]
            return [(rows[p], cols[p]) for p in parts]
        # One visible foot (the other hidden or lifted out of view), or both feet merged into
        # one region: wider across the walker than one shoe, it cannot be told apart.
        lo, hi = np.percentile(w[:, 1], [10, 90])
        if (predicted[0] is None and predicted[1] is None) or hi - lo > cfg.one_foot_width_m:
            return [None, None]
        centre = np.median(w, axis=0)
        d = [np.inf if q is None else float(np.linalg.norm(centre - q[:2])) for q in predicted]
        one = (rows, cols)
        return [one, None] if int(np.argmin(d)) == 0 else [None, one]

    def _consistent(
        self, region: tuple[np.ndarray, np.ndarray], z: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray] | None:
        """The region's pixels within ``depth_spread_m`` of its median depth (a shoe is one
        surface; floor or the other leg behind it are not), or None when too few remain."""
        rows, cols = region
        zz = z[rows, cols]
        keep = np.abs(zz - np.median(zz)) <= self.config.depth_spread_m
        if keep.sum() < self.min_px:
            return None
        return rows[keep], cols[keep]

    def _swap(self, centres: np.ndarray, predicted: list[np.ndarray | None]) -> bool:
        """Whether the clusters ``centres`` (first: started from the left track) are the other
        way round: the assignment that costs less, where the cost is the squared distance to
        each track's prediction plus ``crossing_cost_m``² for putting the left foot to the right
        of the right foot (feet rarely cross: without strong track evidence, the sides win)."""
        prior = self.config.crossing_cost_m**2

        def cost(left: np.ndarray, right: np.ndarray) -> float:
            total = prior if left[1] < right[1] else 0.0
            for c, q in ((left, predicted[0]), (right, predicted[1])):
                if q is not None:
                    total += float(np.sum((c - q[:2]) ** 2))
            return total

        return cost(centres[1], centres[0]) < cost(centres[0], centres[1])

    def _enough_readings(
        self, region: tuple[np.ndarray, np.ndarray], mask: np.ndarray, reading: np.ndarray
    ) -> bool:
        """Whether enough of the mask around the foot (its bounding box) has a reading: the
        quality control's repair fills holes the sensor left (sun glare) into the mask."""
        rows, cols = region
        box = (slice(rows.min(), rows.max() + 1), slice(cols.min(), cols.max() + 1))
        on = mask[box]
        return bool((on & reading[box]).sum() >= self.config.min_reading_fraction * on.sum())

    def _foot_point(
        self, region: tuple[np.ndarray, np.ndarray], z: np.ndarray, height: np.ndarray
    ) -> tuple[np.ndarray, float]:
        rows, cols = region
        depth_z = float(np.median(z[rows, cols]))
        ray = self.rays[rows, cols].mean(axis=0)
        point = ray * depth_z
        yaw = self._foot_yaw(rows, cols, height)
        return point, yaw

    def _foot_yaw(self, rows: np.ndarray, cols: np.ndarray, height: np.ndarray) -> float:
        """The shoe's heading on the floor, from its image: the depth of a shoe is too flat to
        show its direction in 3-D, but its outline is long along the foot.  The principal axis
        of the shoe's pixels (the foot pixels below ``shoe_top_m``: no trouser) is mapped onto
        the floor plane raised by ``sole_height_m`` through the two image points one standard
        deviation either side of the centroid; NaN when the shoe is too small to tell."""
        shoe = height[rows, cols] < self.config.shoe_top_m
        # A lifted shoe (swing) shows too little of itself below that height to tell.
        if shoe.sum() < max(self.min_px, self.config.min_shoe_fraction * len(rows)):
            return float("nan")
        u = cols[shoe].astype(np.float64) + 0.5
        v = rows[shoe].astype(np.float64) + 0.5
        centre = np.array([u.mean(), v.mean()])
        du, dv = u - centre[0], v - centre[1]
        # The 2x2 covariance's eigen-decomposition in closed form (np.cov + eigh cost more than
        # the rest of the yaw): eigenvalues mean ± radius, major axis at half the angle.
        n1 = max(len(u) - 1, 1)
        suu, svv, suv = du @ du / n1, dv @ dv / n1, du @ dv / n1
        mean, radius = 0.5 * (suu + svv), float(np.hypot(0.5 * (suu - svv), suv))
        major, minor = mean + radius, mean - radius
        if major < self.config.min_elongation**2 * max(minor, 1e-9):
            return float("nan")  # a compact outline has no direction to speak of
        angle = 0.5 * np.arctan2(2 * suv, suu - svv)
        axis = np.array([np.cos(angle), np.sin(angle)]) * np.sqrt(max(major, 1e-9))
        cam = self.camera
        ends = []
        for point in (centre - axis, centre + axis):
            ray = np.array([(point[0] - cam.cx) / cam.fx, (point[1] - cam.cy) / cam.fy, 1.0])
            down = float(ray @ self.plane.normal)
            if down >= -1e-6:
                return float("nan")
            scale = (self.config.sole_height_m - self.plane.offset) / down
            ends.append(self.floor.to_walker(ray * scale))
        along = ends[1] - ends[0]
        if along[0] < 0:  # the toe is the end toward the walker
            along = -along
        return float(np.arctan2(along[1], along[0]))

    def _update_tracks(self, foot: np.ndarray, ok: np.ndarray, time_s: float) -> None:
        for k in range(2):
            if not ok[k]:
                continue
            w = self.floor.to_walker(foot[k])
            old = self.tracks[k]
            velocity = np.zeros(3)
            if old is not None and 0 < time_s - old.time_s <= self.config.track_max_age_s:
                velocity = (w - old.position) / (time_s - old.time_s)
            self.tracks[k] = _Track(w, velocity, time_s)

    def _shanks(
        self,
        leg: np.ndarray,
        height: np.ndarray,
        z: np.ndarray,
        foot: np.ndarray,
        foot_ok: np.ndarray,
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        lo, hi = self.config.shank_band_m
        rows, cols = np.nonzero(leg & (height >= lo) & (height <= hi))
        shank = np.full((2, 3), np.nan)
        pitch = np.full(2, np.nan)
        ok = np.zeros(2, dtype=bool)
        if len(rows) < self.min_px or not foot_ok.any():
            return shank, pitch, ok
        p = self._points(rows, cols, z[rows, cols])
        w = self.floor.to_walker(p)
        feet_w = self.floor.to_walker(foot)
        if foot_ok.all():
            cut = 0.5 * (feet_w[0, 1] + feet_w[1, 1])
            sides = (
                [w[:, 1] > cut, w[:, 1] <= cut]
                if feet_w[0, 1] >= feet_w[1, 1]
                else [
                    w[:, 1] < cut,
                    w[:, 1] >= cut,
                ]
            )
        else:
            k = int(np.flatnonzero(foot_ok)[0])
            near = np.abs(w[:, 1] - feet_w[k, 1]) < self.config.shank_reach_m
            sides = [near, np.zeros_like(near)] if k == 0 else [np.zeros_like(near), near]
        for k, sel in enumerate(sides):
            if sel.sum() < self.min_px or not foot_ok[k]:
                continue
            centre = np.median(w[sel], axis=0)
            pitch[k] = float(lean(feet_w[k], centre))
            shank[k] = centre @ self.floor.axes + self.floor.origin
            ok[k] = True
        return shank, pitch, ok


def _nearer_first(w: np.ndarray, centres: np.ndarray) -> np.ndarray:
    """bool [N]: which points are at least as near the first centre as the second."""
    c0, c1 = centres
    return w @ (c1 - c0) <= 0.5 * (c1 @ c1 - c0 @ c0)


def _cost(centres: list[np.ndarray], predicted: list[Any], order: tuple[int, int]) -> float:
    return float(sum(np.sum((centres[order[k]] - predicted[k]) ** 2) for k in range(2)))


class LegKinematics:
    """The whole per-tick extraction of one camera, online: depth frame in, feature row out.

    Each :meth:`step` makes the frame's depth leg mask (:func:`walkintent.masks.depth_masks`
    and the quality control of :mod:`walkintent.masks.quality`, exactly as the ``"depth"``
    mask source does), measures the pose (:class:`LegGeometry`) and its rates
    (:class:`~walkintent.kinematics.features.RateState`): a row of
    :data:`~walkintent.kinematics.features.LEG_FEATURES` and its validity.  The floor plane is
    the camera's known one, or one fitted beforehand (:func:`walkintent.masks.depth.floor_plane`
    on the first frames).
    """

    def __init__(
        self,
        camera: CameraInfo,
        plane: Plane,
        config: GeometryConfig = GeometryConfig(),
        depth_config: DepthMaskConfig = DepthMaskConfig(),
        quality_config: QualityConfig = QualityConfig(),
        target_fps: float = 15.0,
    ) -> None:
        self.camera, self.plane = camera, plane
        self.depth_config, self.quality_config = depth_config, quality_config
        self.geometry = LegGeometry(camera, plane, config)
        self.rates = RateState(target_fps)
        self._a, self._b = _ray_maps(camera, plane)

    def mask(self, depth: np.ndarray) -> tuple[np.ndarray, bool]:
        """The frame's repaired leg mask and whether the quality control kept it (the same
        masks as :func:`walkintent.masks.depth_masks` and the quality control, with the ray
        maps computed once)."""
        cfg, a, b = self.depth_config, self._a, self._b
        z = depth.astype(np.float32) * self.geometry.scale
        height = z * a + np.float32(self.plane.offset)
        candidates = (
            (depth > 0)
            & (np.abs(height) > cfg.floor_margin_m)
            & (height <= cfg.max_height_m)
            & (z * z * b <= np.float32(cfg.max_distance_m**2))
        )
        raw = keep_central_components(candidates, cfg)
        result = classify(raw[None], depth[None], self.quality_config)
        return result.masks[0], not bool(result.rejected[0])

    def step(self, depth: np.ndarray, tick: int, time_s: float) -> tuple[np.ndarray, np.ndarray]:
        """Feature row float64 [F] (NaN where invalid) and validity bool [F] of one frame."""
        mask, usable = self.mask(depth)
        pose, ok = self.geometry.measure(depth, mask, time_s, usable)
        return self.rates.step(pose, ok, tick)


def measure_depth_stream(
    trial: TrialRecording, params: PrepParams | None = None
) -> KinematicStream:
    """:func:`~walkintent.kinematics.streams.depth_stream` without the cache: every kept frame
    through :class:`LegKinematics`, one at a time, as a walker would."""
    selection = frame_selection(trial, params)
    depth = trial.read_depth_stream(selection.depth)
    try:
        plane = floor_plane(depth, trial.camera, DepthMaskConfig())
    except ValueError as exc:  # no camera geometry and no floor to fit it to
        raise ConfigError(
            f"{trial.path}: {exc}; give camera.height_m and camera.pitch_deg in "
            f"{trial.dataset_file.name} to use the known floor"
        ) from None
    extractor = LegKinematics(trial.camera, plane, target_fps=selection.target_fps)
    times = trial.frame_times(selection.rgb)
    values = np.full((len(depth), len(LEG_FEATURES)), np.nan)
    valid = np.zeros(values.shape, dtype=bool)
    for i in range(len(depth)):
        values[i], valid[i] = extractor.step(depth[i], int(selection.ticks[i]), float(times[i]))
    values, valid = flag_unfilled(values, valid, selection, LEG_FEATURES)
    return KinematicStream(
        names=LEG_FEATURES,
        times_s=times,
        values=values.astype(np.float32),
        valid=valid,
        ticks=selection.ticks.astype(np.int64),
        camera_frames=selection.rgb.astype(np.int64),
        target_fps=selection.target_fps,
    )
