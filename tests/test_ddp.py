"""Lightning's DDP (two CPU processes, gloo) gives the same metrics as one process."""

from __future__ import annotations

from pathlib import Path

import lightning as L
import pytest
from conftest import quiet_trainer

from walkintent.data.datamodule import WalkIntentDataModule
from walkintent.models import get_model
from walkintent.tasks import IntentClassifier


def _validate(data: Path, devices: int, strategy: str) -> dict[str, float]:
    L.seed_everything(0, verbose=False)
    module = IntentClassifier(get_model("resnet18_ca"))
    dm = WalkIntentDataModule(
        data_dir=str(data),
        image_size=32,
        batch_size=32,
        num_workers=0,
        split={"train": [1], "val": [2], "test": [3]},
    )
    trainer = quiet_trainer(devices=devices, strategy=strategy)
    (result,) = trainer.validate(module, datamodule=dm, verbose=False)
    return {k: float(v) for k, v in result.items()}


@pytest.mark.slow
def test_ddp_metrics_equal_single_process(tiny_synthetic: Path) -> None:
    from lightning.pytorch.strategies import DDPStrategy

    single = _validate(tiny_synthetic, 1, "auto")
    # 888 validation windows split evenly over 2 ranks: no sample is padded or repeated.
    ddp = _validate(
        tiny_synthetic, 2, DDPStrategy(process_group_backend="gloo", start_method="spawn")
    )
    assert set(single) == set(ddp) and "val/f1" in single
    for key in ("val/acc", "val/f1", "val/precision", "val/recall", "val/macro_f1"):
        assert ddp[key] == pytest.approx(single[key], abs=1e-6), key
    assert ddp["val/loss"] == pytest.approx(single["val/loss"], rel=1e-4)
