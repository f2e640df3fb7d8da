"""End-to-end runs of `fit` on a tiny synthetic dataset: outputs, test, resume, approach 3, DDP."""

from __future__ import annotations

import csv
import json
from pathlib import Path
from typing import Any

import lightning as L
import pytest
import torch

from walkintent.config import load_config, set_dotted
from walkintent.errors import OutputExistsError
from walkintent.training import evaluate_run, fit, load_classifier

TINY = {
    "seed": 3,
    "split.val": [2],
    "split.test": [3],
    "data.image_size": 32,
    "data.batch_size": 16,
    "data.num_workers": 0,
    "trainer.max_epochs": 2,
    "trainer.limit_train_batches": 3,
    "trainer.accelerator": "cpu",
    "trainer.devices": 1,
    "trainer.log_every_n_steps": 1,
    "callbacks.precise_bn_batches": 2,
    "export.formats": ["torchscript"],
}


@pytest.fixture(scope="module")
def tiny_data(tiny_synthetic: Path) -> Path:
    return tiny_synthetic


def tiny_config(approach: int = 2, **extra: Any) -> dict[str, Any]:
    config = load_config(f"approach{approach}")
    for key, value in {**TINY, "model.name": "resnet18_ca", **extra}.items():
        set_dotted(config, key, value)
    return config


def _state(path: Path) -> dict[str, torch.Tensor]:
    return torch.load(path, map_location="cpu", weights_only=True)["state_dict"]


@pytest.fixture(scope="module")
def finished_run(tiny_data: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    run_dir = tmp_path_factory.mktemp("runs") / "a2"
    fit(tiny_config(), data_dir=tiny_data, out=run_dir, progress=False)
    return run_dir


@pytest.mark.slow
def test_fit_writes_every_output(finished_run: Path) -> None:
    for name in ("config.yaml", "metrics.json", "curves.png", "confusion.png", "model.ts"):
        assert (finished_run / name).is_file(), name
    assert (finished_run / "checkpoints" / "last.ckpt").is_file()
    assert list((finished_run / "checkpoints").glob("best-*.ckpt"))
    assert (finished_run / "logs" / "metrics.csv").is_file()
    assert list((finished_run / "logs" / "tensorboard").glob("events.*"))
    metrics = json.loads((finished_run / "metrics.json").read_text())
    for part in ("val", "test"):
        figures = metrics[part]
        for key in ("acc", "precision", "recall", "f1", "macro_f1", "wrong_pct", "confusion"):
            assert key in figures, (part, key)
        total = sum(map(sum, figures["confusion"]))
        assert total == 12 * 2 * 37  # one participant's 12 trials, 2 sequences of 37 windows
        assert figures["wrong_pct"] == pytest.approx(100 * (1 - figures["acc"]), abs=1e-4)
    assert metrics["train_time_s"] > 0


@pytest.mark.slow
def test_test_command_reproduces_the_run(finished_run: Path, tiny_data: Path) -> None:
    metrics = json.loads((finished_run / "metrics.json").read_text())
    again = evaluate_run(finished_run, data_dir=tiny_data, progress=False)
    assert again["confusion"] == metrics["test"]["confusion"]
    assert again["acc"] == pytest.approx(metrics["test"]["acc"])


@pytest.mark.slow
def test_exported_model_matches_best_checkpoint(finished_run: Path) -> None:
    module = load_classifier(finished_run)
    x = torch.rand(3, 3, 32, 32)
    scripted = torch.jit.load(str(finished_run / "model.ts"))
    with torch.no_grad():
        torch.testing.assert_close(scripted(x), module(x), atol=1e-5, rtol=1e-5)


@pytest.mark.slow
def test_existing_run_is_refused(finished_run: Path, tiny_data: Path) -> None:
    with pytest.raises(OutputExistsError, match="--resume"):
        fit(tiny_config(), data_dir=tiny_data, out=finished_run, progress=False)


class _CrashAtEpoch(L.Callback):
    def __init__(self, epoch: int) -> None:
        self.epoch = epoch

    def on_train_epoch_start(self, trainer: L.Trainer, pl_module: L.LightningModule) -> None:
        if trainer.current_epoch == self.epoch:
            raise RuntimeError("simulated interruption")


@pytest.mark.slow
def test_resume_gives_the_uninterrupted_result(
    finished_run: Path, tiny_data: Path, tmp_path: Path
) -> None:
    run_dir = tmp_path / "interrupted"
    with pytest.raises(RuntimeError, match="simulated interruption"):
        fit(
            tiny_config(),
            data_dir=tiny_data,
            out=run_dir,
            progress=False,
            callbacks=[_CrashAtEpoch(1)],
        )
    assert not (run_dir / "metrics.json").exists()
    result = fit(tiny_config(), data_dir=tiny_data, out=run_dir, resume=True, progress=False)
    expected = _state(finished_run / "checkpoints" / "last.ckpt")
    resumed = _state(run_dir / "checkpoints" / "last.ckpt")
    assert expected.keys() == resumed.keys()
    for key in expected:
        torch.testing.assert_close(resumed[key], expected[key], atol=1e-6, rtol=1e-5)
    uninterrupted = json.loads((finished_run / "metrics.json").read_text())
    assert result.metrics["test"]["confusion"] == uninterrupted["test"]["confusion"]
    # The training log still holds the epoch before the interruption (for curves.png).
    with (run_dir / "logs" / "metrics.csv").open() as handle:
        epochs = {row["epoch"] for row in csv.DictReader(handle) if row.get("train/loss")}
    assert epochs == {"0", "1"}


@pytest.mark.slow
def test_approach3_runs_both_stages(tiny_data: Path, tmp_path: Path) -> None:
    config = tiny_config(
        3,
        **{
            "model.name": "unet_classifier",
            "model.options": {"base_width": 4, "depth": 4, "frozen_layers": 16, "dropout": 0.5},
            "segmentation.options": {"base_width": 4, "depth": 4},
            "segmentation.max_epochs": 1,
            "segmentation.batch_size": 16,
            "trainer.max_epochs": 1,
            "focus.every_n_epochs": 1,
            "focus.max_batches": 2,
        },
    )
    result = fit(config, data_dir=tiny_data, out=tmp_path / "a3", progress=False)
    seg = result.metrics["segmentation"]
    assert seg["masks"] == "depth"  # the default segmentation targets
    # --focus-every: the classifier stage logged the validation focus
    with open(tmp_path / "a3" / "logs" / "metrics.csv", newline="") as f:
        rows = [r for r in csv.DictReader(f) if r.get("val/focus_dice")]
    assert rows and 0.0 <= float(rows[-1]["val/focus_dice"]) <= 1.0
    assert Path(seg["best_checkpoint"]).is_file()
    assert Path(result.metrics["best_checkpoint"]).is_file()
    assert 0.0 <= seg["val"]["dice"] <= 1.0 and 0.0 <= seg["val"]["iou"] <= seg["val"]["dice"]
    # Stage 2 started from stage 1's encoder: the frozen first layers are still equal.
    unet = _state(Path(seg["best_checkpoint"]))
    classifier = _state(Path(result.metrics["best_checkpoint"]))
    first_conv = next(k for k in unet if k.startswith("net.encoder.") and k.endswith("weight"))
    torch.testing.assert_close(classifier[first_conv], unet[first_conv])
    assert (tmp_path / "a3" / "segmentation" / "curves.png").is_file()
