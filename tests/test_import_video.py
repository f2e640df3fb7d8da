"""``walkintent import video``: an RGB video, a depth array and a labels CSV per trial."""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import pytest
from typer.testing import CliRunner
from walkintent_cli.main import app

from walkintent.data.format import open_dataset

runner = CliRunner()
N, SIZE = 30, 32

MAP = """\
name: video-lab
depth: {{scale_mm: 0.5}}
camera: {{fps: 30, intrinsics: [28.0, 29.0, 15.5, 16.5]{extra_camera}}}
labels: {{file: '{{stem}}_labels.csv'}}
video: {{depth: '{{stem}}_depth.npz'{timestamps}}}
trials:
  pattern: '^P(?P<participant>\\d+)_(?P<turn>right|left)_(?P<radius>wide|tight)_{speed}'
""".replace("{speed}", "(?P<speed_mps>[0-9.]+)")


def _write_trial(folder: Path, name: str, n: int = N) -> tuple[np.ndarray, np.ndarray]:
    """A video whose frame i is one flat colour (so the codec keeps it), depth, labels."""
    levels = (np.arange(n) * 8 % 256).astype(np.uint8)
    rgb = np.zeros((n, SIZE, SIZE, 3), np.uint8)
    rgb[..., 0], rgb[..., 1], rgb[..., 2] = levels[:, None, None], 100, 255 - levels[:, None, None]
    writer = cv2.VideoWriter(
        str(folder / f"{name}.mp4"), cv2.VideoWriter_fourcc(*"mp4v"), 30.0, (SIZE, SIZE)
    )
    for frame in rgb:
        writer.write(np.ascontiguousarray(frame[..., ::-1]))
    writer.release()
    depth = np.random.default_rng(0).integers(1000, 5000, (n, SIZE, SIZE), dtype=np.uint16)
    np.savez_compressed(folder / f"{name}_depth.npz", depth=depth)
    (folder / f"{name}_labels.csv").write_text(
        "time_s,joy,vel\n0.0,stop,stop\n0.2,walk,stop\n0.3,walk,walk\n0.6,turn_right,walk\n"
        "0.7,turn_right,turn_right\n"
    )
    return rgb, depth


def _map(folder: Path, extra_camera: str = "", timestamps: str = "") -> Path:
    path = folder / "video.yaml"
    path.write_text(MAP.format(extra_camera=extra_camera, timestamps=timestamps))
    return path


def _run(*args: str):  # type: ignore[no-untyped-def]
    return runner.invoke(app, ["import", "video", *args, "--quiet"], env={"COLUMNS": "250"})


def test_video_imports_frames_depth_labels_and_metadata(tmp_path: Path) -> None:
    rgb, depth = _write_trial(tmp_path, "P07_left_tight_1.0")
    out = tmp_path / "data"
    result = _run(str(tmp_path / "P07_left_tight_1.0.mp4"), str(out), "--map", str(_map(tmp_path)))
    assert result.exit_code == 0, result.output
    assert "P07_left_tight_1.0" in result.output
    data = open_dataset(out)
    cam = data.info.camera
    assert (cam.fx, cam.fy, cam.cx, cam.cy, cam.fps, cam.depth_scale_mm) == (
        28.0,
        29.0,
        15.5,
        16.5,
        30.0,
        0.5,
    )
    (trial,) = data.trials
    meta = trial.meta
    assert (meta.participant, meta.circuit.turn, meta.circuit.radius, meta.speed_mps) == (
        7,
        "left",
        "tight",
        1.0,
    )
    assert meta.n_frames == N
    got = trial.read_rgb().astype(int)
    assert np.abs(got - rgb.astype(int)).mean() < 8  # MP4 in, MP4 out: lossy but close
    np.testing.assert_array_equal(trial.read_depth_stream(), depth)
    np.testing.assert_allclose(trial.rgb_timestamps, np.arange(N) / 30.0, atol=1e-9)
    t = np.arange(N) / 30.0 + 1e-9
    joy = np.select([t >= 0.6, t >= 0.2], [2, 1], 0)
    vel = np.select([t >= 0.7, t >= 0.3], [2, 1], 0)
    np.testing.assert_array_equal(trial.joy, joy)
    np.testing.assert_array_equal(trial.vel, vel)


def test_video_timestamps_file_and_resize(tmp_path: Path) -> None:
    _write_trial(tmp_path, "P01_right_wide_0.5")
    times = np.arange(N) / 30.0
    times[15:] += 2 / 30.0  # two frames lost after frame 14
    (tmp_path / "P01_right_wide_0.5_times.csv").write_text(
        "time_s\n" + "".join(f"{v:.6f}\n" for v in times)
    )
    imap = _map(tmp_path, ", size: [16, 16]", ", timestamps: '{stem}_times.csv'")
    out = tmp_path / "data"
    result = runner.invoke(
        app,
        [
            "import",
            "video",
            str(tmp_path / "P01_right_wide_0.5.mp4"),
            str(out),
            "--map",
            str(imap),
            "--json",
        ],
    )
    assert result.exit_code == 0, result.output
    (row,) = json.loads(result.output)["trials"]
    assert (row["dropped"], row["gaps"], row["frames"]) == (2, 1, N)
    data = open_dataset(out)
    assert (data.info.camera.fx, data.info.camera.cy) == (14.0, 8.25)  # the lens, halved
    (trial,) = data.trials
    assert trial.read_depth_stream().shape == (N, 16, 16)
    np.testing.assert_allclose(trial.rgb_timestamps, times, atol=1e-6)


@pytest.mark.parametrize(
    ("break_it", "needles"),
    [
        (lambda d, n: (d / f"{n}_depth.npz").unlink(), ("_depth.npz", "video.depth")),
        (
            lambda d, n: (d / f"{n}_labels.csv").write_text("time_s,joy,vel\n0,stop,run\n"),
            ("_labels.csv", "line 2", "'run'"),
        ),
        (
            lambda d, n: np.savez(d / f"{n}_depth.npz", depth=np.zeros((3, SIZE, SIZE), np.uint16)),
            ("_depth.npz", "3 depth frames"),
        ),
        (
            lambda d, n: (d / f"{n}_labels.csv").write_text("time_s,joy,vel\n0,walk,walk\n"),
            ("JOY labels never change",),
        ),
    ],
    ids=["no-depth", "bad-label", "frame-count", "constant-labels"],
)
def test_bad_video_input_is_one_line(tmp_path: Path, break_it, needles) -> None:  # type: ignore[no-untyped-def]
    name = "P01_right_wide_0.5"
    _write_trial(tmp_path, name, n=12)
    break_it(tmp_path, name)
    result = _run(str(tmp_path / f"{name}.mp4"), str(tmp_path / "o"), "--map", str(_map(tmp_path)))
    assert result.exit_code != 0
    lines = result.output.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error:"), result.output
    for needle in needles:
        assert needle in lines[0], lines[0]
