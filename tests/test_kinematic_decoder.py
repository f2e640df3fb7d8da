"""Approach 4 on kinematics (``temporal.inputs: kinematics``): config, the decoder's streaming
and per-step exports, fit → simulate-trials, the reports against JOY and the true onsets per
speed, and the kinematic ceiling (present with the generator's truth, absent without)."""

from __future__ import annotations

import csv
import json
import shutil
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import torch

from walkintent.config import load_config, validate, with_overrides
from walkintent.errors import ConfigError
from walkintent.models import get_model
from walkintent.models.kinematic import KinematicDecoder
from walkintent.models.temporal import StatefulModel, stateful_model
from walkintent.replay.run import run_replay
from walkintent.run.fit import fit
from walkintent.run.folder import RunFolder
from walkintent.run.recipe import load_classifier

TINYK = {
    "seed": 3,
    "split.val": [2],
    "split.test": [3],
    "data.batch_size": 8,
    "trainer.max_epochs": 1,
    "trainer.limit_train_batches": 4,
    "trainer.accelerator": "cpu",
    "trainer.devices": 1,
    "trainer.log_every_n_steps": 1,
    "temporal.kinematics": "truth",
    "temporal.hidden": 16,
    "temporal.layers": 2,
    "temporal.clip_len": 24,
    "temporal.eval_clip_len": 48,
    "export.formats": ["torchscript", "onnx"],
}


def tinyk(**extra: Any) -> dict[str, Any]:
    return with_overrides(load_config("approach4", preset="quick"), {**TINYK, **extra})


@pytest.fixture(scope="module")
def runk(tiny_synthetic: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    run_dir = tmp_path_factory.mktemp("runs") / "k"
    fit(tinyk(), data_dir=tiny_synthetic, out=run_dir, progress=False)
    return run_dir


# ------------------------------------------------------------------------------------- config


def test_temporal_inputs_are_validated() -> None:
    base = load_config("approach4")
    assert base["temporal"]["inputs"] == "kinematics"  # the early-cue decoder is the default
    with pytest.raises(ConfigError, match="temporal.inputs must be one of frames, kinematics"):
        validate(with_overrides(base, {"temporal.inputs": "pixels"}))
    with pytest.raises(ConfigError, match="temporal.kinematics must be one of depth, truth"):
        validate(with_overrides(base, {"temporal.kinematics": "imu"}))
    with pytest.raises(ConfigError, match="kinematics-only decoder .* has none"):
        validate(with_overrides(base, {"temporal.init_from": "runs/approach2"}))
    with pytest.raises(ConfigError, match="pelvis exists only in the generator's truth"):
        validate(with_overrides(base, {"temporal.pelvis": True}))
    with pytest.raises(ConfigError, match=r"temporal.min_valid must be in \[0, 1\]"):
        validate(with_overrides(base, {"temporal.min_valid": -0.1}))
    frames = validate(with_overrides(base, {"temporal.inputs": "frames",
                                            "temporal.init_from": "runs/a2"}))  # fmt: skip
    assert frames["temporal"]["init_from"] == "runs/a2"
    assert load_config("approach4", preset="quick-frames")["temporal"]["inputs"] == "frames"


# ------------------------------------------------------------------------------ the decoder


@pytest.mark.parametrize("head", ["tcn", "gru"])
def test_streaming_equals_the_clip_forward(head: str) -> None:
    torch.manual_seed(0)
    net = get_model("kinematic_decoder", num_features=6, head=head, hidden=8, layers=2)
    assert isinstance(net, KinematicDecoder)
    net.set_normalisation(torch.arange(6.0), torch.full((6,), 2.0))
    net.eval()
    clip = net.example_clip(30, torch.Generator().manual_seed(1))
    assert torch.isnan(clip).any()  # missing values are part of the check
    with torch.no_grad():
        want = net(clip)[0]
    stream = stateful_model(net)
    got = torch.cat([stream(clip[:, t]) for t in range(clip.shape[1])])
    assert torch.isfinite(want).all()
    torch.testing.assert_close(got, want, atol=1e-5, rtol=0)
    stream.reset()  # a new stream starts from the zero state again
    torch.testing.assert_close(stream(clip[:, 0]), want[:1], atol=1e-5, rtol=0)


def test_missing_values_are_flagged_not_guessed() -> None:
    net = get_model("kinematic_decoder", num_features=2, hidden=4, layers=1)
    net.set_normalisation([1.0, 10.0], [2.0, 0.0])  # std 0 is taken as 1
    x = torch.tensor([[3.0, float("nan")]])
    encoded = net.encode(x)
    torch.testing.assert_close(encoded, torch.tensor([[1.0, 0.0, 1.0, 0.0]]))


def test_an_outage_answers_no_measurement_and_the_rules_keep_their_decision() -> None:
    from walkintent.online.rules import decision_rule
    from walkintent.replay.streaming import apply_rule

    torch.manual_seed(2)
    gated = get_model("kinematic_decoder", num_features=4, hidden=8, layers=2, min_valid=0.5)
    plain = get_model("kinematic_decoder", num_features=4, hidden=8, layers=2)
    plain.load_state_dict(gated.state_dict())
    gated.eval(), plain.eval()
    clip = torch.randn(1, 12, 4)
    clip[0, 5:9] = float("nan")  # an outage: nothing measured
    clip[0, 3, :2] = float("nan")  # half measured: still evidence (0.5 >= min_valid)
    clip[0, 10, :3] = float("nan")  # a quarter measured: none
    with torch.no_grad():
        got, want = gated(clip)[0], plain(clip)[0]
    none = torch.tensor([t in (5, 6, 7, 8, 10) for t in range(12)])
    assert (got[none] == 0).all()  # zero logits: the uniform distribution
    torch.testing.assert_close(got[~none], want[~none])
    assert not torch.allclose(want[none], torch.zeros_like(want[none]))  # 0 = the head's guess
    stream = stateful_model(gated)  # the streamed steps gate the same ticks
    steps = torch.cat([stream(clip[:, t]) for t in range(12)])
    torch.testing.assert_close(steps, got, atol=1e-5, rtol=0)
    with pytest.raises(ConfigError, match="min_valid must be in"):
        get_model("kinematic_decoder", num_features=4, min_valid=1.5)

    # a clear walk, then the outage: both rules keep walk through the uniform windows
    probs = np.tile([0.05, 0.85, 0.05, 0.05], (40, 1))
    probs[20:] = 0.25
    times = np.arange(40) / 15.0
    for name in ("paper", "filter"):
        assert (apply_rule(decision_rule(name), probs, times) == 1).all(), name
    assert (apply_rule(decision_rule("none"), probs, times)[20:] == 0).all()  # raw: argmax


def test_fit_writes_a_kinematic_run_with_verified_per_step_exports(runk: Path) -> None:
    from walkintent.export import load_exported

    metrics = json.loads((runk / "metrics.json").read_text())
    assert metrics["approach"] == 4 and 0.0 <= metrics["test"]["acc"] <= 1.0
    contract = json.loads((runk / "contract.json").read_text())
    assert contract["contract"]["input_stream"] == "kinematics"
    assert contract["contract"]["kinematics"] == "truth"
    names = contract["contract"]["kinematic_features"]
    from walkintent.kinematics.features import LEG_FEATURES

    assert tuple(names) == LEG_FEATURES  # legs only: no odometry, no pelvis by default
    assert contract["input_shape"] == [1, len(names)]
    for fmt in ("torchscript", "onnx"):
        assert contract["exports"][fmt]["verified"] is True
        assert contract["exports"][fmt]["max_abs_diff"] <= 1e-4
    net = load_classifier(RunFolder(runk)).net.eval()
    assert isinstance(net, KinematicDecoder)
    assert net.min_valid == load_config("approach4")["temporal"]["min_valid"] > 0
    clip = net.example_clip(20, torch.Generator().manual_seed(5))
    with torch.no_grad():
        want = net(clip)[0]
    assert (want[10::3] == 0).all()  # the example clip's outage ticks: "no measurement"
    for name in ("model.ts", "model.onnx"):
        model = load_exported(runk / name).model
        assert isinstance(model, StatefulModel)
        got = torch.cat([torch.as_tensor(model(clip[:, t])) for t in range(20)])
        torch.testing.assert_close(got.float(), want, atol=1e-4, rtol=0)


@pytest.mark.slow
def test_int8_per_step_export_of_the_kinematic_decoder(runk: Path, tmp_path: Path) -> None:
    from walkintent.export import load_exported
    from walkintent.export.int8 import export_int8
    from walkintent.run.export import calibration_datamodule

    run = tmp_path / "k"
    shutil.copytree(runk, run)
    data = calibration_datamodule(RunFolder(run), None)
    record = export_int8(run, data, calibration=64, tolerance_points=100.0)
    assert record["verified"] and record["per_step"]
    model = load_exported(run / "model.int8.onnx").model
    assert isinstance(model, StatefulModel)
    net_out = model(torch.zeros(1, len(json.loads((run / "contract.json").read_text())
                                        ["contract"]["kinematic_features"])))  # fmt: skip
    assert torch.as_tensor(net_out).shape == (1, 4)


# ---------------------------------------------------------------------------- simulate-trials


def test_simulation_of_a_kinematic_run_reports_joy_onsets_per_speed_and_the_ceiling(
    runk: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    from walkintent.replay import ceiling as ceiling_module

    for key, value in (("trainer.max_epochs", 1), ("trainer.limit_train_batches", 4),
                       ("temporal.hidden", 16), ("temporal.layers", 2)):  # fmt: skip
        monkeypatch.setitem(ceiling_module.CEILING_OVERRIDES, key, value)  # a small ceiling
    out = tmp_path / "sim"
    assert "ceiling" not in run_replay(runk, out=out, plots=False)  # a library call asks
    s = run_replay(runk, out=out, plots=False, ceiling=True, force=True)
    assert s["inputs"] == "kinematics" and s["rule"] == "filter"  # the kinematic default
    decisions = list(csv.DictReader((out / "decisions.csv").open()))
    assert len(decisions) == sum(1 for _ in decisions) > 0
    for name in ("none", "paper", "filter"):
        entry = s["by_rule"][name]
        for block in (entry, entry["onsets"]):  # against JOY, against the true onsets
            for key in ("acc", "ia", "within_window", "missed", "false_switches_per_trial",
                        "frame_map"):  # fmt: skip
                assert key in block
            assert set(block["delays"]) == {"walk", "turn", "walk_after_turn", "stop"}
        assert (
            set(entry["by_speed"]) == {f"{v:g}" for v in {0.5, 0.7, 1.0}} & set(entry["by_speed"])
            and entry["by_speed"]
        )
        for group in entry["by_speed"].values():
            assert "within_window" in group and "within_window" in group["onsets"]
    # the simulated rule's by_rule entry is the top level's
    assert s["by_rule"]["filter"]["within_window"] == s["within_window"]
    # the ceiling: synthetic only, trained on the run's train split, the same rules
    ceiling = s["ceiling"]
    assert ceiling["synthetic_only"] is True and "synthetic only" in ceiling["label"]
    assert 3 not in ceiling["train_participants"] and 3 not in ceiling["val_participants"]
    assert set(ceiling["by_rule"]) == {"none", "paper", "filter"}
    from walkintent.kinematics.features import LEG_FEATURES

    assert tuple(ceiling["inputs"]) == LEG_FEATURES  # the legs, perfectly measured
    rules = list(csv.DictReader((out / "rules.csv").open()))
    assert [r["rule"] for r in rules] == ["none", "paper", "filter", "ceiling none",
                                          "ceiling paper", "ceiling filter"]  # fmt: skip
    assert rules[0]["onset_within_window"] != ""
    trials = list(csv.DictReader((out / "trials.csv").open()))
    assert {"none_acc", "paper_onset_within_window", "filter_onset_delay_stop_s"} <= set(trials[0])
    # the ceiling is reused while its config is unchanged
    stamp = (out / "ceiling" / "metrics.json").stat().st_mtime_ns
    run_replay(runk, out=out, plots=False, force=True, ceiling=True)
    assert (out / "ceiling" / "metrics.json").stat().st_mtime_ns == stamp


def test_batched_and_streamed_kinematic_replays_agree(runk: Path, tiny_synthetic: Path) -> None:
    from walkintent.data.api import load_recordings
    from walkintent.online.rules import decision_rule
    from walkintent.replay.kinematic import load_kinematic_model, replay_kinematic_trial

    trial = load_recordings(tiny_synthetic).trials_of([3])[0]
    rule = decision_rule("filter")
    eager = load_kinematic_model(runk)
    batched = replay_kinematic_trial(eager, trial, rule)
    streamed = replay_kinematic_trial(eager, trial, rule, stream=True)
    onnx = replay_kinematic_trial(load_kinematic_model(runk / "model.onnx"), trial, rule)
    for other in (streamed, onnx):
        np.testing.assert_allclose(other.probabilities, batched.probabilities, atol=1e-5)
        np.testing.assert_array_equal(other.post, batched.post)
    assert batched.onset_delays is not None


@pytest.mark.slow  # 20-170 s measured in the quick loop (2026-12-22, load 3-4)
def test_no_truth_means_no_ceiling(
    tiny_synthetic: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Real recordings have no truth: a kinematic run (here on a stand-in stream) simulates
    without a ceiling."""
    from kinematic_fakes import fake_stream

    import walkintent.kinematics.clips as kinematic_clips

    monkeypatch.setattr(kinematic_clips, "kinematic_stream", fake_stream)
    data = tmp_path / "no-truth"
    shutil.copytree(tiny_synthetic, data, ignore=shutil.ignore_patterns("truth"))
    run = tmp_path / "run"
    config = tinyk(**{"temporal.kinematics": "depth", "export.formats": ["torchscript"]})
    fit(config, data_dir=data, out=run, progress=False)
    s = run_replay(run, out=tmp_path / "sim", plots=False, ceiling=True)
    assert "ceiling" not in s and s["within_window"] is not None
    assert not (tmp_path / "sim" / "ceiling").exists()
    rules = [r["rule"] for r in csv.DictReader((tmp_path / "sim" / "rules.csv").open())]
    assert rules == ["none", "paper", "filter"]


def test_bench_latency_counts_the_depth_geometry_in_the_whole_decision(runk: Path) -> None:
    from walkintent.bench.kinematic import bench_kinematic_latency, is_kinematic_target

    assert is_kinematic_target(runk) and is_kinematic_target(runk / "model.onnx")
    report = bench_kinematic_latency(runk, decisions=6, warmup=1, threads=1)
    names = [row.runtime for row in report.rows]
    assert names == ["eager", "torchscript", "onnxruntime"]
    for row in report.rows:
        assert row.decisions == 6
        # the whole decision holds the geometry and the step: more than the step alone
        assert row.median_ms > row.network_median_ms > 0
    assert report.preprocess_median_ms > 0 and report.input_form == "kinematics"
    assert "leg geometry" in report.notes[0]
