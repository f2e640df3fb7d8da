"""End-to-end runs of `fit` on a tiny synthetic dataset: outputs, test, resume, approach 3, DDP."""

from __future__ import annotations

import csv
import json
import time
import warnings
from pathlib import Path
from typing import Any

import lightning as L
import pytest
import torch

from walkintent.config import load_config, with_overrides
from walkintent.errors import OutputExistsError
from walkintent.run.fit import (
    LOG_HISTORY,
    _restore_log_history,
    _save_log_history,
    evaluate_run,
    fit,
)
from walkintent.run.folder import RunFolder
from walkintent.run.recipe import load_classifier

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
    return with_overrides(config, {**TINY, "model.name": "resnet18_ca", **extra})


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
        for key in ("precision_keras", "recall_keras", "f1_keras"):  # the paper's P/R columns
            assert 0.0 <= figures[key] <= 1.0, (part, key)
        p, r = figures["precision_keras"], figures["recall_keras"]
        assert figures["f1_keras"] == pytest.approx(0.0 if p + r == 0 else 2 * p * r / (p + r))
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
    module = load_classifier(RunFolder(finished_run))
    x = torch.rand(3, 3, 32, 32)
    scripted = torch.jit.load(str(finished_run / "model.ts"))
    with torch.no_grad():
        torch.testing.assert_close(scripted(x), module(x), atol=1e-5, rtol=1e-5)


@pytest.mark.slow
def test_existing_run_is_refused(finished_run: Path, tiny_data: Path) -> None:
    with pytest.raises(OutputExistsError, match="--resume"):
        fit(tiny_config(), data_dir=tiny_data, out=finished_run, progress=False)


class _CrashAtEpoch(L.Callback):
    """Makes the first epochs last at least ``slow_s`` more, then interrupts at ``epoch``."""

    def __init__(self, epoch: int, slow_s: float = 0.0) -> None:
        self.epoch, self.slow_s = epoch, slow_s

    def on_train_epoch_start(self, trainer: L.Trainer, pl_module: L.LightningModule) -> None:
        if trainer.current_epoch == self.epoch:
            raise RuntimeError("simulated interruption")
        time.sleep(self.slow_s)


def _timer_elapsed(checkpoint: Path) -> float:
    callbacks = torch.load(checkpoint, map_location="cpu", weights_only=True)["callbacks"]
    timer = next(v for k, v in callbacks.items() if k.startswith("Timer"))
    return float(timer["time_elapsed"]["train"])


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
            callbacks=[_CrashAtEpoch(1, slow_s=2.0)],
        )
    assert not (run_dir / "metrics.json").exists()
    elapsed_before = _timer_elapsed(run_dir / "checkpoints" / "last.ckpt")
    assert elapsed_before >= 2.0
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        result = fit(tiny_config(), data_dir=tiny_data, out=run_dir, resume=True, progress=False)
    # The re-evaluation of the best checkpoint does not warn about the training callbacks' state.
    assert not [w for w in caught if "callbacks used to create the checkpoint" in str(w.message)]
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
    # The training time counts the epoch trained before the interruption too.
    assert result.metrics["train_time_s"] >= elapsed_before
    assert json.loads((run_dir / "timing.json").read_text())["train_time_s"] >= elapsed_before


def _log(path: Path, rows: list[tuple[str, str, str]]) -> None:
    path.write_text("epoch,step,train/loss\n" + "".join(f"{e},{s},{v}\n" for e, s, v in rows))


def test_log_history_survives_an_interrupted_resume(tmp_path: Path) -> None:
    log, history = tmp_path / "metrics.csv", tmp_path / LOG_HISTORY
    _log(log, [("", "0", ""), ("0", "9", "0.9"), ("", "10", ""), ("1", "19", "0.8")])
    _save_log_history(log, history, before_step=10)  # resumed from the epoch-0 checkpoint
    _log(log, [("", "10", ""), ("1", "19", "0.7")])  # the resumed run, interrupted again
    _save_log_history(log, history, before_step=20)  # resumed from the epoch-1 checkpoint
    _log(log, [("", "20", ""), ("2", "29", "0.6")])  # the second resume finishes
    _restore_log_history(log, history)
    with log.open() as handle:
        rows = [(r["epoch"], r["step"], r["train/loss"]) for r in csv.DictReader(handle)]
    assert rows == [
        ("", "0", ""), ("0", "9", "0.9"), ("", "10", ""), ("1", "19", "0.7"),
        ("", "20", ""), ("2", "29", "0.6"),
    ]  # fmt: skip
    assert not history.exists()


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


# --- the learning-rate plateau, counted as Keras counts it ------------------------------------


def keras_cut_epochs(
    losses: list[float], patience: int, lr: float = 1e-3, factor: float = 0.5,
    min_lr: float = 1e-4, min_delta: float = 1e-4,
) -> list[int]:  # fmt: skip
    """The epochs at which Keras' ReduceLROnPlateau (mode min, no cooldown) cuts the LR: its
    on_epoch_end rule, rewritten independently of the project's scheduler."""
    best, wait, cuts = float("inf"), 0, []
    for epoch, current in enumerate(losses):
        if current < best - min_delta:
            best, wait = current, 0
            continue
        wait += 1
        if wait >= patience and lr > min_lr:
            lr, wait = max(lr * factor, min_lr), 0
            cuts.append(epoch)
    return cuts


def project_cut_epochs(losses: list[float], patience: int) -> list[int]:
    """The epochs at which the classifier's own scheduler cuts the LR, stepped once per epoch."""
    from torch import nn

    from walkintent.tasks.classification import IntentClassifier

    module = IntentClassifier(nn.Linear(3, 4), lr=1e-3, lr_factor=0.5, lr_patience=patience,
                              min_lr=1e-4)  # fmt: skip
    scheduler = module.configure_optimizers()["lr_scheduler"]["scheduler"]
    cuts, lr = [], 1e-3
    for epoch, loss in enumerate(losses):
        scheduler.step(loss)
        new = scheduler.optimizer.param_groups[0]["lr"]
        if new < lr:
            cuts.append(epoch)
        lr = new
    return cuts


PLATEAU = [1.0, 0.9, 0.95, 0.96, 0.97, 0.98, 0.99, 0.8, 0.85, 0.85, 0.85, 0.79995, 0.85,
           0.85, 0.85, 0.85, 0.7, 0.7, 0.7, 0.7, 0.7, 0.7, 0.7, 0.7, 0.7, 0.7]  # fmt: skip


@pytest.mark.parametrize("patience", [0, 1, 2, 4])
def test_plateau_cuts_at_the_epochs_keras_would(patience: int) -> None:
    assert project_cut_epochs(PLATEAU, patience) == keras_cut_epochs(PLATEAU, patience)
    rng = torch.Generator().manual_seed(patience)
    noisy = (1.0 + 0.02 * torch.randn(40, generator=rng)).cumprod(0).tolist()
    assert project_cut_epochs(noisy, patience) == keras_cut_epochs(noisy, patience)


def test_plateau_of_four_cuts_on_the_fourth_bad_epoch() -> None:
    # best at epoch 1, then four epochs without improvement: Keras cuts at epoch 5 (the 4th bad
    # one); PyTorch's own patience=4 would wait for a 5th. 0.79995 is no improvement on 0.8
    # (Keras' min_delta 1e-4 is absolute).
    assert keras_cut_epochs(PLATEAU, 4)[:2] == [5, 11]
    assert project_cut_epochs(PLATEAU, 4)[:2] == [5, 11]
    optimizer = torch.optim.SGD([torch.zeros(1, requires_grad=True)], lr=1e-3)
    plain = torch.optim.lr_scheduler.ReduceLROnPlateau(optimizer, factor=0.5, patience=4)
    for loss in PLATEAU[:6]:
        plain.step(loss)
    assert optimizer.param_groups[0]["lr"] == 1e-3  # not cut yet: PyTorch's counting


def test_plateau_state_round_trips_mid_plateau() -> None:
    """A resumed scheduler (its state dict loaded into a fresh one) cuts where the unbroken
    one does."""
    from torch import nn

    from walkintent.tasks.classification import IntentClassifier

    def scheduler():  # type: ignore[no-untyped-def]
        module = IntentClassifier(nn.Linear(3, 4), lr_patience=4)
        return module.configure_optimizers()["lr_scheduler"]["scheduler"]

    whole, first = scheduler(), scheduler()
    for loss in PLATEAU[:4]:
        whole.step(loss)
        first.step(loss)
    second = scheduler()
    second.load_state_dict(first.state_dict())
    for loss in PLATEAU[4:]:
        whole.step(loss)
        second.step(loss)
        assert second.optimizer.param_groups[0]["lr"] == whole.optimizer.param_groups[0]["lr"]


@pytest.mark.slow
def test_best_checkpoint_is_chosen_by_the_keras_f1(finished_run: Path) -> None:
    """The paper selected by "the validation F1-score", the Keras F1 its tables print."""
    ckpt = torch.load(finished_run / "checkpoints" / "last.ckpt", map_location="cpu",
                      weights_only=True)  # fmt: skip
    monitors = [k for k in ckpt["callbacks"] if k.startswith("ModelCheckpoint")]
    best = [ckpt["callbacks"][k] for k in monitors if "'monitor': 'val/f1_keras'" in k]
    assert len(best) == 1, monitors
    with (finished_run / "logs" / "metrics.csv").open() as handle:
        logged = [float(r["val/f1_keras"]) for r in csv.DictReader(handle) if r.get("val/f1_keras")]
    assert logged and float(best[0]["best_model_score"]) == pytest.approx(max(logged))
