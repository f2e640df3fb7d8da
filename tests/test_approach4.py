"""Approach 4 end to end on the tiny synthetic dataset: fit, export, stream, simulate."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import torch

from walkintent.config import experiment_config, load_config, with_overrides
from walkintent.data.cache import FrameCache
from walkintent.data.datasets import TrialWindowDataset
from walkintent.errors import ConfigError
from walkintent.export import load_exported
from walkintent.models.temporal import StatefulModel, TemporalDecoder
from walkintent.online import StreamingDecoder
from walkintent.run.fit import fit
from walkintent.run.folder import RunFolder
from walkintent.run.recipe import load_classifier
from walkintent.run.source import streaming_decoder
from walkintent.tasks import TemporalClassifier

TINY4 = {
    "seed": 2,
    "temporal.inputs": "frames",  # the window encoder (the default decodes kinematics)
    "split.val": [2],
    "split.test": [3],
    "data.image_size": 32,
    "data.batch_size": 2,
    "data.num_workers": 0,
    "trainer.max_epochs": 1,
    "trainer.limit_train_batches": 3,
    "trainer.limit_val_batches": 2,
    "trainer.accelerator": "cpu",
    "trainer.devices": 1,
    "trainer.log_every_n_steps": 1,
    "callbacks.precise_bn_batches": 1,
    "model.name": "resnet18",
    "temporal.hidden": 16,
    "temporal.layers": 2,
    "temporal.clip_len": 12,
    "temporal.eval_clip_len": 24,
    "export.formats": ["torchscript", "export"],
}


def tiny4(**extra: Any) -> dict[str, Any]:
    return with_overrides(load_config("approach4"), {**TINY4, **extra})


@pytest.fixture(scope="module")
def run4(tiny_synthetic: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    run_dir = tmp_path_factory.mktemp("runs") / "a4"
    fit(tiny4(), data_dir=tiny_synthetic, out=run_dir, progress=False)
    return run_dir


@pytest.mark.slow  # 20-170 s measured in the quick loop (2026-12-22, load 3-4)
def test_fit_approach4_writes_a_run_with_a_per_step_export(run4: Path) -> None:
    run = RunFolder(run4)
    assert run.state() == "finished"
    metrics = json.loads((run4 / "metrics.json").read_text())
    assert metrics["approach"] == 4
    for part in ("val", "test"):
        assert 0.0 <= metrics[part]["acc"] <= 1.0
        assert np.asarray(metrics[part]["confusion"]).shape == (4, 4)
    assert metrics["temporal"]["warmup"] == 6  # receptive field 7 - 1
    assert metrics["temporal"]["receptive_field"] == 7
    contract = json.loads((run4 / "contract.json").read_text())
    assert contract["contract"]["stateful"] is True
    assert contract["exports"]["torchscript"]["per_step"] is True
    module = load_classifier(run)
    assert isinstance(module, TemporalClassifier) and isinstance(module.net, TemporalDecoder)
    assert (run4 / "curves.png").is_file()


def _trial_stream(run4: Path, data: Path, contract: Any) -> TrialWindowDataset:
    from walkintent.data.api import load_recordings

    recordings = load_recordings(data)
    trial = recordings.trials_of([3])[0]
    return TrialWindowDataset(
        trial, FrameCache().trial_frames(trial), contract.input_form, contract.image_size,
        None, contract.window,
    )  # fmt: skip


@pytest.mark.slow  # 20-170 s measured in the quick loop (2026-12-22, load 3-4)
@pytest.mark.parametrize("source", ["checkpoint", "model.pt2", "model.ts"])
def test_streaming_a_trial_equals_the_batched_clip_forward(
    run4: Path, tiny_synthetic: Path, source: str
) -> None:
    """Frame by frame through the StreamingDecoder (eager or exported) = one clip forward."""
    net = load_classifier(RunFolder(run4)).net
    if source == "checkpoint":
        decoder = streaming_decoder(run4, checkpoint=True)
    else:
        decoder = StreamingDecoder.from_exported(run4 / source)
        assert isinstance(load_exported(run4 / source).model, StatefulModel)
    stream = _trial_stream(run4, tiny_synthetic, decoder.contract)
    frames = stream.cached.frames()
    decoder.reset()
    probs = [d.probabilities for d in (decoder.push(f, i / 15) for i, f in enumerate(frames)) if d]
    clip = torch.stack([stream[i][0] for i in range(len(stream))])[None]
    with torch.no_grad():
        want = torch.softmax(net.eval()(clip)[0], dim=1).numpy()
    assert np.allclose(np.asarray(probs), want, atol=1e-4)
    # a second pass after reset gives the same decisions: the state was reset
    decoder.reset()
    again = [d.probabilities for d in (decoder.push(f, i / 15) for i, f in enumerate(frames)) if d]
    assert np.allclose(again, probs, atol=1e-6)


@pytest.mark.slow  # 20-170 s measured in the quick loop (2026-12-22, load 3-4)
def test_simulate_trials_with_the_filter_on_an_approach4_run(run4: Path, tmp_path: Path) -> None:
    from walkintent.replay.run import run_replay

    summary = run_replay(run4, out=tmp_path / "sim", rule="filter", plots=False)
    assert summary["rule"] == "filter"
    assert summary["trials"] == 12  # participant 3's trials
    assert (tmp_path / "sim" / "trials.csv").is_file()


def test_approach4_config_checks() -> None:
    with pytest.raises(ConfigError, match="temporal"):
        with_overrides(load_config("approach2"), {"temporal.head": "gru"})
    with pytest.raises(ConfigError, match="temporal.head"):
        tiny4(**{"temporal.head": "lstm"})
    with pytest.raises(ConfigError, match="warm-up"):
        from walkintent.run.recipe import clip_options

        # warm-up 6 needs clips > 6
        clip_options(experiment_config(tiny4(**{"temporal.clip_len": 6})).temporal)


def test_focus_during_fit_is_refused_for_approach4(tiny_synthetic: Path, tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="focus"):
        fit(tiny4(**{"focus.every_n_epochs": 1}), data_dir=tiny_synthetic, out=tmp_path / "f",
            progress=False)  # fmt: skip


@pytest.mark.slow  # 20-170 s measured in the quick loop (2026-12-22, load 3-4)
def test_init_from_an_approach2_run(tiny_synthetic: Path, tmp_path: Path) -> None:
    """The encoder starts from an approach-2 run's best checkpoint (same backbone)."""
    base = with_overrides(
        load_config("approach2"),
        {k: v for k, v in TINY4.items() if not k.startswith("temporal.")}
        | {"data.batch_size": 8, "export.formats": ["torchscript"]},
    )
    a2 = tmp_path / "a2"
    fit(base, data_dir=tiny_synthetic, out=a2, progress=False)
    from walkintent.run.recipe import build_datamodule, preprocessing_contract, temporal_module

    config = experiment_config(tiny4(**{"temporal.init_from": str(a2)}))
    dm = build_datamodule(config, tiny_synthetic)
    module = temporal_module(config, preprocessing_contract(config, dm))
    source = load_classifier(RunFolder(a2)).net.state_dict()
    for key, value in source.items():
        assert torch.equal(module.net.encoder.state_dict()[key], value), key
    assert module.hparams.model_spec["encoder_from"].endswith(".ckpt")


@pytest.mark.slow  # 20-170 s measured in the quick loop (2026-12-22, load 3-4)
def test_batched_replay_of_a_run_runs_the_clip_forward_of_its_checkpoint(
    run4: Path, tmp_path: Path
) -> None:
    """The run's export is per-step: the batched replay takes the best checkpoint's clip forward
    instead, and decides as the streamed export does."""
    from test_replay_batched import assert_same_csv, assert_same_summary

    from walkintent.replay.run import run_replay

    common = {"rule": "filter", "plots": False, "threads": 1}
    streamed = run_replay(run4, out=tmp_path / "s", stream=True, **common)
    batched = run_replay(run4, out=tmp_path / "b", **common)
    assert batched["replay"]["network"].startswith("clip forward")
    assert "best checkpoint" in batched["replay"]["network"]
    assert_same_summary(batched, streamed)
    for name in ("trials.csv", "rules.csv"):
        assert_same_csv(tmp_path / "b" / name, tmp_path / "s" / name)
