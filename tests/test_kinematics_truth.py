"""The generator's ground truth: written by synth, read back, replayed from the seed bit for bit,
invisible to fingerprints and cache keys, and resampled like the frames (gaps included)."""

from __future__ import annotations

import shutil
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from conftest import write_one_trial
from typer.testing import CliRunner

from walkintent.data.cache import FrameCache, PrepParams
from walkintent.data.format import TrialRecording, open_dataset
from walkintent.data.schema import (
    TRANSITIONS,
    CameraInfo,
    Circuit,
    TrialData,
    TrialMeta,
)
from walkintent.errors import WalkIntentError
from walkintent.kinematics.features import LEG_FEATURES, ODOMETRY_FEATURES
from walkintent.kinematics.streams import truth_stream
from walkintent.synthetic.backfill import backfill_truth
from walkintent.synthetic.generator import generate_dataset
from walkintent.synthetic.truth import TRUTH_FILE, TrialTruth, load_truth, truth_bytes


@pytest.fixture(scope="module")
def generated(tmp_path_factory: pytest.TempPathFactory) -> Path:
    root = tmp_path_factory.mktemp("truth") / "data"
    generate_dataset(root, participants=1, trials_per_circuit=1, size=32, seed=3, progress=False)
    return root


def test_synth_writes_truth_that_reads_back_and_matches_the_frames(generated: Path) -> None:
    recordings = open_dataset(generated)
    trial = recordings.trials[0]
    truth = load_truth(trial.path)
    assert truth is not None and truth.n_frames == trial.meta.n_frames
    # The true onsets are the ones trial.json rounds to frames.
    for name in TRANSITIONS:
        assert abs(truth.onset(name) * trial.fps - trial.meta.true_onsets[name]) <= 0.5
    # Projected with the intrinsics, each foot's centroid falls on the rendered leg silhouette.
    cam = trial.camera
    sil = trial.read_silhouette()
    foot = truth.foot  # [T, 2, 3]
    u = np.floor(cam.cx + cam.fx * foot[..., 0] / foot[..., 2]).astype(int)
    v = np.floor(cam.cy + cam.fy * foot[..., 1] / foot[..., 2]).astype(int)
    inside = (u >= 0) & (u < cam.width) & (v >= 0) & (v < cam.height)
    frames = np.repeat(np.arange(truth.n_frames)[:, None], 2, axis=1)
    on_leg = sil[frames[inside], v[inside], u[inside]]
    assert inside.mean() > 0.9 and on_leg.mean() > 0.9
    # The walker moves at about the trial's speed in the middle of the first straight.
    walk, turn = truth.onset("walk"), truth.onset("turn")
    mid = (truth.times_s > walk + 1.5) & (truth.times_s < turn - 0.5)
    assert abs(np.median(truth.walker_speed[mid]) - trial.meta.speed_mps) < 0.1
    assert np.all(np.abs(truth.walker_yaw_rate[truth.times_s < walk]) < 1e-9)


def test_backfill_from_the_seed_equals_generation_bit_for_bit(
    generated: Path, tmp_path: Path
) -> None:
    copy = tmp_path / "old"
    shutil.copytree(generated, copy)
    before = open_dataset(copy)
    prints = {t.trial_id: t.fingerprint() for t in before.trials}
    cache = FrameCache(tmp_path / "cache")
    keys = {t.trial_id: cache.trial_key(t) for t in before.trials}
    dataset_print = before.fingerprint()
    for trial in before.trials:
        shutil.rmtree(trial.path / "truth")
    assert open_dataset(copy).fingerprint() == dataset_print  # the truth is not hashed
    with pytest.raises(WalkIntentError, match="seed 4 does not replay"):
        backfill_truth(copy, seed=4)
    report = backfill_truth(copy, seed=3)
    after = open_dataset(copy)
    assert report.written == len(after.trials) - report.kept
    for trial in after.trials:
        written = (trial.path / TRUTH_FILE).read_bytes()
        assert written == (generated / "trials" / trial.trial_id / TRUTH_FILE).read_bytes()
        assert trial.fingerprint() == prints[trial.trial_id]
        assert cache.trial_key(trial) == keys[trial.trial_id]
    assert after.fingerprint() == dataset_print
    again = backfill_truth(copy, seed=3)  # idempotent: only checks
    assert again.written == 0 and again.kept == len(after.trials)


def test_backfill_command_only_adds(generated: Path, tmp_path: Path) -> None:
    from walkintent_cli.main import app

    copy = tmp_path / "old"
    shutil.copytree(generated, copy)
    first = sorted(copy.glob("trials/*"))[0]
    shutil.rmtree(first / "truth")
    stamps = {p: p.stat().st_mtime_ns for p in copy.rglob("*") if p.is_file()}
    result = CliRunner().invoke(app, ["data", "truth", str(copy), "--seed", "3", "--quiet"])
    assert result.exit_code == 0, result.output
    assert "truth written for 1 trial(s)" in result.output
    assert all(p.stat().st_mtime_ns == t for p, t in stamps.items())  # nothing rewritten
    assert (first / TRUTH_FILE).is_file()
    bad = CliRunner().invoke(app, ["data", "truth", str(copy), "--seed", "9", "--quiet"])
    assert bad.exit_code != 0 and "does not replay" in bad.output


def test_real_recordings_have_no_truth(tiny_dataset: Path) -> None:
    trial = open_dataset(tiny_dataset).trials[0]
    assert load_truth(trial.path) is None
    assert truth_stream(trial) is None
    with pytest.raises(WalkIntentError, match="not a synthetic dataset"):
        backfill_truth(tiny_dataset, seed=0)


def test_truth_stream_rows_are_the_frame_cache_rows(generated: Path, tmp_path: Path) -> None:
    trial = open_dataset(generated).trials[1]
    entry = FrameCache(tmp_path / "cache").trial_frames(trial)
    stream = truth_stream(trial, odometry=True)
    assert stream is not None
    assert stream.names == LEG_FEATURES + ODOMETRY_FEATURES
    np.testing.assert_array_equal(stream.camera_frames, entry.camera_frames)
    np.testing.assert_allclose(stream.times_s, entry.camera_frames / trial.fps)
    assert stream.values.dtype == np.float32 and stream.valid.shape == stream.values.shape
    rates = [i for i, n in enumerate(stream.names) if n.startswith("d_")]
    assert not stream.valid[0, rates].any() and stream.valid[1:].all()
    truth = load_truth(trial.path)
    assert truth is not None
    left_x = stream.column("left_foot_x")
    np.testing.assert_allclose(left_x, truth.foot[entry.camera_frames, 0, 0], atol=1e-6)
    dx = stream.column("d_left_foot_x")[1:]
    np.testing.assert_allclose(dx, np.diff(truth.foot[entry.camera_frames, 0, 0]) * 15, atol=1e-4)


def _ramp_truth(n: int) -> TrialTruth:
    """Truth whose foot x encodes the camera frame (1 mm per frame), other points fixed."""
    frame = np.arange(n, dtype=np.float64)
    base = np.zeros((n, 2, 3))
    base[..., 2] = 0.8
    heel = base.copy()
    heel[:, :, 0] = frame[:, None] * 1e-3
    heel[:, :, 1] = 0.3
    toe = heel.copy()
    toe[..., 2] -= 0.2
    ankle = heel.copy()
    ankle[..., 1] -= 0.05
    knee = ankle.copy()
    knee[..., 1] -= 0.4
    zeros = np.zeros(n)
    return TrialTruth(
        times_s=frame / 30.0,
        heel=heel,
        toe=toe,
        ankle=ankle,
        knee=knee,
        hip=knee,
        pelvis=knee[:, 0],
        foot_yaw=np.zeros((n, 2)),
        pelvis_speed=zeros,
        pelvis_heading=zeros,
        walker_speed=zeros,
        walker_yaw=zeros,
        walker_yaw_rate=zeros,
        onsets_s=np.arange(4.0),
    )


def _trial_with_gaps(root: Path, kept: np.ndarray) -> TrialRecording:
    """A format-1.1 trial of the colour frames ``kept`` (camera-rate indices: the others were
    dropped) with :func:`_ramp_truth`, written under ``root`` and opened again."""
    camera = CameraInfo(
        fps=30.0,
        width=16,
        height=16,
        fx=12.0,
        fy=12.0,
        cx=8.0,
        cy=8.0,
        height_m=0.45,
        pitch_deg=35.0,
    )
    n = len(kept)
    labels = np.zeros(n, dtype=np.int64)
    trial = TrialData(
        meta=TrialMeta("P01_T01", 1, Circuit("right", "wide"), 0.7, "indoor", n, 0),
        rgb=np.zeros((n, 16, 16, 3), np.uint8),
        depth=np.full((n, 16, 16), 900, np.uint16),
        joy=labels,
        vel=labels,
        rgb_timestamps=kept / 30.0,
    )
    truth = {TRUTH_FILE: truth_bytes(_ramp_truth(n))}
    return write_one_trial(root, camera, trial, rgb_format="png", extra_files=truth)


def test_truth_stream_of_a_format_1_1_trial_with_a_gap(tmp_path: Path) -> None:
    kept = np.concatenate([np.arange(0, 40), np.arange(52, 90)])  # 12 frames dropped
    recording = _trial_with_gaps(tmp_path / "data", kept)
    entry = FrameCache(tmp_path / "cache", PrepParams()).trial_frames(recording)
    stream = truth_stream(recording)
    assert stream is not None and entry.ticks is not None
    np.testing.assert_array_equal(stream.camera_frames, entry.camera_frames)
    np.testing.assert_array_equal(stream.ticks, entry.ticks)
    assert np.diff(stream.ticks).max() > 1  # the gap is there
    # Row i holds colour frame camera_frames[i]'s truth (foot x = 1 mm per *colour* frame).
    np.testing.assert_allclose(stream.column("left_foot_x"), entry.camera_frames * 1e-3, atol=1e-6)
    np.testing.assert_allclose(stream.times_s, kept[entry.camera_frames] / 30.0)
    after_gap = int(np.flatnonzero(np.diff(stream.ticks) > 1)[0]) + 1
    d = stream.names.index("d_left_foot_x")
    assert not stream.valid[after_gap, d] and np.isnan(stream.values[after_gap, d])
    assert stream.valid[after_gap + 1, d]
    np.testing.assert_allclose(stream.values[after_gap + 1, d], 2e-3 * 15, rtol=1e-4)


def test_truth_file_that_is_damaged_is_refused(generated: Path, tmp_path: Path) -> None:
    folder = tmp_path / "trial"
    (folder / "truth").mkdir(parents=True)
    (folder / TRUTH_FILE).write_bytes(b"not a zip")
    with pytest.raises(WalkIntentError, match="kinematics.npz"):
        load_truth(folder)
    truth = load_truth(sorted(generated.glob("trials/*"))[0])
    assert truth is not None
    short = replace(truth, heel=truth.heel[:-1])
    (folder / TRUTH_FILE).write_bytes(truth_bytes(short))
    with pytest.raises(WalkIntentError, match="'heel' has shape"):
        load_truth(folder)


def test_ticks_a_bridged_gap_fills_are_kept_but_flagged(tmp_path: Path) -> None:
    kept = np.concatenate([np.arange(0, 40), np.arange(46, 90)])  # a short drop: bridged
    recording = _trial_with_gaps(tmp_path / "data", kept)
    selection = PrepParams().frames(recording)
    assert selection.filled is not None and selection.filled.any()
    entry = FrameCache(tmp_path / "cache").trial_frames(recording)
    stream = truth_stream(recording)
    assert stream is not None
    np.testing.assert_array_equal(stream.camera_frames, entry.camera_frames)
    np.testing.assert_array_equal(stream.ticks, selection.ticks)
    filled = np.flatnonzero(selection.filled)
    assert not stream.valid[filled].any() and np.isnan(stream.values[filled]).all()
    after = filled[-1] + 1
    rate = stream.names.index("d_left_foot_x")
    assert stream.valid[after, 0] and not stream.valid[after, rate]
    assert stream.valid[~np.isin(np.arange(len(stream)), np.r_[0, filled, after])].all()
