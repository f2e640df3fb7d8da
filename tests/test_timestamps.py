"""Format 1.1: per-frame timestamps, the 15 Hz selection by timestamp, gaps, distortion and the
registration statement; version 1.0 unchanged."""

from __future__ import annotations

import hashlib
import json
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from conftest import SIZE, make_trial
from typer.testing import CliRunner

from walkintent.data.cache import FrameCache, PrepParams
from walkintent.data.check import check_dataset
from walkintent.data.datasets import TrialWindowDataset
from walkintent.data.format import dataset_digest, open_dataset
from walkintent.data.schema import (
    CameraInfo,
    DatasetInfo,
    Distortion,
    Participant,
    TrialData,
)
from walkintent.data.sequences import (
    downsample_indices,
    plan_trial,
    timestamp_selection,
    trial_window_ends,
)
from walkintent.data.writer import write_dataset_info, write_trial
from walkintent.errors import ConfigError, RecordingFormatError, WalkIntentError

FPS = 30.0
TOL = 1.0 / FPS  # the default tolerance: one camera period
BRIDGE = 2  # the default bridge: gaps of up to 2 ticks are filled
OLD_TOL = 0.5 / FPS  # the rule before the bridge: half a period, nothing bridged


def _camera(**extra: object) -> CameraInfo:
    return CameraInfo(FPS, SIZE, SIZE, 30.0, 30.0, 16.0, 16.0, **extra)  # type: ignore[arg-type]


def _info(**camera: object) -> DatasetInfo:
    return DatasetInfo("ts", _camera(**camera), (8, 0, 16, SIZE), (Participant(1),))


def _dropped_trial(seed: int = 0, burst: tuple[int, int] | None = (360, 366)) -> TrialData:
    """A circuit (750 frames at 30 fps, turn right) with jittered timestamps, 5 % of its colour
    frames removed at random and, with ``burst``, a run of frames inside the turn removed too (a
    gap far longer than the tolerance); depth keeps every frame on its own clock."""
    full = make_trial("P01_T01", 1, "right", tag=7, seg=(150,) * 5)
    n = full.meta.n_frames
    rng = np.random.default_rng(seed)
    times = (np.arange(n) - full.meta.sync_frame) / FPS + rng.uniform(-3e-3, 3e-3, n)
    drop = rng.choice(np.arange(1, n - 1), size=round(0.05 * n), replace=False)
    keep = np.setdiff1d(np.arange(n), drop)
    if burst is not None:
        keep = keep[(keep < burst[0]) | (keep >= burst[1])]
    depth_times = times + 0.004  # a second stream, 4 ms later, dropping nothing
    return TrialData(
        meta=replace(full.meta, n_frames=len(keep)),
        rgb=full.rgb[keep],  # each frame's pixels encode its original index
        depth=full.depth,
        joy=full.joy[keep],
        vel=full.vel[keep],
        contacts=full.contacts,
        rgb_timestamps=times[keep],
        depth_timestamps=depth_times,
    )


def _write(root: Path, trial: TrialData, info: DatasetInfo | None = None) -> Path:
    write_dataset_info(root, info or _info())
    write_trial(root, trial, rgb_format="png")
    return root


@pytest.fixture(scope="module")
def dropped(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, TrialData]:
    trial = _dropped_trial()
    return _write(tmp_path_factory.mktemp("ts") / "data", trial), trial


def _one_stream(stamps: np.ndarray, ticks: np.ndarray, tol: float) -> tuple:
    """Every tick against every frame; a frame two ticks want goes to the nearer tick (the
    earlier on a tie), the other one takes the nearest frame on its far side if it is free
    and within the tolerance."""
    dist = np.abs(stamps[:, None] - ticks[None, :])
    nearest = dist.argmin(axis=0)
    ok = dist.min(axis=0) <= tol + 1e-9
    for k in range(len(ticks) - 1):
        if not (ok[k] and ok[k + 1] and nearest[k] == nearest[k + 1]):
            continue
        f = nearest[k]
        loser = k if dist[f, k] > dist[f, k + 1] else k + 1
        side = np.arange(f) if loser == k else np.arange(f + 1, len(stamps))
        other = loser - 1 if loser == k else loser + 1
        if side.size:
            alt = side[dist[side, loser].argmin()]
            taken = 0 <= other < len(ticks) and ok[other] and nearest[other] == alt
            if dist[alt, loser] <= tol + 1e-9 and not taken:
                nearest[loser] = alt
                continue
        ok[loser] = False
    return nearest, ok, dist


def _reference(times: np.ndarray, other: np.ndarray | None, tol: float, bridge: int = 0) -> tuple:
    """An independent NumPy computation of the selection: (rgb, depth, ticks, n_ticks)."""
    n_ticks = 0
    while times[0] + n_ticks / 15.0 <= times[-1] + min(tol, 1 / 60) + 1e-9:
        n_ticks += 1
    ticks = times[0] + np.arange(n_ticks) / 15.0
    nearest, ok, dist = _one_stream(times, ticks, tol)
    depth, d_dist = nearest, dist
    if other is not None:
        depth, d_ok, d_dist = _one_stream(other, ticks, tol)
        ok = ok & d_ok
    filled = np.zeros(n_ticks, dtype=bool)
    k = 0
    while k < n_ticks:  # runs of missing ticks between two kept ones, at most ``bridge`` long
        if ok[k]:
            k += 1
            continue
        end = k
        while end < n_ticks and not ok[end]:
            end += 1
        if k > 0 and end < n_ticks and end - k <= bridge:
            filled[k:end] = True
        k = end
    nearest = np.where(filled, dist.argmin(axis=0), nearest)
    depth = np.where(filled, d_dist.argmin(axis=0), depth)
    keep = ok | filled
    return nearest[keep], depth[keep], np.flatnonzero(keep), n_ticks


# --------------------------------------------------------------------------- the selection


def test_selection_picks_the_nearest_frames_within_the_tolerance() -> None:
    trial = _dropped_trial(seed=3)
    t, d = trial.rgb_timestamps, trial.depth_timestamps
    assert t is not None and d is not None
    for depth in (None, d):
        for tol in (OLD_TOL, TOL, 0.05):
            sel = timestamp_selection(t, depth, 15.0, tol)
            rgb, dep, ticks, n_ticks = _reference(t, depth, tol)
            np.testing.assert_array_equal(sel.rgb, rgb)
            np.testing.assert_array_equal(sel.depth, rgb if depth is None else dep)
            np.testing.assert_array_equal(sel.ticks, ticks)
            missing = np.setdiff1d(np.arange(n_ticks), ticks)
            assert sel.missing_ticks == len(missing) > 0
            assert [g.first_tick for g in sel.gaps] == [
                int(m) for i, m in enumerate(missing) if i == 0 or missing[i - 1] != m - 1
            ]
            assert len(set(sel.rgb.tolist())) == len(sel.rgb)  # one tick per frame
    # the burst (frames 360..365 gone) is one gap of at least two ticks
    assert max(g.missing for g in sel.gaps) >= 2


def test_one_camera_period_survives_single_drops_and_bridging_fills_short_gaps() -> None:
    """With the default tolerance a dropped tick frame is replaced by its neighbour (no gap);
    a gap of at most ``bridge`` ticks is filled with the nearest frames, flagged, and splits
    nothing; a longer one still splits."""
    n = 300
    times = np.arange(n) / FPS
    single = np.delete(times, [40])  # tick 20's own frame
    assert [g.missing for g in timestamp_selection(single, None, 15.0, OLD_TOL).gaps] == [1]
    assert not timestamp_selection(single, None, 15.0, TOL).gaps
    short = np.delete(times, range(100, 105))  # ticks 50..52's frames: tick 51 has none near
    sel = timestamp_selection(short, None, 15.0, TOL, bridge_ticks=BRIDGE)
    assert [(g.first_tick, g.missing, g.bridged) for g in sel.gaps] == [(51, 1, True)]
    assert sel.filled is not None and sel.ticks[sel.filled].tolist() == [51]
    assert (np.diff(sel.ticks) == 1).all() and sel.stretches() == [(0, len(sel.ticks))]
    assert sel.filled_ticks == 1 and not sel.splitting_gaps
    unbridged = timestamp_selection(short, None, 15.0, TOL, bridge_ticks=0)
    assert unbridged.filled is None and len(unbridged.stretches()) == 2
    long = np.delete(times, range(100, 110))  # ticks 51..54 missing: longer than the bridge
    sel = timestamp_selection(long, None, 15.0, TOL, bridge_ticks=BRIDGE)
    assert [(g.missing, g.bridged) for g in sel.gaps] == [(4, False)]
    assert len(sel.stretches()) == 2 and sel.filled is None


def test_selection_of_exact_timestamps_is_every_second_frame() -> None:
    for n in (1, 9, 10, 11, 750):
        sel = timestamp_selection(np.arange(n) / FPS - 0.2, None, 15.0, TOL)
        np.testing.assert_array_equal(sel.rgb, downsample_indices(n, FPS))
        assert not sel.gaps


def test_tolerance_must_be_below_one_tick() -> None:
    with pytest.raises(ConfigError, match="one tick"):
        PrepParams(tolerance_s=1 / 15)
    with pytest.raises(ConfigError, match="one tick"):
        timestamp_selection(np.arange(3) / FPS, None, 15.0, 0.0)
    with pytest.raises(ConfigError, match="whole number"):
        PrepParams(bridge_ticks=-1)
    assert PrepParams(tolerance_s=0.05).tolerance_for(FPS) == 0.05


def test_window_ends_skip_gaps() -> None:
    ticks = np.array([0, 1, 2, 3, 4, 6, 7, 8, 9, 10])
    ends = trial_window_ends(len(ticks), 4, ticks)
    np.testing.assert_array_equal(ends, [3, 4, 8, 9])
    np.testing.assert_array_equal(trial_window_ends(6, 4), [3, 4, 5])


# --------------------------------------------------------------------------- on disk


def test_timestamps_round_trip_bit_for_bit(dropped: tuple[Path, TrialData]) -> None:
    root, written = dropped
    assert json.loads((root / "dataset.json").read_text())["format_version"] == "1.1"
    meta = json.loads((root / "trials/P01_T01/trial.json").read_text())
    assert meta["rgb_timestamps"] == "rgb_timestamps.csv" and meta["format_version"] == "1.1"
    trial = open_dataset(root).trials[0]
    assert trial.rgb_timestamps is not None and trial.depth_timestamps is not None
    assert trial.rgb_timestamps.tobytes() == np.asarray(written.rgb_timestamps).tobytes()
    assert trial.depth_timestamps.tobytes() == np.asarray(written.depth_timestamps).tobytes()
    assert trial.n_depth_frames == 750 and trial.meta.n_frames == len(written.rgb)
    # a colour frame's depth is the depth frame nearest it in time
    np.testing.assert_array_equal(trial.depth_frames_of([0, 5]), [0, 5])
    assert trial.read_depth([0, 5]).shape == (2, SIZE, SIZE)


def test_preparation_follows_the_selection_and_no_window_crosses_a_gap(
    dropped: tuple[Path, TrialData], tmp_path: Path
) -> None:
    root, written = dropped
    trial = open_dataset(root).trials[0]
    assert trial.rgb_timestamps is not None
    rgb, _, ticks, _ = _reference(trial.rgb_timestamps, trial.depth_timestamps, TOL, BRIDGE)
    cache = FrameCache(tmp_path / "cache")
    entry = cache.trial_frames(trial)
    np.testing.assert_array_equal(entry.camera_frames, rgb)
    assert entry.ticks is not None
    np.testing.assert_array_equal(entry.ticks, ticks)
    frames = entry.frames()  # pixels encode the original index: the chosen frames were read
    original = frames[:, 0, 0, 0].astype(int) + 256 * frames[:, 0, 0, 1].astype(int)
    expected = written.rgb[rgb, 0, 0, 0].astype(int) + 256 * written.rgb[rgb, 0, 0, 1].astype(int)
    np.testing.assert_array_equal(original, expected)
    windows = TrialWindowDataset(trial, entry, "dif", image_size=16)
    firsts = windows.ends - 3
    assert (ticks[windows.ends] - ticks[firsts] == 3).all()
    n_valid = sum(ticks[e] - ticks[e - 3] == 3 for e in range(3, len(ticks)))
    assert len(windows) == n_valid < len(ticks) - 3
    np.testing.assert_array_equal(windows.vel, trial.vel[rgb[windows.ends]])  # labels follow
    np.testing.assert_allclose(
        windows.times_s, trial.rgb_timestamps[rgb[windows.ends]] - trial.rgb_timestamps[0]
    )
    plan = PrepParams().plan(trial, 0)
    assert len(plan.sequences) + len(plan.skipped) == 2  # turn + initial stop
    assert plan.sequences, "no sequence survived the drops: pick another seed"
    for seq in plan.sequences:  # each gap-free
        at = np.searchsorted(rgb, seq.camera_frames)
        np.testing.assert_array_equal(rgb[at], seq.camera_frames)
        assert (np.diff(ticks[at]) == 1).all()
    stored = cache.sequences(trial, 0)
    np.testing.assert_array_equal(stored.camera_frames, [s.camera_frames for s in plan.sequences])


def test_data_check_reports_drops_and_gaps(dropped: tuple[Path, TrialData]) -> None:
    root, written = dropped
    report = check_dataset(root)
    assert report.ok, report.problems
    assert report.frames["depth"] == 750
    (timing,) = report.timing
    assert timing.rgb_dropped == 750 - len(written.rgb) and timing.depth_dropped == 0
    sel = timestamp_selection(written.rgb_timestamps, written.depth_timestamps, 15.0, TOL, BRIDGE)  # type: ignore[arg-type]
    assert timing.gaps == tuple((g.time_s, g.missing) for g in sel.gaps)
    assert timing.splitting == tuple((g.time_s, g.missing) for g in sel.splitting_gaps)
    assert timing.splitting  # the burst
    assert any(line.startswith("candidate sequences lost to gaps:") for line in report.notes())
    assert any("dropped" in line and "gaps at" in line for line in report.notes())
    assert report.to_dict()["timestamps"][0]["missing_ticks"] == sel.missing_ticks


def test_simulation_makes_no_window_across_a_gap(
    dropped: tuple[Path, TrialData], tmp_path: Path
) -> None:
    from test_simulate_trials import contract, tiny_net

    from walkintent.online import StreamingDecoder
    from walkintent.replay.streaming import stream_trial

    root, _ = dropped
    trial = open_dataset(root).trials[0]
    stream = TrialWindowDataset(trial, FrameCache(tmp_path).trial_frames(trial), "dif", 16)
    result = stream_trial(StreamingDecoder(tiny_net(), contract()), stream)
    assert len(result.times_s) == len(stream)  # one decision per gap-free window
    np.testing.assert_allclose(result.times_s, stream.times_s)


# --------------------------------------------------------------------------- version 1.0


def test_a_v10_dataset_is_written_and_prepared_as_before(tmp_path: Path) -> None:
    trial = make_trial("P01_T01", 1, "left", tag=1)
    root = _write(tmp_path / "v10", trial)
    data = json.loads((root / "dataset.json").read_text())
    assert data["format_version"] == 1 and "depth_registered" not in data["camera"]
    meta = json.loads((root / "trials/P01_T01/trial.json").read_text())
    assert not {"format_version", "rgb_timestamps", "depth_timestamps"} & set(meta)
    rec = open_dataset(root)
    loaded = rec.trials[0]
    assert loaded.rgb_timestamps is None and rec.info.format_version == 1
    params = PrepParams()
    np.testing.assert_array_equal(params.frames(loaded).rgb, downsample_indices(450, FPS))
    assert params.plan(loaded, 1) == plan_trial(loaded.joy, loaded.vel, FPS, 1)
    assert "tolerance_s" not in params.key()
    # the dataset digest (part of every cache key) is version 1.0's formula
    facts = {
        "camera": {
            "fps": FPS, "width": SIZE, "height": SIZE, "fx": 30.0, "fy": 30.0, "cx": 16.0,
            "cy": 16.0, "depth_scale_mm": 1.0, "height_m": None, "pitch_deg": None,
        },
        "crop_roi": [8, 0, 16, SIZE],
        "synthetic": False,
        "format_version": 1,
    }  # fmt: skip
    text = json.dumps(facts, sort_keys=True, separators=(",", ":"))
    assert dataset_digest(rec.info) == hashlib.sha256(text.encode()).hexdigest()[:32]
    entry = FrameCache(tmp_path / "cache").trial_frames(loaded)
    assert entry.ticks is None and entry.filled is None
    # the cache keys are the formula of the releases before the timing rule (no bridge, no
    # rule version), so every prepared version-1.0 entry is reused as it is
    cache = FrameCache(tmp_path / "cache")

    def digest(data: dict) -> str:
        text = json.dumps(data, sort_keys=True, separators=(",", ":"))
        return hashlib.sha256(text.encode()).hexdigest()

    old_params = {"target_fps": 15.0, "seq_len": 40, "window": 4, "selection": "paper-alternation"}
    fingerprint = loaded.fingerprint()
    assert cache.sequences_key(loaded, 1) == digest({
        "kind": "sequences", "version": 1, "fingerprint": fingerprint, "params": old_params,
        "phases": ["turn", "walk_before"],
    })  # fmt: skip
    assert cache.trial_key(loaded) == digest(
        {"kind": "trial", "version": 1, "fingerprint": fingerprint, "target_fps": 15.0}
    )
    stored = json.loads(next((tmp_path / "cache").glob("trial-*.json")).read_text())
    assert "filled" not in stored and "ticks" not in stored
    seq = cache.sequences(loaded, 1)
    meta = json.loads(
        (tmp_path / "cache" / f"seq-{cache.sequences_key(loaded, 1)}.json").read_text()
    )
    assert meta["params"] == old_params and "filled" not in meta and seq.filled == ((), ())


def test_exact_timestamps_prepare_like_version_10(tmp_path: Path) -> None:
    plain = make_trial("P01_T01", 1, "right", tag=2)
    n = plain.meta.n_frames
    stamped = replace(plain, rgb_timestamps=(np.arange(n) - plain.meta.sync_frame) / FPS)
    a = open_dataset(_write(tmp_path / "a", plain)).trials[0]
    b = open_dataset(_write(tmp_path / "b", stamped)).trials[0]
    for position in range(4):
        assert PrepParams().plan(a, position) == PrepParams().plan(b, position)
    np.testing.assert_array_equal(a.contact_frames(), b.contact_frames())


# --------------------------------------------------------------------------- camera facts


def test_distortion_and_registration_round_trip_and_warn(tmp_path: Path) -> None:
    extrinsics = ((1.0, 0.0, 0.0, 0.015), (0.0, 1.0, 0.0, 0.0), (0.0, 0.0, 1.0, 0.0), (0, 0, 0, 1))
    info = _info(
        distortion=Distortion("plumb_bob", (0.1, -0.2, 0.001, 0.0, 0.05)),
        depth_registered=False,
        depth_to_colour=extrinsics,
    )
    root = _write(tmp_path / "cam", make_trial("P01_T01", 1, "right", tag=3), info)
    rec = open_dataset(root)
    assert rec.info.format_version == "1.1"
    assert rec.info.camera == replace(
        info.camera, depth_to_colour=tuple(tuple(float(v) for v in r) for r in extrinsics)
    )
    report = check_dataset(root)
    assert report.ok and "not registered" in report.warnings[0].problem


# --------------------------------------------------------------------------- bad input


def _one_line_error(root: Path, file: str, *fragments: str) -> None:
    with pytest.raises(RecordingFormatError) as info:
        open_dataset(root)
    message = str(info.value)
    assert "\n" not in message and file in message, message
    for fragment in fragments:
        assert fragment in message, message


@pytest.fixture
def small(tmp_path: Path) -> Path:
    full = make_trial("P01_T01", 1, "right", tag=4)
    n = full.meta.n_frames
    return _write(tmp_path / "bad", replace(full, rgb_timestamps=np.arange(n) / FPS))


def _rewrite(path: Path, edit) -> None:  # type: ignore[no-untyped-def]
    lines = path.read_text().splitlines()
    path.write_text("\n".join(edit(lines)) + "\n")


def test_timestamps_not_increasing(small: Path) -> None:
    file = small / "trials/P01_T01/rgb_timestamps.csv"
    _rewrite(file, lambda lines: [*lines[:10], "9,0.1", *lines[11:]])
    _one_line_error(small, "rgb_timestamps.csv", "line 11", "strictly increasing")


def test_timestamps_wrong_count(small: Path) -> None:
    file = small / "trials/P01_T01/rgb_timestamps.csv"
    _rewrite(file, lambda lines: lines[:-1])
    _one_line_error(small, "rgb_timestamps.csv", "449 timestamps", "n_frames = 450")


def test_timestamps_nan(small: Path) -> None:
    file = small / "trials/P01_T01/rgb_timestamps.csv"
    _rewrite(file, lambda lines: [*lines[:5], "4,nan", *lines[6:]])
    _one_line_error(small, "rgb_timestamps.csv", "line 6", "finite")


def test_timestamps_missing_file_and_version(small: Path) -> None:
    (small / "trials/P01_T01/rgb_timestamps.csv").unlink()
    _one_line_error(small, "rgb_timestamps.csv", "missing")
    dataset = small / "dataset.json"
    data = json.loads(dataset.read_text())
    dataset.write_text(json.dumps({**data, "format_version": 1}))
    _one_line_error(small, "trial.json", "format 1.1 trial", "dataset.json")


def test_depth_count_must_match_its_timestamps(tmp_path: Path) -> None:
    trial = _dropped_trial(burst=None)
    root = tmp_path / "depth"
    _write(root, trial)
    file = root / "trials/P01_T01/depth_timestamps.csv"
    _rewrite(file, lambda lines: lines[:-1])
    rec = open_dataset(root)
    with pytest.raises(RecordingFormatError, match="depth_timestamps.csv lists 749 timestamps"):
        rec.trials[0].read_depth([0])
    problems = [str(p) for p in check_dataset(root).problems]
    assert len(problems) == 1 and "depth" in problems[0], problems


@pytest.mark.parametrize(
    ("camera", "fragment"),
    [
        ({"distortion": {"model": "plumb_bob", "coefficients": [0.1]}}, "takes 5 coefficients"),
        ({"distortion": {"model": "fisheye9", "coefficients": []}}, "unknown distortion model"),
        ({"depth_registered": "yes"}, "true or false"),
        ({"depth_to_colour": [[1, 0, 0], [0, 1, 0], [0, 0, 1]]}, "4x4"),
    ],
)
def test_bad_camera_facts(small: Path, camera: dict, fragment: str) -> None:
    path = small / "dataset.json"
    data = json.loads(path.read_text())
    data["camera"].update(camera)
    path.write_text(json.dumps(data))
    _one_line_error(small, "dataset.json", fragment)
    path.write_text(json.dumps({**data, "format_version": 1}))
    _one_line_error(small, "dataset.json", "needs", "1.1")


def test_writer_refuses_bad_timestamps(tmp_path: Path) -> None:
    trial = make_trial("P01_T01", 1, "right", tag=5)
    n = trial.meta.n_frames
    good = np.arange(n) / FPS
    bad = {
        "strictly increasing": good[::-1].copy(),
        "float64": np.arange(n),
        "finite": np.where(np.arange(n) == 3, np.nan, good),
        f"[{n}]": good[:-1],
    }
    for fragment, times in bad.items():
        with pytest.raises(WalkIntentError, match=fragment.replace("[", r"\[")):
            write_trial(tmp_path, replace(trial, rgb_timestamps=times))
    with pytest.raises(WalkIntentError, match="need rgb_timestamps"):
        write_trial(tmp_path, replace(trial, depth_timestamps=good))
    assert not (tmp_path / "trials" / "P01_T01").exists()


def test_cli_data_check_prints_the_gaps(dropped: tuple[Path, TrialData]) -> None:
    from walkintent_cli.main import app

    result = CliRunner().invoke(app, ["data", "check", str(dropped[0]), "--quiet"])
    assert result.exit_code == 0, result.output
    assert "dropped" in result.output and "gaps at" in result.output


def test_online_downsample_by_time_is_the_same_selection() -> None:
    from walkintent.online.sources import downsample

    trial = _dropped_trial(seed=5)
    times = np.asarray(trial.rgb_timestamps)
    stream = [(np.array([i]), float(t)) for i, t in enumerate(times)]
    picked = [int(f[0][0]) for f in downsample(stream, FPS, by_time=True)]
    np.testing.assert_array_equal(picked, timestamp_selection(times, None, 15.0, TOL, BRIDGE).rgb)
    for tol, bridge in ((OLD_TOL, 0), (0.05, 1)):
        picked = [
            int(f[0][0])
            for f in downsample(stream, FPS, by_time=True, tolerance_s=tol, bridge_ticks=bridge)
        ]
        want = timestamp_selection(times, None, 15.0, tol, bridge).rgb
        np.testing.assert_array_equal(picked, want)
    plain = [int(f[0][0]) for f in downsample(stream, FPS)]
    np.testing.assert_array_equal(plain, np.arange(0, len(times), 2))


def test_data_summary_counts_the_gaps(tmp_path: Path) -> None:
    from walkintent.data.splits import Split
    from walkintent.data.summary import summarize

    root = tmp_path / "three"
    people = (Participant(1), Participant(2), Participant(3))
    write_dataset_info(root, DatasetInfo("ts", _camera(), (8, 0, 16, SIZE), people))
    for p in (1, 2, 3):
        trial = make_trial(f"P0{p}_T01", p, "right", tag=p)
        times = np.arange(trial.meta.n_frames) / FPS
        if p == 2:  # frames 100..104 missing: tick 51 has no frame within a period (bridged)
            times[100:] += 5 / FPS
        if p == 3:  # frames 100..109 missing: ticks 51..54 (a gap longer than the bridge)
            times[100:] += 10 / FPS
        write_trial(root, replace(trial, rgb_timestamps=times), rgb_format="png")
    result = summarize(open_dataset(root), Split((1,), (2,), (3,)))
    assert result["timestamps"] == {
        "trials": 3, "gaps": 2, "missing_ticks": 5, "bridged_gaps": 1, "filled_ticks": 1,
        "splitting_gaps": 1, "bridge_ticks": BRIDGE,
    }  # fmt: skip


def test_dataset_version_in_either_writing_order_and_fingerprint(tmp_path: Path) -> None:
    trial = make_trial("P01_T01", 1, "right", tag=6)
    stamped = replace(trial, rgb_timestamps=np.arange(trial.meta.n_frames) / FPS)
    root = tmp_path / "trials-first"
    write_trial(root, stamped, rgb_format="png")  # no dataset.json yet
    write_dataset_info(root, _info())
    assert json.loads((root / "dataset.json").read_text())["format_version"] == "1.1"
    loaded = open_dataset(root).trials[0]
    before = loaded.fingerprint()
    file = root / "trials/P01_T01/rgb_timestamps.csv"
    _rewrite(file, lambda lines: [*lines[:-1], f"{trial.meta.n_frames - 1},20.0"])
    assert open_dataset(root).trials[0].fingerprint() != before  # a re-timed trial re-prepares


def test_the_documented_writer_example_runs(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    import re

    text = (Path(__file__).resolve().parents[1] / "docs/data-format.md").read_text()
    blocks = re.findall(r"^<!-- tested -->\n```python\n(.*?)^```$", text, re.S | re.M)
    assert blocks
    monkeypatch.chdir(tmp_path)
    exec(compile("\n".join(blocks), "docs/data-format.md", "exec"), {})
    report = check_dataset(tmp_path / "my-walker-data")
    assert report.ok and report.timing[0].rgb_dropped == 15


def test_the_tolerance_is_a_config_key_that_reaches_preparation_and_the_simulation(
    dropped: tuple[Path, TrialData], tmp_path: Path
) -> None:
    """``data.timestamp_tolerance_s`` is validated with the config, the DataModules prepare
    with it, and a run's simulation selects its frames with the tolerance it trained with."""
    from walkintent.config import load_config, with_overrides
    from walkintent.data.datamodule import WalkIntentDataModule
    from walkintent.replay.run import _cache_options

    with pytest.raises(ConfigError, match="data.timestamp_tolerance_s"):
        with_overrides(load_config("approach2"), {"data.timestamp_tolerance_s": 0.07})
    with pytest.raises(ConfigError, match="data.bridge_ticks"):
        with_overrides(load_config("approach2"), {"data.bridge_ticks": -1})
    loose = 0.05
    config = with_overrides(
        load_config("approach2"), {"data.timestamp_tolerance_s": loose, "data.bridge_ticks": 0}
    )
    assert config["data"]["timestamp_tolerance_s"] == pytest.approx(loose)
    root, _ = dropped
    module = WalkIntentDataModule(root, cache_dir=tmp_path / "c", **{
        k: v for k, v in config["data"].items() if k not in ("cache_dir", "data_dir")
    })  # fmt: skip
    assert module.params.tolerance_s == pytest.approx(loose)
    assert module.params.bridge_ticks == 0
    cache_dir, params = _cache_options(config)
    assert params.tolerance_s == pytest.approx(loose) and params.bridge_ticks == 0
    trial = open_dataset(root).trials[0]
    assert trial.rgb_timestamps is not None
    tight = FrameCache(tmp_path / "t", PrepParams(bridge_ticks=0)).trial_frames(trial)
    wide = FrameCache(tmp_path / "w", params).trial_frames(trial)
    want, _, _, _ = _reference(trial.rgb_timestamps, trial.depth_timestamps, loose)
    np.testing.assert_array_equal(wide.camera_frames, want)
    assert len(wide.camera_frames) > len(tight.camera_frames)  # fewer ticks lost to the drops
    default = _cache_options(None)[1]  # a model file: the defaults
    assert default.tolerance_s is None and default.bridge_ticks == BRIDGE


def test_approach4_clips_never_span_a_gap(dropped: tuple[Path, TrialData], tmp_path: Path) -> None:
    """Approach 4's clips of a trial with drops: every window and every clip covers consecutive
    ticks only, and evaluation clips still give every gap-free window its loss exactly once."""
    from walkintent.data.clips import ClipDataset, ClipOptions, plan_clips

    root, _ = dropped
    trial = open_dataset(root).trials[0]
    entry = FrameCache(tmp_path / "cache").trial_frames(trial)
    assert entry.ticks is not None
    ticks = entry.ticks
    n_windows = sum(ticks[e] - ticks[e - 3] == 3 for e in range(3, len(ticks)))
    for cover in (False, True):
        options = ClipOptions(clip_len=12, stride=4, warmup=2, cover=cover)
        data = ClipDataset([trial], [entry], "dif", image_size=16, options=options)
        assert len(data) > 0
        for i in range(len(data)):
            ends = data.window_ends(i)
            length = int(data.clips[i, 2])
            real = ticks[ends[:length]]
            assert (np.diff(real) == 1).all(), f"clip {i} spans a gap: ticks {real}"
            assert (ticks[ends] - ticks[ends - 3] == 3).all()  # each window gap-free
        if cover:  # every gap-free window carries its loss exactly once
            assert int(data.loss_mask.sum()) == n_windows
        plan = plan_clips([trial], [entry.camera_frames], options)
        assert len(plan.window_ends[0]) == len(ticks) - 3  # without ticks: windows across gaps
    assert data.plan.window_ends[0].size == n_windows


def test_clips_windows_and_the_replay_bridge_the_same_gaps(tmp_path: Path) -> None:
    """One bridged gap (5 frames dropped: one tick without a frame within a period) and one
    that splits (10 frames: four ticks): the trial windows, approach 4's clips and the replay
    all run across the first and restart after the second."""
    from test_simulate_trials import contract, tiny_net

    from walkintent.data.clips import ClipDataset, ClipOptions
    from walkintent.online import StreamingDecoder
    from walkintent.replay.streaming import stream_trial

    full = make_trial("P01_T01", 1, "right", tag=3)
    n = full.meta.n_frames
    keep = np.setdiff1d(np.arange(n), [*range(100, 105), *range(300, 310)])
    times = np.arange(n) / FPS
    trial = replace(
        full, meta=replace(full.meta, n_frames=len(keep)), rgb=full.rgb[keep],
        depth=full.depth[keep], joy=full.joy[keep], vel=full.vel[keep], contacts=None,
        rgb_timestamps=times[keep],
    )  # fmt: skip
    loaded = open_dataset(_write(tmp_path / "d", trial)).trials[0]
    entry = FrameCache(tmp_path / "cache").trial_frames(loaded)
    assert entry.filled is not None and entry.ticks is not None
    assert entry.ticks[entry.filled].tolist() == [51]  # tick 51 holds the nearest frame
    splits = np.flatnonzero(np.diff(entry.ticks) > 1)
    assert entry.ticks[splits + 1].tolist() == [155]  # the only jump: ticks 151..154 missing
    windows = TrialWindowDataset(loaded, entry, "dif", image_size=16)
    assert len(windows) == len(entry.ticks) - 3 - 3  # only the 3 windows across the split go
    across = [e for e in windows.ends if entry.ticks[e - 3] <= 51 <= entry.ticks[e]]
    assert len(across) == 4  # the bridged tick is in four windows
    options = ClipOptions(clip_len=12, stride=4, warmup=2, cover=True)
    clips = ClipDataset([loaded], [entry], "dif", image_size=16, options=options)
    assert clips.plan.window_ends[0].tolist() == windows.ends.tolist()
    assert int(clips.loss_mask.sum()) == len(windows)
    assert any(  # a clip runs across the bridged gap, none across the splitting one
        entry.ticks[clips.window_ends(i)[0]] < 51 < entry.ticks[clips.window_ends(i)[-1]]
        for i in range(len(clips))
    )
    for i in range(len(clips)):
        real = entry.ticks[clips.window_ends(i)[: int(clips.clips[i, 2])]]
        assert (np.diff(real) == 1).all()
    result = stream_trial(StreamingDecoder(tiny_net(), contract()), windows)
    np.testing.assert_allclose(result.times_s, windows.times_s)  # one decision per window
