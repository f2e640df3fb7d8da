"""Trial simulations on the tiny synthetic dataset: wiring, files, an oracle, errors, the CLI."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np
import pytest
import torch
from torch import nn
from typer.testing import CliRunner

from walkintent.data.cache import FrameCache
from walkintent.data.datasets import TrialWindowDataset
from walkintent.data.format import open_dataset
from walkintent.errors import ConfigError, OutputExistsError
from walkintent.export import PreprocessingContract, export_model
from walkintent.online import PostProcessor, StreamingDecoder, decision_rule
from walkintent.replay.run import run_simulation, trial_streams
from walkintent.replay.simulate import simulate_trial

SIZE = 32  # tiny_synthetic's frames


def contract() -> PreprocessingContract:
    return PreprocessingContract(input_form="dif", image_size=16, model="tiny", extra={
        "frame_size": [SIZE, SIZE]})  # fmt: skip


class TinyNet(nn.Module):
    def __init__(self) -> None:
        super().__init__()
        torch.manual_seed(0)
        self.conv = nn.Conv2d(3, 4, 3, stride=2)
        self.head = nn.Linear(4, 4)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.head(self.conv(x).mean(dim=(2, 3)) * 20.0)


class Oracle(nn.Module):
    """Answers the ground truth of each successive window (the test's labels, in order)."""

    def __init__(self, labels: np.ndarray) -> None:
        super().__init__()
        self.labels = [int(v) for v in labels]
        self.i = 0

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        out = torch.full((1, 4), -10.0)
        out[0, self.labels[self.i]] = 10.0
        self.i += 1
        return out


@pytest.fixture(scope="module")
def model_file(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("export")
    export_model(TinyNet(), torch.rand(2, 3, 16, 16), out, contract(), ("torchscript",))
    return out / "model.ts"


def _stream(data: Path, trial_index: int = 0) -> TrialWindowDataset:
    rec = open_dataset(data)
    decoder = StreamingDecoder(TinyNet(), contract())
    return trial_streams(rec, [3], decoder, FrameCache())[trial_index]


def test_oracle_scores_perfectly_and_detects_on_time(tiny_synthetic: Path) -> None:
    stream = _stream(tiny_synthetic)
    oracle = Oracle(stream.labels)
    result = simulate_trial(StreamingDecoder(oracle, contract(), PostProcessor(0.0)), stream)
    assert oracle.i == len(stream) == result.target.size
    np.testing.assert_allclose(result.times_s, stream.times_s)
    assert result.acc_raw == result.acc_post == 1.0
    for key in ("ia", "wia", "ip", "cip"):
        assert result.means[key] == pytest.approx(1.0)
    assert set(result.delays) == {"walk", "turn", "walk_after_turn", "stop"}
    assert all(d == pytest.approx(0.0) for d in result.delays.values())
    # synthetic data: the delays against the true onsets exist; JOY lags the intention
    assert result.onset_delays is not None and set(result.onset_delays) == set(result.delays)


def test_decisions_match_a_batched_run(tiny_synthetic: Path) -> None:
    stream = _stream(tiny_synthetic, 1)
    net = TinyNet().eval()
    result = simulate_trial(StreamingDecoder(net, contract()), stream)
    with torch.no_grad():
        batch = torch.stack([stream[i][0] for i in range(len(stream))])
        probs = torch.softmax(net(batch), dim=1).numpy()
    np.testing.assert_allclose(result.probabilities, probs, atol=1e-5)
    np.testing.assert_array_equal(result.raw, probs.argmax(axis=1))
    np.testing.assert_array_equal(result.target, stream.labels)


def test_run_simulation_writes_every_file(tiny_synthetic: Path, model_file: Path, tmp_path: Path):
    out = tmp_path / "sim"
    summary = run_simulation(model_file, data_dir=tiny_synthetic, out=out, test="3")
    assert summary["trials"] == 12 and summary["participants"] == [3]
    for key in ("ia", "wia", "ip", "cip", "acc_raw", "acc_post", "within_budget"):
        assert 0.0 <= summary[key] <= 1.0
    assert set(summary["delays"]) == {"walk", "turn", "walk_after_turn", "stop"}
    assert "onset" in summary and summary["by_speed"]
    assert summary["latency_ms"]["median"] > 0
    with open(out / "trials.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == 12 and {"acc_post", "delay_turn_s", "onset_delay_stop_s"} <= set(rows[0])
    with open(out / "decisions.csv", newline="") as f:
        decisions = list(csv.DictReader(f))
    assert len(decisions) == sum(int(r["decisions"]) for r in rows)
    assert len(list((out / "trials").glob("*.png"))) == 12 and (out / "delays.png").is_file()
    assert json.loads((out / "summary.json").read_text())["trials"] == 12
    # the same model and trials give the same numbers; an existing result needs --force
    with pytest.raises(OutputExistsError):
        run_simulation(model_file, data_dir=tiny_synthetic, out=out, test="3")
    first = (out / "trials.csv").read_text()
    run_simulation(model_file, data_dir=tiny_synthetic, out=out, test="3", force=True, plots=False)
    assert (out / "trials.csv").read_text() == first


def test_missing_participants_and_sources_are_one_line_errors(
    tiny_synthetic: Path, model_file: Path, tmp_path: Path
) -> None:
    with pytest.raises(ConfigError, match="no participant 9"):
        run_simulation(model_file, data_dir=tiny_synthetic, out=tmp_path / "a", test="9")
    with pytest.raises(ConfigError, match="no participant 8, 11, 15"):  # the paper's default
        run_simulation(model_file, data_dir=tiny_synthetic, out=tmp_path / "b")
    with pytest.raises(ConfigError, match="no such run folder or model file"):
        run_simulation(tmp_path / "nothing.ts", data_dir=tiny_synthetic)


def test_cli(tiny_synthetic: Path, model_file: Path, tmp_path: Path) -> None:
    from walkintent_cli.main import app

    out = tmp_path / "cli"
    args = ["simulate-trials", str(model_file), "--data", str(tiny_synthetic), "--out", str(out)]
    result = CliRunner().invoke(app, [*args, "--test", "3", "--quiet", "--no-plots"])
    assert result.exit_code == 0, result.output
    assert "12 trials: IA" in result.output and "median delays" in result.output
    assert not (out / "trials").exists()
    again = CliRunner().invoke(app, [*args, "--test", "3", "--quiet"])
    assert again.exit_code == 2 and again.output.startswith("error:") and "--force" in again.output


def test_rules_filter_and_none(tiny_synthetic: Path, model_file: Path, tmp_path: Path) -> None:
    """--rule filter on the tiny data: the summary records the rule; the raw decisions are the
    paper rule's (only the accepted class differs); rule none gives post == raw; the CLI too."""
    from walkintent_cli.main import app

    summary = run_simulation(
        model_file, data_dir=tiny_synthetic, out=tmp_path / "f", test="3", rule="filter",
        rule_params={"dwell_s": 1.0}, plots=False,
    )  # fmt: skip
    assert summary["rule"] == "filter" and summary["min_duration_s"] is None
    assert summary["rule_params"]["dwell_s"] == 1.0 and summary["trials"] == 12
    assert 0.0 <= summary["acc_post"] <= 1.0
    stream = _stream(tiny_synthetic)
    raw = simulate_trial(StreamingDecoder(TinyNet(), contract(), decision_rule("none")), stream)
    np.testing.assert_array_equal(raw.post, raw.raw)
    filtered = simulate_trial(
        StreamingDecoder(TinyNet(), contract(), rule=decision_rule("filter")), stream
    )
    np.testing.assert_array_equal(filtered.raw, raw.raw)
    pairs = set(zip(filtered.post[:-1].tolist(), filtered.post[1:].tolist(), strict=True))
    assert not pairs & {(2, 3), (3, 2)}
    out = tmp_path / "cli"
    args = ["simulate-trials", str(model_file), "--data", str(tiny_synthetic), "--out", str(out)]
    opts = ["--test", "3", "--quiet", "--no-plots", "--rule", "none"]
    result = CliRunner().invoke(app, [*args, *opts])
    assert result.exit_code == 0, result.output
    saved = json.loads((out / "summary.json").read_text())
    assert saved["rule"] == "none" and saved["acc_post"] == saved["acc_raw"]
    bad = CliRunner().invoke(app, [*args, "--test", "3", "--rule", "viterbi", "--force"])
    assert bad.exit_code != 0 and "unknown decision rule 'viterbi'" in bad.output
