"""Leg geometry from depth: constructed frames with known answers, left/right tracking through a
crossing, invalid depth flagged, the rows of the frame cache (gaps included), the cache, and
the accuracy against the generator's truth on a small rendered trial."""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import pytest
from conftest import write_one_trial

from walkintent.data.cache import FrameCache, PrepParams
from walkintent.data.format import open_dataset
from walkintent.data.schema import (
    CameraInfo,
    Circuit,
    TrialData,
    TrialMeta,
)
from walkintent.kinematics import cache as kin_cache
from walkintent.kinematics.accuracy import trial_errors
from walkintent.kinematics.depth import (
    GeometryConfig,
    LegGeometry,
    LegKinematics,
    measure_depth_stream,
)
from walkintent.kinematics.features import LEG_FEATURES, POSE_FEATURES, FloorFrame
from walkintent.kinematics.streams import depth_stream
from walkintent.masks.depth import depth_masks, known_floor
from walkintent.masks.quality import classify
from walkintent.synthetic.camera import Geometry, make_camera

SIZE = 96
CAMERA = make_camera(SIZE)
PLANE = known_floor(CAMERA)
FLOOR = FloorFrame.from_plane(PLANE)
GEOMETRY = Geometry(CAMERA)


def _rays() -> np.ndarray:
    return GEOMETRY.rays()  # [H, W, 3] (x/z, y/z, 1) at pixel centres


def _floor_depth() -> np.ndarray:
    """Depth (mm) of the bare floor in every pixel (0 where the ray misses it)."""
    up = _rays() @ PLANE.normal
    z = np.where(up < 0, -PLANE.offset / np.minimum(up, -1e-9), 0.0)
    return np.where(z * 1000 < 65000, np.rint(z * 1000), 0).astype(np.uint16)


def _square_foot(walker_xyz: tuple[float, float, float], half: int = 2):
    """A fronto-parallel square of pixels at one depth around the pixel nearest a walker-frame
    point: its back-projection is known exactly (the square's centre ray × its depth)."""
    cam_pt = GEOMETRY.to_camera(np.array(walker_xyz))
    (u, v), _ = GEOMETRY.project(cam_pt)
    col, row = int(np.floor(u)), int(np.floor(v))
    z_mm = int(round(cam_pt[2] * 1000))
    rows = slice(row - half, row + half + 1)
    cols = slice(col - half, col + half + 1)
    centre = _rays()[row, col] * z_mm / 1000
    return rows, cols, z_mm, centre


def _frame(feet: list) -> tuple[np.ndarray, np.ndarray]:
    depth = _floor_depth()
    mask = np.zeros(depth.shape, dtype=bool)
    for rows, cols, z_mm, _ in feet:
        depth[rows, cols] = z_mm
        mask[rows, cols] = True
    return depth, mask


def _pose(values: np.ndarray, name: str) -> float:
    return float(values[POSE_FEATURES.index(name)])


def test_constructed_feet_back_project_to_their_known_points() -> None:
    left = _square_foot((-0.70, 0.09, 0.04))
    right = _square_foot((-0.62, -0.09, 0.05))
    depth, mask = _frame([left, right])
    geometry = LegGeometry(CAMERA, PLANE)
    pose, ok = geometry.measure(depth, mask, 0.0)
    for leg, (_, _, _, centre) in (("left", left), ("right", right)):
        got = [_pose(pose, f"{leg}_foot_{a}") for a in "xyz"]
        np.testing.assert_allclose(got, centre, atol=1e-3)  # depth is whole millimetres
        assert ok[POSE_FEATURES.index(f"{leg}_foot_x")]
    # The left foot is on the walker's left (camera +X), whatever order the regions come in.
    assert _pose(pose, "left_foot_x") > 0 > _pose(pose, "right_foot_x")
    w = FLOOR.to_walker(np.array([left[3], right[3]]))
    assert _pose(pose, "feet_dx") == pytest.approx(w[0, 0] - w[1, 0], abs=2e-3)
    assert _pose(pose, "feet_dy") == pytest.approx(w[0, 1] - w[1, 1], abs=2e-3)
    # No shank pixels: the shank is flagged, never guessed.
    assert not ok[POSE_FEATURES.index("left_shank_x")]
    assert np.isnan(_pose(pose, "left_shank_x"))


def _plate(centre_xy: tuple[float, float], yaw: float, length: float = 0.26, width: float = 0.06):
    """Pixels whose rays meet a horizontal plate (a shoe's outline at sole height) of the given
    heading, and the depth of each: a physically exact depth, not a flat one."""
    h = GeometryConfig().sole_height_m
    rays = _rays()
    up = rays @ PLANE.normal
    scale = (h - PLANE.offset) / np.minimum(up, -1e-9)
    w = FLOOR.to_walker(rays * scale[..., None])
    d = w[..., :2] - np.array(centre_xy)
    along = d[..., 0] * np.cos(yaw) + d[..., 1] * np.sin(yaw)
    across = -d[..., 0] * np.sin(yaw) + d[..., 1] * np.cos(yaw)
    inside = (np.abs(along) <= length / 2) & (np.abs(across) <= width / 2) & (up < 0)
    z_mm = np.rint(scale * 1000).astype(np.int64)
    return inside, z_mm


@pytest.mark.parametrize("yaw_deg", [-20.0, 0.0, 12.0, 30.0])
def test_a_shoe_outline_gives_its_yaw(yaw_deg: float) -> None:
    yaw = np.deg2rad(yaw_deg)
    depth = _floor_depth()
    mask = np.zeros(depth.shape, dtype=bool)
    for centre, heading in (((-0.65, 0.09), yaw), ((-0.75, -0.10), -yaw)):
        inside, z_mm = _plate(centre, heading)
        depth[inside] = z_mm[inside]
        mask |= inside
    pose, ok = LegGeometry(CAMERA, PLANE).measure(depth, mask, 0.0)
    assert ok[POSE_FEATURES.index("left_foot_yaw")] and ok[POSE_FEATURES.index("right_foot_yaw")]
    assert np.degrees(_pose(pose, "left_foot_yaw")) == pytest.approx(yaw_deg, abs=3.0)
    assert np.degrees(_pose(pose, "right_foot_yaw")) == pytest.approx(-yaw_deg, abs=3.0)


def test_left_and_right_are_tracked_through_a_crossing() -> None:
    """Foot A starts on the walker's left and ends on its right, foot B the other way, at
    different distances (so they never touch): the tracks follow the feet, not the sides."""
    geometry = LegGeometry(CAMERA, PLANE)
    n = 21
    lateral = np.linspace(0.12, -0.12, n)
    for i in range(n):
        a = _square_foot((-0.55, lateral[i], 0.04))
        b = _square_foot((-0.85, -lateral[i], 0.04))
        depth, mask = _frame([a, b])
        pose, ok = geometry.measure(depth, mask, i / 15)
        assert ok[POSE_FEATURES.index("left_foot_x")] and ok[POSE_FEATURES.index("right_foot_x")]
        np.testing.assert_allclose([_pose(pose, f"left_foot_{c}") for c in "xyz"], a[3], atol=1e-3)
        np.testing.assert_allclose([_pose(pose, f"right_foot_{c}") for c in "xyz"], b[3], atol=1e-3)
    # Without the tracks (a fresh start), the same last frame goes by the lateral order.
    fresh, _ = LegGeometry(CAMERA, PLANE).measure(depth, mask, 0.0)
    np.testing.assert_allclose([_pose(fresh, f"left_foot_{c}") for c in "xyz"], b[3], atol=1e-3)


def test_missing_depth_is_flagged_never_guessed() -> None:
    left = _square_foot((-0.70, 0.09, 0.04), half=3)
    right = _square_foot((-0.62, -0.09, 0.05), half=3)
    depth, mask = _frame([left, right])
    geometry = LegGeometry(CAMERA, PLANE)
    geometry.measure(depth, mask, 0.0)  # both tracked
    blind = depth.copy()
    blind[left[0], left[1]] = 0  # the sun washes the left foot out; the mask still has it
    pose, ok = geometry.measure(blind, mask, 1 / 15)
    for name in ("left_foot_x", "left_foot_yaw", "feet_distance"):
        assert not ok[POSE_FEATURES.index(name)] and np.isnan(_pose(pose, name))
    assert ok[POSE_FEATURES.index("right_foot_x")]
    # A rejected mask flags every feature.
    pose, ok = geometry.measure(depth, mask, 2 / 15, usable=False)
    assert not ok.any() and np.isnan(pose).all()
    # A frame without readings: the online extractor's mask is rejected, nothing is valid.
    online = LegKinematics(CAMERA, PLANE)
    values, valid = online.step(np.zeros_like(depth), 0, 0.0)
    assert values.shape == (len(LEG_FEATURES),) and not valid.any()


def test_online_mask_equals_the_depth_mask_source(tmp_path: Path) -> None:
    from walkintent.synthetic.circuits import schedule
    from walkintent.synthetic.generator import synthesize_trial, trial_seed
    from walkintent.synthetic.participants import sample_participants

    person = sample_participants(1, 2)[0]
    spec = schedule(1, 1, 2)[0]
    trial = synthesize_trial(person, spec, make_camera(48), trial_seed(2, 1, spec.index))
    depth = trial.depth[::37]
    cam = make_camera(48)
    plane = known_floor(cam)
    expected = classify(depth_masks(depth, cam, plane=plane), depth)
    online = LegKinematics(cam, plane)
    for k, frame in enumerate(depth):
        mask, usable = online.mask(frame)
        np.testing.assert_array_equal(mask, expected.masks[k])
        assert usable == (not expected.rejected[k])


@pytest.fixture(scope="module")
def rendered(tmp_path_factory: pytest.TempPathFactory) -> Path:
    from walkintent.synthetic.generator import generate_dataset

    root = tmp_path_factory.mktemp("kin-depth") / "data"
    generate_dataset(root, participants=1, trials_per_circuit=1, size=64, seed=1, progress=False)
    return root


@pytest.mark.slow
def test_depth_geometry_is_near_the_truth_on_a_rendered_trial(rendered: Path) -> None:
    trial = open_dataset(rendered).trials[0]
    result = trial_errors(trial)
    assert result is not None
    foot = result.errors["foot_position_cm"]
    assert result.valid["foot_position_cm"] > 0.9
    assert np.median(foot) < 4.0 and np.percentile(foot, 90) < 8.0
    assert np.median(result.errors["feet_distance_cm"]) < 4.0
    assert np.median(result.errors["foot_yaw_deg"]) < 10.0


def test_depth_stream_rows_and_cache(rendered: Path, tmp_path: Path, monkeypatch) -> None:
    copy = tmp_path / "data"
    shutil.copytree(rendered, copy)
    trial = open_dataset(copy).trials[2]
    entry = FrameCache(tmp_path / "frames").trial_frames(trial)
    stream = depth_stream(trial, cache_root=tmp_path / "cache")
    assert stream.names == LEG_FEATURES
    np.testing.assert_array_equal(stream.camera_frames, entry.camera_frames)
    np.testing.assert_allclose(stream.times_s, entry.camera_frames / trial.fps)
    assert stream.valid.shape == stream.values.shape and stream.values.dtype == np.float32
    assert np.isnan(stream.values[~stream.valid]).all()
    assert stream.valid[:, LEG_FEATURES.index("left_foot_x")].mean() > 0.9
    assert len(list((tmp_path / "cache").glob("kin-*.npz"))) == 1

    def refuse(*args, **kwargs):  # a cache hit must not measure again
        raise AssertionError("measured again")

    monkeypatch.setattr(kin_cache, "measure_depth_stream", refuse)
    again = depth_stream(trial, cache_root=tmp_path / "cache")
    np.testing.assert_array_equal(again.values, stream.values)
    np.testing.assert_array_equal(again.valid, stream.valid)
    # A changed recording gets a new key (and is measured again).
    monkeypatch.setattr(kin_cache, "measure_depth_stream", measure_depth_stream)
    before = kin_cache.kinematics_key(trial, PrepParams())
    (trial.path / "contacts.csv").write_text("time_s,foot,event\n")
    changed = open_dataset(copy).trials[2]
    assert kin_cache.kinematics_key(changed, PrepParams()) != before
    depth_stream(changed, cache_root=tmp_path / "cache")
    assert len(list((tmp_path / "cache").glob("kin-*.npz"))) == 2


def test_prepared_in_workers_equals_measured_here(rendered: Path, tmp_path: Path) -> None:
    """Two spawned workers write the same entries as measuring one trial at a time, and a
    second preparation finds them all cached."""
    from walkintent.kinematics.prepare import prepare_depth_streams

    trials = open_dataset(rendered).trials[:3]
    measured = prepare_depth_streams(trials, workers=2, root=tmp_path / "cache", progress=False)
    assert measured == 3
    assert prepare_depth_streams(trials, workers=2, root=tmp_path / "cache") == 0
    for trial in trials:
        assert kin_cache.has_cached_depth_stream(trial, root=tmp_path / "cache")
        cached = depth_stream(trial, cache_root=tmp_path / "cache")
        here = measure_depth_stream(trial)
        np.testing.assert_array_equal(cached.values, here.values)
        np.testing.assert_array_equal(cached.valid, here.valid)
        np.testing.assert_array_equal(cached.camera_frames, here.camera_frames)


def test_depth_stream_of_a_format_1_1_trial_with_a_gap(tmp_path: Path) -> None:
    """Colour frames dropped, depth on its own clock: row i is measured on the depth frame
    nearest tick i (not on depth frame i), the rows are the frame cache's, gap included, and no
    rate spans the gap."""
    from walkintent.synthetic.circuits import schedule
    from walkintent.synthetic.generator import synthesize_trial, trial_seed
    from walkintent.synthetic.participants import sample_participants

    cam = make_camera(48)
    person = sample_participants(1, 4)[0]
    spec = schedule(1, 1, 4)[0]
    sim = synthesize_trial(person, spec, cam, trial_seed(4, 1, spec.index))
    n_depth = sim.meta.n_frames
    kept = np.concatenate([np.arange(0, 400), np.arange(412, n_depth)])  # 12 colour frames lost
    root = tmp_path / "data"
    meta = TrialMeta("P01_T01", 1, spec.circuit, spec.speed_mps, "indoor", len(kept), 0)
    trial = write_one_trial(
        root,
        cam,
        TrialData(
            meta=meta,
            rgb=sim.rgb[kept],
            depth=sim.depth,
            joy=sim.joy[kept],
            vel=sim.vel[kept],
            rgb_timestamps=kept / 30.0,
            depth_timestamps=np.arange(n_depth) / 30.0 + 0.002,
        ),
    )
    entry = FrameCache(tmp_path / "frames").trial_frames(trial)
    selection = PrepParams().frames(trial)
    stream = depth_stream(trial, cache=False)
    np.testing.assert_array_equal(stream.camera_frames, entry.camera_frames)
    np.testing.assert_array_equal(stream.ticks, entry.ticks)
    assert np.diff(stream.ticks).max() > 1
    assert not np.array_equal(selection.depth, selection.rgb)  # the clocks differ after the gap
    reference = LegKinematics(cam, known_floor(cam))
    times = kept[selection.rgb] / 30.0
    for i in range(len(stream)):
        values, valid = reference.step(
            sim.depth[selection.depth[i]], int(selection.ticks[i]), times[i]
        )
        np.testing.assert_array_equal(valid, stream.valid[i])
        np.testing.assert_allclose(values[valid], stream.values[i, valid], rtol=1e-6, atol=1e-6)
    # A rate is valid exactly where its tick and the previous one are, with no gap between.
    n = len(POSE_FEATURES)
    step = (np.diff(stream.ticks) == 1)[:, None]
    expected = stream.valid[1:, :n] & stream.valid[:-1, :n] & step
    np.testing.assert_array_equal(stream.valid[1:, n:], expected)
    assert not stream.valid[0, n:].any() and not step.all()


def test_a_trial_without_floor_or_geometry_is_one_clear_error(tmp_path: Path) -> None:
    from walkintent.errors import ConfigError

    camera = CameraInfo(fps=30.0, width=16, height=16, fx=12.0, fy=12.0, cx=8.0, cy=8.0)
    root = tmp_path / "data"
    labels = np.zeros(30, dtype=np.int64)
    meta = TrialMeta("P01_T01", 1, Circuit("right", "wide"), 0.7, "indoor", 30, 0)
    trial = TrialData(
        meta, np.zeros((30, 16, 16, 3), np.uint8), np.zeros((30, 16, 16), np.uint16), labels, labels
    )
    recording = write_one_trial(root, camera, trial, rgb_format="png")
    with pytest.raises(ConfigError, match="P01_T01.*height_m"):
        depth_stream(recording, cache=False)
