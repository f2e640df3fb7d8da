"""``walkintent data inputs``: motion shares on constructed windows, the probe, the command."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner
from walkintent_cli.main import app

from walkintent.data.motion import class_shares, motion_parts, motion_share
from walkintent.data.schema import CLASSES
from walkintent.input_check import probe_images


def _window(values: list[int], size: int = 6) -> np.ndarray:
    """k frames, frame i uniformly ``values[i]``: uint8 [k, size, size, 3]."""
    return np.stack([np.full((size, size, 3), v, np.uint8) for v in values])


def test_a_still_window_is_zero_percent_motion() -> None:
    still = _window([90, 90, 90, 90])
    assert motion_share(still, "add") == 0.0
    assert motion_share(still, "dif") == 0.0  # nothing changed: 0 / 0 read as 0
    appearance, motion = motion_parts(still, "add")
    assert appearance == 4 * 90 * 6 * 6 * 3 and motion == 0


def test_shares_of_a_moving_window_by_hand() -> None:
    # frames 10, 20, 30, 40: ADD = 100 per pixel = 4 * 40 (appearance 160) + (-60) (motion)
    window = _window([10, 20, 30, 40])
    assert motion_share(window, "add") == pytest.approx(60 / (160 + 60))
    assert motion_share(window, "dif") == 1.0  # DIF is motion by construction
    # a moving square on a still background: only the square's pixels are motion
    frames = np.full((4, 8, 8, 3), 100, np.uint8)
    frames[-1, :2, :2] = 200  # the last frame differs on 4 of 64 pixels
    appearance, motion = motion_parts(frames, "add")
    assert motion == 3 * 100 * 4 * 3  # sum_i (F_i - F_k) on the square: 3 frames x -100
    assert appearance == 4 * (100 * 60 + 200 * 4) * 3
    batch = np.stack([window, _window([5, 5, 5, 5])])
    np.testing.assert_allclose(motion_share(batch, "add"), [60 / 220, 0.0])


def test_class_shares_pool_and_average_per_class() -> None:
    windows = [(_window([90] * 4), 0), (_window([10, 20, 30, 40]), 1), (_window([40] * 4), 1)]
    shares = class_shares(windows, "add", CLASSES)
    assert shares["stop"]["motion_share"] == 0.0 and shares["stop"]["windows"] == 1
    assert shares["walk"]["motion_share"] == pytest.approx((60 / 220) / 2)
    assert shares["walk"]["pooled_motion_share"] == pytest.approx(60 / (160 + 60 + 160))
    assert shares["walk"]["motion_per_pixel"] == pytest.approx(60 / 4 / 2)  # per frame-pixel
    assert shares["turn_left"]["windows"] == 0 and shares["all"]["windows"] == 3
    dif = class_shares(windows, "dif", CLASSES)
    assert dif["walk"]["motion_per_pixel"] == pytest.approx(30 / 2)


def test_probe_images_follow_the_network_geometry() -> None:
    frames = _window([10, 20, 30, 255], size=8)
    images = probe_images(frames, 8, roi=(0, 0, 4, 8))  # left half: 8x4, padded left and right
    assert images["frame"][:, 2:6] == pytest.approx(1.0) and (images["frame"][:, :2] == 0).all()
    assert images["add"][0, 2, 0] == pytest.approx(315 / 1020)
    assert images["dif"][0, 2, 0] == pytest.approx((245 + 255) / 510)
    assert (images["dif"][:, :2] == 0.5).all()


@pytest.mark.slow
def test_inputs_command_on_a_tiny_dataset(tiny_synthetic: Path, tmp_path: Path) -> None:
    out = tmp_path / "report"
    args = ["data", "inputs", str(tiny_synthetic), "--val", "2", "--test", "3", "--quick",
            "--size", "16", "--out", str(out), "--json", "--threads", "1"]  # fmt: skip
    result = CliRunner().invoke(app, args)
    assert result.exit_code == 0, result.output
    report = json.loads(result.stdout)
    assert report == json.loads((out / "inputs.json").read_text())
    assert (out / "inputs.png").stat().st_size > 0
    for form in ("add", "dif"):
        for key in (*CLASSES, "all"):
            assert 0.0 <= report["shares"][form][key]["motion_share"] <= 1.0
    assert (
        report["shares"]["add"]["all"]["motion_share"]
        < report["shares"]["dif"]["all"]["motion_share"]
    )
    assert set(report["baseline"]) == {"frame", "add", "dif"}
    for name, scores in report["baseline"].items():
        assert 0.0 <= scores["val"]["acc"] <= 1.0, name
    assert report["windows"]["val"] > 0 and len(report["verdict"]) == 3
    table_args = ["data", "inputs", str(tiny_synthetic), "--val", "2", "--test", "3", "--quick",
                  "--size", "16", "--quiet"]  # fmt: skip
    text = CliRunner().invoke(app, table_args)  # the readable table
    assert text.exit_code == 0, text.output
    assert "ADD motion" in text.output and "ADD is" in text.output
