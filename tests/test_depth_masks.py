"""Human masks from depth (walkintent.masks): geometry, quality control, data source, CLI."""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import typer
from typer.testing import CliRunner
from walkintent_cli.masks import masks as masks_command

from walkintent.data.format import open_dataset
from walkintent.masks.depth import (
    DepthMaskConfig,
    depth_masks,
    fit_floor_ransac,
    known_floor,
)
from walkintent.masks.quality import KEPT, REJECTED, REPAIRED, classify
from walkintent.masks.registry import MASK_SOURCES
from walkintent.masks.report import mask_report
from walkintent.synthetic.camera import make_camera

SIZE = 64
WALL_MM = 3000
BOX = (slice(14, 44), slice(24, 40))  # rows, columns of the "leg": 0.45 m in front of the camera
BOX_MM = 450


def scene(camera=None) -> tuple[np.ndarray, np.ndarray]:
    """uint16 depth [H, W] of floor (known geometry) + wall + a box, and the box mask."""
    camera = camera or make_camera(SIZE)
    plane = known_floor(camera)
    u = (np.arange(SIZE) + 0.5 - camera.cx) / camera.fx
    v = (np.arange(SIZE) + 0.5 - camera.cy) / camera.fy
    rays = np.stack(np.broadcast_arrays(u[None, :], v[:, None], np.ones((1, 1))), axis=-1)
    down = rays @ plane.normal  # < 0: the ray hits the floor
    with np.errstate(divide="ignore"):
        z_floor = np.where(down < 0, -plane.offset / down, np.inf) * 1000.0
    depth = np.minimum(z_floor, WALL_MM)
    box = np.zeros((SIZE, SIZE), dtype=bool)
    box[BOX] = True
    assert (z_floor[box] > BOX_MM + 80).all()  # the box stands in front of the floor
    depth[box] = BOX_MM
    return np.rint(depth).astype(np.uint16), box


def test_box_on_known_floor_is_the_mask() -> None:
    depth, box = scene()
    mask = depth_masks(depth, make_camera(SIZE))
    np.testing.assert_array_equal(mask, box)


def test_ransac_recovers_the_floor_and_the_mask() -> None:
    camera = make_camera(SIZE)
    depth, box = scene(camera)
    plane = fit_floor_ransac(depth, camera)
    truth = known_floor(camera)
    assert np.dot(plane.normal, truth.normal) > 0.9995  # within ~1.8°
    assert plane.offset == pytest.approx(truth.offset, abs=0.005)
    unknown = replace(camera, height_m=None, pitch_deg=None)
    np.testing.assert_array_equal(depth_masks(depth, unknown), box)


def test_ransac_is_seeded() -> None:
    camera = make_camera(SIZE)
    depth, _ = scene(camera)
    rng = np.random.default_rng(0)
    noisy = (depth + rng.integers(-3, 4, depth.shape) * (depth < WALL_MM)).astype(np.uint16)
    a, b = fit_floor_ransac(noisy, camera), fit_floor_ransac(noisy, camera)
    np.testing.assert_array_equal(a.normal, b.normal)


def test_specks_and_side_objects_are_dropped() -> None:
    camera = make_camera(SIZE)
    depth, box = scene(camera)
    depth[2:5, 2:10] = BOX_MM  # an object at the side, outside the central columns
    depth[8, 30] = BOX_MM  # a one-pixel speck
    mask = depth_masks(depth, camera, DepthMaskConfig(min_component_fraction=0.002))
    np.testing.assert_array_equal(mask, box)


def test_quality_kept_repaired_rejected() -> None:
    camera = make_camera(SIZE)
    clean, box = scene(camera)
    holed = clean.copy()
    holed[24:30, 29:34] = WALL_MM  # a patch of the leg reads as background: a hole
    sunny = clean.copy()
    sunny[:, 8:64] = 0  # the sun blinds most of the frame
    depth = np.stack([clean, holed, sunny])
    raw = depth_masks(depth, camera)
    assert raw[1].sum() < box.sum()
    q = classify(raw, depth)
    assert q.status.tolist() == [KEPT, REPAIRED, REJECTED]
    np.testing.assert_array_equal(q.masks[0], box)
    np.testing.assert_array_equal(q.masks[1], box)  # hole filled
    assert not q.masks[2].any()  # rejected: all False, never a guess
    assert q.counts() == {"kept": 1, "repaired": 1, "rejected": 1}


def test_depth_source_is_registered() -> None:
    source = MASK_SOURCES["depth"]
    assert source.version == 1
    assert set(source.params) == {"depth", "quality"}


def test_tiny_synthetic_iou_and_sunlight(tiny_synthetic: Path) -> None:
    # Measured (seed 5, 32 px): mean IoU 0.78 over the non-rejected 15 Hz frames; the 32-px
    # frames lose about a quarter of the leg pixels to the sensor's edge dropouts, so 0.65
    # leaves room for noise while catching a broken floor/background removal (raw masks were
    # 0.62 before the dropout fill, and an empty or full mask scores near 0 or 0.2).
    rec = open_dataset(tiny_synthetic)
    report = mask_report(rec.trials)
    assert report["totals"]["iou_vs_silhouette"] > 0.65
    rows = report["trials"]
    sunny = [r["rejected"] / r["frames"] for r in rows if r["light"] == "sunlight"]
    other = [r["rejected"] / r["frames"] for r in rows if r["light"] != "sunlight"]
    assert sunny, "tiny_synthetic has sunlight trials (seed 5)"
    assert min(sunny) > max(other)


def test_cli_json(tiny_synthetic: Path) -> None:
    app = typer.Typer()
    app.command()(masks_command)
    result = CliRunner().invoke(app, [str(tiny_synthetic), "--json", "--fps", "1"])
    assert result.exit_code == 0, result.output
    data = json.loads(result.stdout)
    assert set(data["totals"]) == {"kept", "repaired", "rejected", "iou_vs_silhouette"}
    assert len(data["trials"]) == 36
    row = data["trials"][0]
    assert {"trial_id", "light", "frames", "kept", "repaired", "rejected"} <= set(row)
    assert row["kept"] + row["repaired"] + row["rejected"] == row["frames"]


def test_datamodule_depth_masks_leave_rejected_windows_out(
    tiny_synthetic: Path, tmp_path: Path
) -> None:
    from walkintent.data.datamodule import WalkIntentDataModule

    split = {"train": [1], "val": [2], "test": [3]}
    args = dict(data_dir=tiny_synthetic, split=split, image_size=16, batch_size=8,
                num_workers=0, cache_dir=tmp_path, input_form="add", augment=False)  # fmt: skip
    plain = WalkIntentDataModule(**args)
    depth = WalkIntentDataModule(**args, masks="depth")
    rejected = depth.rejected_windows()
    assert rejected["test"] > 0  # participant 3 has sunlight trials
    for part in ("train", "val", "test"):
        ds = depth._dataset(part)
        assert len(ds) + rejected[part] == len(plain._dataset(part))
        for i in range(0, len(ds), 97):
            _, _, mask = ds[i]
            assert mask.shape == (1, 16, 16)
            e, s, w = (int(v) for v in ds.windows[i])
            assert not ds.masks[e].rejected[s, w : w + ds.window].any()
    trials = depth.trial_datasets("test", with_masks=True)
    plain_trials = plain.trial_datasets("test")
    assert sum(t.rejected_windows for t in trials) > 0
    for t, p in zip(trials, plain_trials, strict=True):
        assert len(t) + t.rejected_windows == len(p)
    again = WalkIntentDataModule(**args, masks="depth")  # served from the cache, flags kept
    assert again.rejected_windows() == rejected
    # the data summary's segmentation counts are exactly those datasets
    seg = depth.summary()["segmentation"]
    for part in ("train", "val", "test"):
        ds = depth._dataset(part)
        assert seg[part]["rejected_windows"] == rejected[part]
        assert seg[part]["total"] == len(ds)
        assert {k: seg[part][k] for k in ds.class_counts()} == ds.class_counts()
    assert "segmentation" not in plain.summary()
