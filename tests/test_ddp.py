"""Lightning's DDP (two CPU processes, gloo) gives the same metrics as one process.

Each rank also records what it counted before and after the metric's sync, so a failure
says which rank saw what (a rank that counted other windows, or a sync that summed other
states), not only that one figure differed."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import lightning as L
import pytest
from conftest import quiet_trainer

from walkintent.data.datamodule import WalkIntentDataModule
from walkintent.models import get_model
from walkintent.tasks import IntentClassifier


class _RecordCounts(L.Callback):
    """Writes ``rank<r>.json``: the rank's own confusion matrix (before the module's epoch-end
    sync), the synced one, the val dataset's length and the sampler's share."""

    def __init__(self, folder: Path) -> None:
        self.folder = folder
        self.local: list[list[int]] = []

    def on_validation_epoch_end(self, trainer: L.Trainer, pl_module: L.LightningModule) -> None:
        # Callbacks' hooks run before the module's, which computes (syncs) and resets.
        self.local = pl_module.val_metrics.confmat.tolist()  # type: ignore[union-attr]

    def on_validation_end(self, trainer: L.Trainer, pl_module: L.LightningModule) -> None:
        loader = trainer.val_dataloaders
        record: dict[str, Any] = {
            "local": self.local,
            "synced": pl_module.last_results["val"]["confusion"],  # type: ignore[index]
            "dataset": len(loader.dataset),
            "share": len(loader.sampler),
        }
        path = self.folder / f"rank{trainer.global_rank}.json"
        path.write_text(json.dumps(record))


def _module_and_data(data: Path) -> tuple[IntentClassifier, WalkIntentDataModule]:
    """The same seeded, untrained module and the tiny dataset's splits, for every launch."""
    L.seed_everything(0, verbose=False)
    module = IntentClassifier(get_model("resnet18_ca"))
    dm = WalkIntentDataModule(
        data_dir=str(data),
        image_size=32,
        batch_size=32,
        num_workers=0,
        split={"train": [1], "val": [2], "test": [3]},
    )
    return module, dm


def _validate(data: Path, devices: int, strategy: Any, folder: Path) -> dict[str, float]:
    module, dm = _module_and_data(data)
    folder.mkdir(parents=True)
    trainer = quiet_trainer(devices=devices, strategy=strategy, callbacks=[_RecordCounts(folder)])
    (result,) = trainer.validate(module, datamodule=dm, verbose=False)
    return {k: float(v) for k, v in result.items()}


def _records(folder: Path) -> list[dict[str, Any]]:
    return [json.loads(p.read_text()) for p in sorted(folder.glob("rank*.json"))]


def _total(matrix: list[list[int]]) -> int:
    return sum(map(sum, matrix))


@pytest.mark.slow
def test_ddp_metrics_equal_single_process(tiny_synthetic: Path, tmp_path: Path) -> None:
    from lightning.pytorch.strategies import DDPStrategy

    single = _validate(tiny_synthetic, 1, "auto", tmp_path / "single")
    # 888 validation windows split evenly over 2 ranks: no sample is padded or repeated.
    ddp = _validate(
        tiny_synthetic,
        2,
        DDPStrategy(process_group_backend="gloo", start_method="spawn"),
        tmp_path / "ddp",
    )
    (one,) = _records(tmp_path / "single")
    ranks = _records(tmp_path / "ddp")
    counts = json.dumps(ranks)
    assert len(ranks) == 2, counts
    assert one["dataset"] == _total(one["synced"]) == 888
    for rank in ranks:
        # Every rank read the same 888 windows and counted its half of them ...
        assert rank["dataset"] == 888 and rank["share"] == 444, counts
        assert _total(rank["local"]) == 444, counts
        # ... and the sync summed exactly the two halves: one process's confusion matrix.
        assert rank["synced"] == one["synced"], counts
    assert set(single) == set(ddp) and "val/f1" in single
    for key in ("val/acc", "val/f1", "val/precision", "val/recall", "val/macro_f1"):
        assert ddp[key] == pytest.approx(single[key], abs=1e-6), key
    assert ddp["val/loss"] == pytest.approx(single["val/loss"], rel=1e-4)


class _RecordTrainCounts(L.Callback):
    """Writes ``train<r>.json``: the epoch's synced training confusion matrix (the module
    computes it at the epoch's last batch)."""

    def __init__(self, folder: Path) -> None:
        self.folder = folder

    def on_train_epoch_end(self, trainer: L.Trainer, pl_module: L.LightningModule) -> None:
        confusion = pl_module.last_results["train"]["confusion"]  # type: ignore[index]
        path = self.folder / f"train{trainer.global_rank}.json"
        path.write_text(json.dumps(confusion))


@pytest.mark.slow
def test_ddp_training_counts_each_batch_once(tiny_synthetic: Path, tmp_path: Path) -> None:
    """Two training batches of 32 on each of 2 ranks: the epoch's figures count 128 windows."""
    from lightning.pytorch.strategies import DDPStrategy

    module, dm = _module_and_data(tiny_synthetic)
    trainer = quiet_trainer(
        devices=2,
        strategy=DDPStrategy(process_group_backend="gloo", start_method="spawn"),
        max_epochs=1,
        limit_train_batches=2,
        limit_val_batches=1,
        num_sanity_val_steps=0,
        enable_checkpointing=False,
        default_root_dir=tmp_path,
        callbacks=[_RecordTrainCounts(tmp_path)],
    )
    trainer.fit(module, datamodule=dm)
    totals = [_total(json.loads(p.read_text())) for p in sorted(tmp_path.glob("train*.json"))]
    assert totals == [128, 128]
