"""``walkintent import bag``: small ROS 1 / ROS 2 bags written with rosbags, imported back.

Every field is checked against what the test wrote: frames, depth, per-frame timestamps, the
camera's intrinsics and distortion, JOY/VEL labels, metadata, foot contacts; a synthetic trial
survives the round trip to the same prepared windows; dropped frames are found; and each kind
of bad input is one line naming the bag and the topic.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from bagmaker import TOPICS, content, stamps, write_bag, write_map
from typer.testing import CliRunner
from walkintent_cli.main import app

from walkintent.data.format import TrialRecording, open_dataset
from walkintent.importers.mapping import load_map, shipped_maps

runner = CliRunner()


def _import(*args: str) -> object:
    # a wide terminal, so that the summary table is not cut
    return runner.invoke(app, ["import", "bag", *args, "--quiet"], env={"COLUMNS": "250"})


def _one_line_error(result, *needles: str) -> str:  # type: ignore[no-untyped-def]
    assert result.exit_code != 0, result.output
    assert result.exception is None or isinstance(result.exception, SystemExit), result.exception
    lines = result.output.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error:"), result.output
    for needle in needles:
        assert needle in lines[0], lines[0]
    return lines[0]


@pytest.mark.parametrize(
    ("ros", "storage", "name"),
    [(1, "", "P01_T01.bag"), (2, "sqlite3", "P01_T01"), (2, "mcap", "P01_T01")],
    ids=["ros1", "ros2-sqlite3", "ros2-mcap"],
)
def test_bag_imports_every_field(tmp_path: Path, ros: int, storage: str, name: str) -> None:
    c = content(n=36)
    bag = write_bag(tmp_path / name, c, ros=ros, storage=storage)
    contacts = tmp_path / "P01_T01_contacts.csv"
    contacts.write_text(
        "time_s,foot,event\n0.1,left,heel_strike\n0.5,right,toe_off\n9,left,toe_off\n"
    )
    imap = write_map(tmp_path / "map.yaml", extra="contacts: {pattern: '{stem}_contacts.csv'}\n")
    out = tmp_path / "data"
    result = _import(str(bag), str(out), "--map", str(imap), "--rgb-format", "png")
    assert result.exit_code == 0, result.output

    data = open_dataset(out)
    cam = data.info.camera
    assert (cam.width, cam.height, cam.fps) == (32, 32, 30.0)
    assert (cam.fx, cam.fy, cam.cx, cam.cy) == (c.fx, c.fx, c.cx, c.cx)
    assert cam.depth_scale_mm == 1.0 and cam.depth_registered
    assert cam.distortion is not None and cam.distortion.model == "plumb_bob"
    np.testing.assert_allclose(cam.distortion.coefficients, c.distortion)
    assert data.info.crop_roi == (0, 0, 32, 32)
    (trial,) = data.trials
    meta = trial.meta
    assert (meta.trial_id, meta.participant, meta.circuit.turn, meta.circuit.radius) == (
        "P01_T01",
        1,
        "right",
        "wide",
    )
    assert (meta.speed_mps, meta.light, meta.n_frames, meta.sync_frame) == (0.7, "indoor", 36, 0)
    np.testing.assert_array_equal(trial.read_rgb(), c.rgb)
    np.testing.assert_array_equal(trial.read_depth_stream(), c.depth)
    np.testing.assert_allclose(trial.rgb_timestamps, (c.rgb_t - c.rgb_t[0]) / 1e9, atol=1e-9)
    np.testing.assert_allclose(trial.depth_timestamps, (c.depth_t - c.rgb_t[0]) / 1e9, atol=1e-9)
    np.testing.assert_array_equal(trial.joy, c.joy)
    np.testing.assert_array_equal(trial.vel, c.vel)
    assert [(x.time_s, x.foot, x.event) for x in trial.contacts or []] == [
        (0.1, "left", "heel_strike"),
        (0.5, "right", "toe_off"),
    ]  # the contact at 9 s lies after the trial and is left out (the summary says so)
    assert "P01_T01" in result.output and "(+1 outside)" in result.output


def _imported_png_trial(bag: Path, tmp_path: Path) -> TrialRecording:
    """The one trial of ``bag`` imported with the default map and PNG colour frames."""
    out = tmp_path / "data"
    result = _import(
        str(bag), str(out), "--map", str(write_map(tmp_path / "m.yaml")), "--rgb-format", "png"
    )
    assert result.exit_code == 0, result.output
    (trial,) = open_dataset(out).trials
    return trial


@pytest.mark.parametrize(
    ("bag_name", "ros", "colour_encoding", "depth_encoding", "velocity_type"),
    [
        ("a.bag", 1, "bgr8", "32FC1", "geometry_msgs/msg/TwistStamped"),  # float metres
        ("b", 2, "png", "compressedDepth", "nav_msgs/msg/Odometry"),  # PNG is lossless
    ],
)
def test_encodings_and_velocity_types(
    tmp_path: Path,
    bag_name: str,
    ros: int,
    colour_encoding: str,
    depth_encoding: str,
    velocity_type: str,
) -> None:
    c = content(
        n=24,
        colour_encoding=colour_encoding,
        depth_encoding=depth_encoding,
        velocity_type=velocity_type,
    )
    expected_depth = c.depth
    if depth_encoding == "32FC1":
        metres = c.depth.astype(np.float32) / 1000.0
        metres[0, 0, 0] = np.nan  # no reading: depth 0
        c.depth = metres
        expected_depth = np.nan_to_num(np.rint(metres.astype(np.float64) * 1000), nan=0)
        expected_depth = expected_depth.astype(np.uint16)
    trial = _imported_png_trial(write_bag(tmp_path / bag_name, c, ros=ros), tmp_path)
    np.testing.assert_array_equal(trial.read_rgb(), c.rgb)
    np.testing.assert_array_equal(trial.read_depth_stream(), expected_depth)
    np.testing.assert_array_equal(trial.vel, c.vel)
    np.testing.assert_array_equal(trial.joy, c.joy)


def test_print_topics_lists_types_counts_and_rates(tmp_path: Path) -> None:
    bag = write_bag(tmp_path / "a.bag", content(n=31), ros=1)
    result = runner.invoke(app, ["import", "bag", str(bag), "--print-topics", "--json"])
    assert result.exit_code == 0, result.output
    rows = {r["topic"]: r for r in json.loads(result.output)}
    colour = rows[TOPICS["colour"]]
    assert colour["msgtype"] == "sensor_msgs/msg/Image" and colour["count"] == 31
    assert colour["rate_hz"] == pytest.approx(30.0, rel=1e-6)
    assert (
        rows[TOPICS["camera_info"]]["count"] == 1 and rows[TOPICS["camera_info"]]["rate_hz"] is None
    )
    table = runner.invoke(app, ["import", "bag", str(bag), "--print-topics"])
    assert (
        table.exit_code == 0 and "sensor_msgs/msg/Joy" in table.output and "30.00" in table.output
    )


def test_dropped_frames_keep_their_timestamps_and_are_reported(tmp_path: Path) -> None:
    n = 120
    c = content(n=n, seed=3)
    rng = np.random.default_rng(7)
    gone = np.sort(rng.choice(np.arange(1, n - 1), size=n // 20, replace=False))  # 5 %
    keep = np.setdiff1d(np.arange(n), gone)
    c.rgb, c.rgb_t, c.joy, c.vel = c.rgb[keep], c.rgb_t[keep], c.joy[keep], c.vel[keep]
    bag = write_bag(tmp_path / "a.bag", c, ros=1)
    out = tmp_path / "data"
    result = runner.invoke(
        app,
        [
            "import",
            "bag",
            str(bag),
            str(out),
            "--map",
            str(write_map(tmp_path / "m.yaml")),
            "--json",
            "--rgb-format",
            "png",
        ],
    )
    assert result.exit_code == 0, result.output
    (row,) = json.loads(result.output)["trials"]
    runs = np.split(gone, np.flatnonzero(np.diff(gone) > 1) + 1)
    assert row["dropped"] == len(gone) and row["gaps"] == len(runs)
    assert row["frames"] == len(keep) and row["unmatched"] == 0
    (trial,) = open_dataset(out).trials
    np.testing.assert_allclose(trial.rgb_timestamps, keep / 30.0, atol=1e-6)
    np.testing.assert_array_equal(trial.read_rgb(), c.rgb)
    # depth kept only where colour is: each written depth frame is its colour frame's
    np.testing.assert_array_equal(trial.read_depth_stream(), c.depth[keep])
    # 15 Hz by timestamp: every tick keeps a frame (a dropped tick frame's neighbour, 1/30 s
    # away, stands in), each frame serves one tick, and each is the nearest one within a period
    from walkintent.data.cache import PrepParams

    selection = PrepParams().frames(trial)
    ticks = np.arange(0, keep[-1] / 30.0 + 1 / 60, 1 / 15)
    assert not selection.splitting_gaps and len(selection.ticks) == len(ticks)
    chosen = np.asarray(selection.rgb)
    assert len(set(chosen.tolist())) == len(chosen)
    far = np.abs(trial.rgb_timestamps[chosen] - ticks[selection.ticks])
    filled = np.zeros(len(chosen), bool) if selection.filled is None else selection.filled
    assert (far[~filled] <= 1 / 30 + 1e-6).all()
    own = np.isin(np.arange(0, keep[-1] + 1, 2), keep)  # ticks whose own frame was recorded
    np.testing.assert_array_equal(far[own] <= 1e-6, True)


def test_round_trip_of_a_synthetic_trial_prepares_the_same_windows(tmp_path: Path) -> None:
    from bagmaker import BagContent

    from walkintent.data.cache import FrameCache
    from walkintent.data.schema import DatasetInfo
    from walkintent.data.writer import write_dataset_info, write_trial
    from walkintent.synthetic.camera import crop_roi, make_camera
    from walkintent.synthetic.circuits import schedule
    from walkintent.synthetic.generator import synthesize_trial
    from walkintent.synthetic.participants import sample_participants

    camera = make_camera(32)
    (person,) = sample_participants(1, 5)
    spec = schedule(person.info.id, 1, 5)[0]
    trial = synthesize_trial(person, spec, camera, [5, person.info.id, spec.index])
    original = tmp_path / "original"
    write_dataset_info(original, DatasetInfo("orig", camera, crop_roi(32), (person.info,)))
    write_trial(original, trial, rgb_format="png", fps=camera.fps)

    n = trial.meta.n_frames
    t = stamps(n)
    c = BagContent(
        rgb=trial.rgb,
        depth=trial.depth,
        rgb_t=t,
        depth_t=t + 1_000_000,
        joy=trial.joy,
        vel=trial.vel,
        fx=camera.fx,
        cx=camera.cx,
        distortion=(0.0,) * 5,
    )
    circuit = spec.circuit
    name = f"P{person.info.id:02d}_{circuit.turn}_{circuit.radius}_{spec.speed_mps}_{spec.light}"
    bag = write_bag(tmp_path / f"{name}.bag", c, ros=1)
    sync_s = trial.meta.sync_frame / camera.fps
    rows = "".join(f"{x.time_s + sync_s:.4f},{x.foot},{x.event}\n" for x in trial.contacts or [])
    (tmp_path / f"{name}_contacts.csv").write_text("time_s,foot,event\n" + rows)
    imap = write_map(
        tmp_path / "m.yaml",
        extra="contacts: {pattern: '{stem}_contacts.csv'}\n"
        f"camera: {{fps: 30, crop_roi: {list(crop_roi(32))}}}\n",
    )
    text = (tmp_path / "m.yaml").read_text().replace("camera:\n  fps: 30\n", "")
    text = text.replace(
        "  defaults: {participant: 1, turn: right, radius: wide, speed_mps: 0.7, light: indoor}",
        "  pattern: '^P(?P<participant>\\d+)_(?P<turn>right|left)_(?P<radius>wide|tight)_"
        "(?P<speed_mps>[0-9.]+)_(?P<light>\\w+)'\n  defaults: {}",
    )
    imap.write_text(text)
    out = tmp_path / "imported"
    result = _import(str(bag), str(out), "--map", str(imap), "--rgb-format", "png")
    assert result.exit_code == 0, result.output

    (a,), (b,) = open_dataset(original).trials, open_dataset(out).trials
    assert (b.meta.participant, b.meta.circuit, b.meta.speed_mps, b.meta.light) == (
        a.meta.participant,
        a.meta.circuit,
        a.meta.speed_mps,
        a.meta.light,
    )
    np.testing.assert_array_equal(b.joy, a.joy)
    np.testing.assert_array_equal(b.vel, a.vel)
    assert len(b.contacts or []) == len(a.contacts or [])
    np.testing.assert_array_equal(b.contact_frames(), a.contact_frames())
    assert open_dataset(out).info.crop_roi == open_dataset(original).info.crop_roi
    for position in range(4):
        sa = FrameCache(tmp_path / "cache-a").sequences(a, position)
        sb = FrameCache(tmp_path / "cache-b").sequences(b, position)
        assert sa.shape == sb.shape and sa.shape[0] > 0
        np.testing.assert_array_equal(sb.labels, sa.labels)
        np.testing.assert_array_equal(sb.camera_frames, sa.camera_frames)
        np.testing.assert_array_equal(np.load(sb.frames_path), np.load(sa.frames_path))


SDK = {
    "colour": "/device_0/sensor_1/Color_0/image/data",
    "depth": "/device_0/sensor_0/Depth_0/image/data",
    "camera_info": "/device_0/sensor_1/Color_0/info/camera_info",
}
UNITS = "/device_0/sensor_0/option/Depth Units/value"


def test_sdk_bag_depth_units_labels_file_and_trials_csv_cutting(tmp_path: Path) -> None:
    """A RealSense SDK-style bag: its topic names (the shipped realsense_sdk map), the depth
    scale from the SDK's Depth Units option, labels from a CSV, cut into two trials by CSV."""
    c = content(n=60, topics=dict(SDK), depth_encoding="mono16")
    c.extra = [(UNITS, "std_msgs/msg/Float32", 0.0001)]  # 0.1 mm per unit (a D405)
    bag = write_bag(tmp_path / "session1.bag", c, ros=1)
    # label changes, seconds after the first colour frame
    (tmp_path / "session1_labels.csv").write_text(
        "time_s,joy,vel\n0,stop,stop\n0.3,walk,stop\n0.4,walk,walk\n1.0,stop,walk\n"
        "1.1,stop,stop\n1.4,turn_left,turn_left\n1.7,stop,stop\n"
    )
    (tmp_path / "trials.csv").write_text(
        "source,trial_id,participant,turn,radius,speed_mps,light,start_s,end_s\n"
        "session1.bag,P04_A,4,left,tight,0.5,sunlight,0,0.95\n"
        "session1.bag,P04_B,4,left,tight,1.0,,1.0,1.9667\n"
    )
    (tmp_path / "participants.csv").write_text("id,sex,age,mass_kg,height_cm\n4,F,31,60,165\n")
    text = Path(str(load_map("realsense_sdk").path)).name  # the shipped map, edited as a user would
    from importlib.resources import files

    shipped = (files("walkintent.importers") / "maps" / text).read_text()
    imap = tmp_path / "sdk.yaml"
    imap.write_text(
        shipped.replace("  pattern:", "  csv: trials.csv\n  #pattern:")
        + "participants: participants.csv\n"
    )
    out = tmp_path / "data"
    result = runner.invoke(
        app,
        ["import", "bag", str(bag), str(out), "--map", str(imap), "--json", "--rgb-format", "png"],
    )
    assert result.exit_code == 0, result.output
    rows = {r["trial_id"]: r for r in json.loads(result.output)["trials"]}
    data = open_dataset(out)
    assert data.info.camera.depth_scale_mm == pytest.approx(0.1)
    assert data.info.participants[0].sex == "F"
    a, b = data.trials
    assert (a.meta.trial_id, a.meta.n_frames, a.meta.light, b.meta.speed_mps) == (
        "P04_A",
        29,
        "sunlight",
        1.0,
    )
    assert b.meta.n_frames == 30 and rows["P04_B"]["frames"] == 30
    np.testing.assert_array_equal(a.read_rgb(), c.rgb[:29])
    np.testing.assert_array_equal(a.read_depth_stream(), c.depth[:29])
    np.testing.assert_array_equal(b.read_depth_stream(), c.depth[30:])
    np.testing.assert_allclose(b.rgb_timestamps, np.arange(30) / 30.0, atol=1e-6)
    t = np.arange(60) / 30.0
    joy = np.where((t >= 0.3 - 1e-9) & (t < 1.0 - 1e-9), 1, 0)
    joy[(t >= 1.4 - 1e-9) & (t < 1.7 - 1e-9)] = 3
    np.testing.assert_array_equal(np.concatenate([a.joy, b.joy]), np.delete(joy, 29))
    assert rows["P04_A"]["joy"] == {"stop": 9, "walk": 20, "turn_right": 0, "turn_left": 0}


def test_depth_registered_by_extrinsics_and_resized(tmp_path: Path) -> None:
    """A 16x16 depth camera shifted 0.1 m sideways: its pixels land on the colour camera's
    where the pinhole model says, nearest first; then both are resized to 16x16."""
    from walkintent.importers.recording import Intrinsics
    from walkintent.importers.register import register_depth

    lens_d = Intrinsics(16, 16, 15.0, 15.0, 8.0, 8.0)
    lens_c = Intrinsics(32, 32, 30.0, 30.0, 16.0, 16.0)
    depth = np.zeros((16, 16), np.uint16)
    depth[8, 8] = 2000  # 2 m straight ahead of the depth camera
    depth[4, 4] = 1000
    out = register_depth(depth, lens_d, lens_c, np.eye(3).ravel(), (0.1, 0.0, 0.0), 1.0)
    assert out.shape == (32, 32)
    u = round(30.0 * 0.1 / 2.0 + 16.0)  # X_c = 0.1 m at 2 m
    assert out[16, u] == 2000
    x, y = (4 - 8) / 15 * 1.0 + 0.1, (4 - 8) / 15 * 1.0
    assert out[round(30 * y + 16), round(30 * x + 16)] == 1000
    assert np.count_nonzero(out) == 2
    two = np.zeros((16, 16), np.uint16)
    two[8, 8], two[8, 9] = 3000, 1500  # both fall on one colour pixel at 0 shift: nearest wins
    folded = register_depth(two, lens_d, Intrinsics(8, 8, 7.5, 7.5, 4.0, 4.0), None, None, 1.0)
    assert folded.max() == 1500


def test_bag_with_unaligned_depth_is_registered_then_resized(tmp_path: Path) -> None:
    """Depth from a 16x16 depth camera with the colour camera's field of view: registered to
    the 32x32 colour frames (each depth pixel on colour pixel (2u, 2v)), then both resized to
    16x16, which gives back the depth as recorded; the intrinsics are scaled."""
    c = content(n=12)
    c.depth = c.depth[:, ::2, ::2].copy()
    c.depth_lens = (15.0, 8.0)
    c.topics["depth"] = "/camera/depth/image_rect_raw"
    c.topics["depth_camera_info"] = "/camera/depth/camera_info"
    bag = write_bag(tmp_path / "a.bag", c, ros=1)
    imap = write_map(tmp_path / "m.yaml", depth="/camera/depth/image_rect_raw")
    text = imap.read_text().replace(
        "  scale_mm: 1.0\n",
        "  scale_mm: 1.0\n  registration: extrinsics\n  rotation: [1, 0, 0, 0, 1, 0, 0, 0, 1]\n"
        "  translation_m: [0, 0, 0]\n",
    )
    text = text.replace("  fps: 30\n", "  fps: 30\n  size: [16, 16]\n")
    imap.write_text(
        text.replace("topics:\n", "topics:\n  depth_camera_info: /camera/depth/camera_info\n")
    )
    out = tmp_path / "data"
    result = _import(str(bag), str(out), "--map", str(imap), "--rgb-format", "png")
    assert result.exit_code == 0, result.output
    data = open_dataset(out)
    assert (data.info.camera.width, data.info.camera.fx, data.info.camera.cx) == (16, 15.0, 8.0)
    (trial,) = data.trials
    np.testing.assert_array_equal(trial.read_depth_stream(), c.depth)
    assert trial.read_rgb().shape == (12, 16, 16, 3)


# --------------------------------------------------------------------------- bad input


def test_missing_topic_is_one_line_naming_bag_and_topic(tmp_path: Path) -> None:
    bag = write_bag(tmp_path / "a.bag", content(n=12), ros=1)
    imap = write_map(tmp_path / "m.yaml", joystick="/teleop/joy")
    line = _one_line_error(
        _import(str(bag), str(tmp_path / "o"), "--map", str(imap)), "a.bag", "/teleop/joy"
    )
    assert "not in the bag" in line


def test_depth_without_scale_is_an_error(tmp_path: Path) -> None:
    bag = write_bag(tmp_path / "a.bag", content(n=12), ros=1)
    imap = write_map(tmp_path / "m.yaml")
    imap.write_text(imap.read_text().replace("  scale_mm: 1.0\n", "  registration: aligned\n"))
    line = _one_line_error(
        _import(str(bag), str(tmp_path / "o"), "--map", str(imap)), "a.bag", TOPICS["depth"]
    )
    assert "depth.scale_mm" in line


@pytest.mark.parametrize(("ros", "storage"), [(1, ""), (2, "sqlite3"), (2, "mcap")])
def test_truncated_bag_is_an_error(tmp_path: Path, ros: int, storage: str) -> None:
    bag = write_bag(
        tmp_path / ("a.bag" if ros == 1 else "a"), content(n=12), ros=ros, storage=storage
    )
    data = bag if ros == 1 else next(p for p in bag.iterdir() if p.suffix in (".db3", ".mcap"))
    raw = data.read_bytes()
    data.write_bytes(raw[: len(raw) // 2])
    imap = str(write_map(tmp_path / "m.yaml"))
    for source in {bag, data}:  # the bag folder, or its storage file alone
        result = _import(str(source), str(tmp_path / "o"), "--map", imap, "--force")
        assert "cannot be read" in _one_line_error(result, str(source))


def test_unknown_message_type_is_an_error(tmp_path: Path) -> None:
    c = content(n=12)
    c.extra = [("/camera/status", "std_msgs/msg/String", "ok")]
    bag = write_bag(tmp_path / "a.bag", c, ros=1)
    imap = write_map(tmp_path / "m.yaml", velocity="/camera/status")
    line = _one_line_error(
        _import(str(bag), str(tmp_path / "o"), "--map", str(imap)), "a.bag", "/camera/status"
    )
    assert "std_msgs/msg/String is not supported for velocity" in line


def test_labels_that_never_change_are_an_error(tmp_path: Path) -> None:
    c = content(n=12)
    c.joy[:] = 0
    bag = write_bag(tmp_path / "P02", c, ros=2)
    line = _one_line_error(
        _import(str(bag), str(tmp_path / "o"), "--map", str(write_map(tmp_path / "m.yaml"))),
        str(bag),
        "/joy",
    )
    assert "JOY labels never change" in line and "labels.joy" in line


def test_non_empty_out_dir_needs_force(tmp_path: Path) -> None:
    bag = write_bag(tmp_path / "a.bag", content(n=12), ros=1)
    imap = str(write_map(tmp_path / "m.yaml"))
    out = tmp_path / "o"
    out.mkdir()
    (out / "keep.txt").write_text("x")
    _one_line_error(_import(str(bag), str(out), "--map", imap), "not empty", "--force")
    assert (out / "keep.txt").exists()
    result = _import(str(bag), str(out), "--map", imap, "--force")
    assert result.exit_code == 0, result.output
    assert not (out / "keep.txt").exists() and (out / "dataset.json").is_file()


def test_a_bag_as_out_dir_is_refused(tmp_path: Path) -> None:
    """``import bag a.bag b.bag`` (OUT_DIR forgotten) must never empty b.bag, even with --force."""
    a = write_bag(tmp_path / "a.bag", content(n=8), ros=1)
    b = write_bag(tmp_path / "b", content(n=8), ros=2)
    imap = str(write_map(tmp_path / "m.yaml"))
    for out in (tmp_path / "a.bag", b):
        line = _one_line_error(_import(str(a), str(out), "--map", imap, "--force"), str(out))
        assert "is a recording, not an output folder" in line
    assert (b / "metadata.yaml").is_file() and a.stat().st_size > 0


@pytest.mark.parametrize(
    ("yaml_text", "key"),
    [
        ("depth: {scale_mm: '1e-3x'}\n", "depth.scale_mm"),
        ("labels: {joy: {dead_zone: 1.5}}\n", "labels.joy.dead_zone"),
        ("topics: {color: /c}\n", "topics.color"),
        ("camera: {fps: 25}\n", "camera.fps"),
        ("trials: {pattern: '(?P<who>x)'}\n", "trials.pattern"),
    ],
)
def test_bad_map_is_one_line_naming_file_and_key(tmp_path: Path, yaml_text: str, key: str) -> None:
    bag = write_bag(tmp_path / "a.bag", content(n=8), ros=1)
    imap = tmp_path / "bad.yaml"
    imap.write_text(yaml_text)
    _one_line_error(_import(str(bag), str(tmp_path / "o"), "--map", str(imap)), "bad.yaml", key)
    assert not (tmp_path / "o").exists()  # nothing written before the map is valid


def test_map_reads_exponents_as_floats(tmp_path: Path) -> None:
    path = tmp_path / "m.yaml"
    path.write_text("depth: {scale_mm: 1e-1}\n")
    assert load_map(path).depth.scale_mm == pytest.approx(0.1)


def test_default_map_is_the_realsense_ros_wrapper(tmp_path: Path) -> None:
    """No --map: the shipped realsense_ros map (its topic names, metadata from the file name)."""
    c = content(n=20)
    bag = write_bag(tmp_path / "P05_left_tight_1.0_indoor.bag", c, ros=1)
    out = tmp_path / "data"
    result = _import(str(bag), str(out))
    assert result.exit_code == 0, result.output
    (trial,) = open_dataset(out).trials
    meta = trial.meta
    assert (meta.participant, meta.circuit.turn, meta.circuit.radius, meta.speed_mps) == (
        5,
        "left",
        "tight",
        1.0,
    )
    assert meta.light == "indoor" and meta.n_frames == 20
    np.testing.assert_array_equal(trial.joy, c.joy)
    np.testing.assert_array_equal(trial.vel, c.vel)


def test_shipped_maps_load() -> None:
    assert {"realsense_ros", "realsense_sdk"} <= set(shipped_maps())
    ros = load_map("realsense_ros")
    assert ros.topics.depth == "/camera/aligned_depth_to_color/image_raw"
    assert ros.depth.scale_mm == 1.0
    sdk = load_map("realsense_sdk")
    assert sdk.depth.scale_mm is None and sdk.topics.depth_units is not None


def test_a_topic_whose_frame_size_changes_is_refused() -> None:
    """Colour and depth frames of one topic share one size: the first frame's."""
    from walkintent.importers.bags import _Frames

    frames = _Frames([], [])
    frames.append(np.zeros((4, 6), np.uint16), 1)
    frames.append(np.zeros((4, 6), np.uint16), 2)
    changed = r"frame sizes change within the bag \(\(6, 4\) then \(8, 4\)\)"
    with pytest.raises(ValueError, match=changed):
        frames.append(np.zeros((4, 8), np.uint16), 3)
    assert frames.t == [1, 2] and len(frames.frames) == 2
