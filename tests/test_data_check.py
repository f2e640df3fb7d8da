"""``walkintent data check``: every frame read, every problem reported with its file."""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import pytest
from conftest import CAMERA, SIZE, make_trial
from typer.testing import CliRunner
from walkintent_cli.main import app

from walkintent.data.check import MAX_FRAME_PROBLEMS, check_dataset
from walkintent.data.frames import write_npz_array
from walkintent.data.schema import DatasetInfo, Participant
from walkintent.data.writer import write_dataset_info, write_trial
from walkintent.errors import RecordingFormatError

N = 30  # camera frames per trial (5 phases of 6)
#: (trial id, participant, rgb format, depth format)
TRIALS = (("P01_T01", 1, "png", "npz"), ("P01_T02", 1, "mp4", "png"), ("P02_T01", 2, "png", "npz"))


def _dataset(root: Path) -> Path:
    people = (Participant(1), Participant(2))
    write_dataset_info(root, DatasetInfo("tiny", CAMERA, (8, 0, 16, SIZE), people))
    for tag, (trial_id, participant, rgb, depth) in enumerate(TRIALS):
        trial = make_trial(trial_id, participant, "right", tag, seg=(6,) * 5)
        if tag == 0:
            trial.silhouette = trial.depth > 0
        write_trial(root, trial, rgb_format=rgb, depth_format=depth)
    return root


@pytest.fixture
def good(tmp_path: Path) -> Path:
    return _dataset(tmp_path / "data")


def _trial(root: Path, trial_id: str) -> Path:
    return root / "trials" / trial_id


def _problems(root: Path) -> list[tuple[Path, str]]:
    return [(p.path, p.problem) for p in check_dataset(root).problems]


def _run(*args: str):  # type: ignore[no-untyped-def]
    return CliRunner().invoke(app, ["data", "check", *args])


def test_good_dataset_reads_every_frame(good: Path) -> None:
    report = check_dataset(good)
    assert report.ok and report.problems == []
    assert report.trials == 3
    assert report.frames == {"rgb": 3 * N, "depth": 3 * N, "silhouette": N}


def test_cli_good_dataset_exits_0(good: Path) -> None:
    result = _run(str(good), "--quiet")
    assert result.exit_code == 0, result.output
    assert "3 trials checked" in result.output and "no problems" in result.output
    assert f"{3 * N} rgb" in result.output
    result = _run(str(good), "--json")
    assert result.exit_code == 0
    data = json.loads(result.output)
    assert data["ok"] is True and data["trials"] == 3 and data["problems"] == []
    assert data["frames"] == {"rgb": 3 * N, "depth": 3 * N, "silhouette": N}


def test_cli_two_broken_trials_reports_both(good: Path) -> None:
    depth = _trial(good, "P01_T01") / "depth.npz"
    depth.write_bytes(depth.read_bytes()[: depth.stat().st_size // 2])  # truncated
    png = _trial(good, "P01_T01") / "rgb" / "000004.png"
    png.write_bytes(b"\x89PNG broken")
    labels = _trial(good, "P02_T01") / "labels.csv"
    labels.write_bytes(labels.read_bytes().replace(b"\n7,", b"\n7\xff,"))  # not UTF-8
    result = _run(str(good), "--quiet")
    assert result.exit_code == 1, result.output
    assert f"{depth}: " in result.output
    assert f"{png}: cannot be read as a PNG image" in result.output
    assert f"{labels}: line 9: byte 0xff is not UTF-8 text" in result.output
    assert "3 problem(s)" in result.output
    assert "Traceback" not in result.output
    data = json.loads(_run(str(good), "--json").output)
    assert data["ok"] is False and data["trials"] == 3
    assert sorted(p["path"] for p in data["problems"]) == sorted(map(str, (depth, png, labels)))
    assert data["frames"]["rgb"] == 3 * N - 1  # every other frame was still read


def test_problems_of_one_trial_are_all_reported(good: Path) -> None:
    folder = _trial(good, "P01_T02")
    trial_json = json.loads((folder / "trial.json").read_text())
    trial_json["n_frames"] = N + 2
    (folder / "trial.json").write_text(json.dumps(trial_json))
    (folder / "contacts.csv").write_text("time_s,foot,event\n5.0,left,toe_off\n")
    problems = _problems(good)
    paths = [path for path, _ in problems]
    assert paths == [
        folder / "labels.csv",
        folder / "contacts.csv",
        folder / "rgb.mp4",
        folder / "depth",
        *[folder / "depth" / f"{i:06d}.png" for i in (N, N + 1)],
    ], problems
    assert "n_frames = 32" in problems[0][1] and "outside the trial" in problems[1][1]
    assert "stops decoding at frame 30" in problems[2][1]
    assert "holds 30 PNG frames" in problems[3][1] and "cannot be read" in problems[4][1]


def test_bad_trial_json_skips_that_trial_only(good: Path) -> None:
    (_trial(good, "P01_T01") / "trial.json").write_bytes(b'{"trial_id": "P01_T01", ')
    bad = _trial(good, "P01_T02") / "depth" / "000003.png"
    cv2.imwrite(str(bad), np.zeros((SIZE, SIZE), np.uint8))
    report = check_dataset(good)
    assert [(p.path.name, p.problem.split(" (")[0]) for p in report.problems] == [
        ("trial.json", "is not valid JSON"),
        ("000003.png", "depth PNG must be 16-bit, got uint8"),
    ]
    assert report.trials == 3 and report.frames["rgb"] == 2 * N


@pytest.mark.parametrize(
    ("damage", "fragment"),
    [
        ("depth_dtype", "array 'depth' must be uint16, got float32"),
        ("depth_short", "holds 10 frames but trial.json says n_frames = 30"),
        ("depth_size", "frames are (16, 32), expected (32, 32)"),
        ("depth_garbage", "cannot be read as a NumPy archive"),
        ("silhouette_truncated", "cannot be read as a NumPy archive"),
        ("rgb_size", "frame is (16, 32, 3), expected (32, 32, 3)"),
        ("rgb_gray", "RGB PNG must be 8-bit with 3 colour channels"),
    ],
)
def test_frame_faults_name_their_file(good: Path, damage: str, fragment: str) -> None:
    folder = _trial(good, "P01_T01")
    if damage == "depth_dtype":
        write_npz_array(folder / "depth.npz", "depth", np.zeros((N, SIZE, SIZE), np.float32))
    elif damage == "depth_short":
        write_npz_array(folder / "depth.npz", "depth", np.zeros((10, SIZE, SIZE), np.uint16))
    elif damage == "depth_size":
        write_npz_array(folder / "depth.npz", "depth", np.zeros((N, 16, SIZE), np.uint16))
    elif damage == "depth_garbage":
        (folder / "depth.npz").write_bytes(b"PK not really a zip")
    elif damage == "silhouette_truncated":
        path = folder / "silhouette.npz"
        path.write_bytes(path.read_bytes()[:-40])
    elif damage == "rgb_size":
        cv2.imwrite(str(folder / "rgb" / "000005.png"), np.zeros((16, SIZE, 3), np.uint8))
    else:
        cv2.imwrite(str(folder / "rgb" / "000005.png"), np.zeros((SIZE, SIZE), np.uint8))
    problems = _problems(good)
    assert len(problems) == 1, problems
    path, problem = problems[0]
    assert path.is_relative_to(folder) and fragment in problem, problems


def test_many_bad_frames_are_summarised(good: Path) -> None:
    folder = _trial(good, "P02_T01") / "rgb"
    for i in range(8):
        (folder / f"{i:06d}.png").write_bytes(b"")
    problems = _problems(good)
    assert len(problems) == MAX_FRAME_PROBLEMS + 1
    assert problems[-1] == (folder, f"{8 - MAX_FRAME_PROBLEMS} more bad rgb frames")


def test_duplicate_trial_id_is_a_problem(good: Path) -> None:
    path = _trial(good, "P02_T01") / "trial.json"
    data = json.loads(path.read_text())
    data["trial_id"] = "P01_T01"
    path.write_text(json.dumps(data))
    [(where, problem)] = _problems(good)
    assert where == path and "repeats" in problem


def test_dataset_level_problem_stops_with_one_error_line(good: Path) -> None:
    data = json.loads((good / "dataset.json").read_text())
    data["camera"]["fps"] = 25
    (good / "dataset.json").write_text(json.dumps(data))
    with pytest.raises(RecordingFormatError, match="not a multiple of 15 Hz"):
        check_dataset(good)
    result = _run(str(good), "--json")
    assert result.exit_code == 2
    lines = result.output.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"error: {good / 'dataset.json'}: ")


def test_synthetic_dataset_passes(tiny_synthetic: Path) -> None:
    """What ``walkintent synth`` writes (MP4, depth and silhouette archives) checks clean."""
    report = check_dataset(tiny_synthetic)
    assert report.ok, report.problems
    assert report.frames["rgb"] == report.frames["depth"] == report.frames["silhouette"] > 0
