"""Trial simulations on the tiny synthetic dataset: wiring, files, an oracle, errors, the CLI."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np
import pytest
import torch
from conftest import TinyCNN
from sklearn.metrics import average_precision_score
from torch import nn
from typer.testing import CliRunner

import walkintent.replay.run as replay_run
from walkintent.data.cache import FrameCache
from walkintent.data.datasets import TrialWindowDataset
from walkintent.data.format import open_dataset
from walkintent.data.schema import CLASSES
from walkintent.errors import ConfigError, OutputExistsError
from walkintent.export import PreprocessingContract, export_model
from walkintent.online import PostProcessor, StreamingDecoder, decision_rule
from walkintent.replay.delays import false_switches, within_window
from walkintent.replay.report import summarize_results
from walkintent.replay.run import compare_rules, run_replay, trial_streams
from walkintent.replay.scoring import rule_report
from walkintent.replay.streaming import reapply_rule, stream_trial

SIZE = 32  # tiny_synthetic's frames


def contract() -> PreprocessingContract:
    return PreprocessingContract(input_form="dif", image_size=16, model="tiny", extra={
        "frame_size": [SIZE, SIZE]})  # fmt: skip


def tiny_net() -> TinyCNN:
    """The network of these tests: 4 channels, stride 2."""
    return TinyCNN(4, stride=2)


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


class NoisyOracle(nn.Module):
    """The ground truth of each successive window plus seeded noise: decisions that flicker,
    so the decision rules disagree (the same seed gives the same probabilities)."""

    def __init__(self, labels: np.ndarray, seed: int = 0, noise: float = 1.6) -> None:
        super().__init__()
        self.labels = [int(v) for v in labels]
        self.rng = np.random.default_rng(seed)
        self.noise = noise
        self.i = 0

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        logits = self.rng.normal(0.0, self.noise, size=(1, 4))
        logits[0, self.labels[self.i]] += 2.5
        self.i += 1
        return torch.from_numpy(logits).float()


@pytest.fixture(scope="module")
def model_file(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("export")
    export_model(tiny_net(), torch.rand(2, 3, 16, 16), out, contract(), ("torchscript",))
    return out / "model.ts"


def _stream(data: Path, trial_index: int = 0) -> TrialWindowDataset:
    rec = open_dataset(data)
    decoder = StreamingDecoder(tiny_net(), contract())
    return trial_streams(rec, [3], decoder, FrameCache())[trial_index]


def test_oracle_scores_perfectly_and_detects_on_time(tiny_synthetic: Path) -> None:
    stream = _stream(tiny_synthetic)
    oracle = Oracle(stream.labels)
    result = stream_trial(StreamingDecoder(oracle, contract(), PostProcessor(0.0)), stream)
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
    net = tiny_net().eval()
    result = stream_trial(StreamingDecoder(net, contract()), stream)
    with torch.no_grad():
        batch = torch.stack([stream[i][0] for i in range(len(stream))])
        probs = torch.softmax(net(batch), dim=1).numpy()
    np.testing.assert_allclose(result.probabilities, probs, atol=1e-5)
    np.testing.assert_array_equal(result.raw, probs.argmax(axis=1))
    np.testing.assert_array_equal(result.target, stream.labels)


def test_run_replay_writes_every_file(tiny_synthetic: Path, model_file: Path, tmp_path: Path):
    out = tmp_path / "sim"
    summary = run_replay(model_file, data_dir=tiny_synthetic, out=out, test="3")
    assert summary["trials"] == 12 and summary["participants"] == [3]
    for key in ("ia", "wia", "ip", "cip", "acc_raw", "acc_post", "within_budget"):
        assert 0.0 <= summary[key] <= 1.0
    assert set(summary["delays"]) == {"walk", "turn", "walk_after_turn", "stop"}
    assert "onset" in summary and summary["by_speed"]
    assert summary["replay"]["mode"] == "batched" and summary["latency_ms"]["median"] is None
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
        run_replay(model_file, data_dir=tiny_synthetic, out=out, test="3")
    first = (out / "trials.csv").read_text()
    run_replay(model_file, data_dir=tiny_synthetic, out=out, test="3", force=True, plots=False)
    assert (out / "trials.csv").read_text() == first


def test_missing_participants_and_sources_are_one_line_errors(
    tiny_synthetic: Path, model_file: Path, tmp_path: Path
) -> None:
    with pytest.raises(ConfigError, match="no participant 9"):
        run_replay(model_file, data_dir=tiny_synthetic, out=tmp_path / "a", test="9")
    with pytest.raises(ConfigError, match="no participant 8, 11, 15"):  # the paper's default
        run_replay(model_file, data_dir=tiny_synthetic, out=tmp_path / "b")
    with pytest.raises(ConfigError, match="no such run folder or model file"):
        run_replay(tmp_path / "nothing.ts", data_dir=tiny_synthetic)


def test_cli(
    tiny_synthetic: Path, model_file: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """The CLI's defaults: the kinematic ceiling is on (synthetic data with the truth), reported
    as absent when it cannot be trained; a second run refuses to overwrite."""
    from walkintent_cli.main import app

    from walkintent.replay import ceiling as ceiling_module

    for key, value in (("trainer.max_epochs", 1), ("trainer.limit_train_batches", 2),
                       ("temporal.hidden", 8), ("temporal.layers", 1)):  # fmt: skip
        monkeypatch.setitem(ceiling_module.CEILING_OVERRIDES, key, value)  # a small ceiling
    out = tmp_path / "cli"
    args = ["simulate-trials", str(model_file), "--data", str(tiny_synthetic), "--out", str(out)]
    result = CliRunner().invoke(app, [*args, "--test", "3", "--quiet", "--no-plots"])
    assert result.exit_code == 0, result.output
    assert "12 trials: IA" in result.output and "median delays" in result.output
    # a model file has no split: the paper's cannot be resolved on 3 participants, so no
    # ceiling, and the summary and the output say why (a run folder's split: test_kinematic_*)
    saved = json.loads((out / "summary.json").read_text())
    assert "ceiling" not in saved and "the paper's split needs" in saved["ceiling_absent"]
    assert "no kinematic ceiling: no split to train it on" in result.output
    assert not (out / "trials").exists()
    again = CliRunner().invoke(app, [*args, "--test", "3", "--quiet"])
    assert again.exit_code == 2 and again.output.startswith("error:") and "--force" in again.output


def test_rules_filter_and_none(tiny_synthetic: Path, model_file: Path, tmp_path: Path) -> None:
    """--rule filter on the tiny data: the summary records the rule; the raw decisions are the
    paper rule's (only the accepted class differs); rule none gives post == raw; the CLI too."""
    from walkintent_cli.main import app

    summary = run_replay(
        model_file, data_dir=tiny_synthetic, out=tmp_path / "f", test="3", rule="filter",
        rule_params={"dwell_s": 1.0}, plots=False,
    )  # fmt: skip
    assert summary["rule"] == "filter" and summary["min_duration_s"] is None
    assert summary["rule_params"]["dwell_s"] == 1.0 and summary["trials"] == 12
    assert 0.0 <= summary["acc_post"] <= 1.0
    stream = _stream(tiny_synthetic)
    raw = stream_trial(StreamingDecoder(tiny_net(), contract(), decision_rule("none")), stream)
    np.testing.assert_array_equal(raw.post, raw.raw)
    filtered = stream_trial(
        StreamingDecoder(tiny_net(), contract(), rule=decision_rule("filter")), stream
    )
    np.testing.assert_array_equal(filtered.raw, raw.raw)
    pairs = set(zip(filtered.post[:-1].tolist(), filtered.post[1:].tolist(), strict=True))
    assert not pairs & {(2, 3), (3, 2)}
    out = tmp_path / "cli"
    args = ["simulate-trials", str(model_file), "--data", str(tiny_synthetic), "--out", str(out)]
    opts = ["--test", "3", "--quiet", "--no-plots", "--rule", "none", "--no-ceiling"]
    result = CliRunner().invoke(app, [*args, *opts])
    assert result.exit_code == 0, result.output
    saved = json.loads((out / "summary.json").read_text())
    assert saved["rule"] == "none" and saved["acc_post"] == saved["acc_raw"]
    bad = CliRunner().invoke(app, [*args, "--test", "3", "--rule", "viterbi", "--force"])
    assert bad.exit_code != 0 and "unknown decision rule 'viterbi'" in bad.output


RULE_CASES = [
    ("none", {}),
    ("paper", {}),
    ("paper", {"min_duration_s": 0.5}),
    ("filter", {}),
    ("filter", {"dwell_s": 1.0, "switch_threshold": 0.6, "class_prior": (0.4, 0.3, 0.15, 0.15)}),
]


def _noisy(stream: TrialWindowDataset, name: str, params: dict) -> object:
    rule = decision_rule(name, **params)
    return stream_trial(StreamingDecoder(NoisyOracle(stream.labels), contract(), rule), stream)


def test_reapplying_a_rule_offline_gives_the_live_decisions(tiny_synthetic: Path) -> None:
    """Every rule re-applied to the stored probabilities of a raw simulation gives exactly what
    the live simulation with that rule gave, and every figure computed from it."""
    streams = [_stream(tiny_synthetic, i) for i in (0, 5)]
    for stream in streams:
        base = _noisy(stream, "none", {})
        posts = []
        for name, params in RULE_CASES:
            live = _noisy(stream, name, params)
            np.testing.assert_array_equal(live.probabilities, base.probabilities)
            again = reapply_rule(base, decision_rule(name, **params))
            np.testing.assert_array_equal(again.post, live.post)
            np.testing.assert_array_equal(again.raw, live.raw)
            assert again.delays == live.delays and again.onset_delays == live.onset_delays
            assert again.false_switches == live.false_switches
            assert again.means == live.means
            for key in live.curves:
                np.testing.assert_array_equal(again.curves[key], live.curves[key])
            posts.append(live.post)
        # the rules do disagree on these flickering decisions (the test is not vacuous)
        assert len({p.tobytes() for p in posts}) == len(RULE_CASES)
        assert base.false_switches > 0


def test_summary_figures_by_rule_and_frame_map(tiny_synthetic: Path) -> None:
    streams = [_stream(tiny_synthetic, i) for i in range(4)]
    params = {"dwell_s": 1.0}
    live_rule = decision_rule("filter", **params)
    live = [_noisy(s, "filter", params) for s in streams]
    summary = summarize_results(live, {"rule": "filter"})
    # false switches: per trial from the decisions, summed and averaged
    per_trial = [false_switches(r.post, r.target, r.times_s) for r in live]
    assert [r.false_switches for r in live] == per_trial
    assert summary["false_switches"] == sum(per_trial)
    assert summary["false_switches_per_trial"] == pytest.approx(sum(per_trial) / len(live))
    # within the window over every transition of every trial
    delays = [d for r in live for d in r.delays.values()]
    inside = sum(1 for d in delays if d is not None and abs(d) <= 0.64 + 1e-9)
    assert summary["within_window"] == pytest.approx(inside / len(delays))
    assert summary["missed"] == sum(1 for d in delays if d is None)
    assert summary["within_window"] <= summary["within_budget"]
    # per-frame mAP over every decision pooled, as sklearn computes it
    probs = np.concatenate([r.probabilities for r in live]).astype(np.float64)
    target = np.concatenate([r.target for r in live])
    want = {c: average_precision_score(target == k, probs[:, k]) for k, c in enumerate(CLASSES)}
    assert summary["frame_ap"] == pytest.approx(want, abs=1e-9)
    assert summary["frame_map"] == pytest.approx(np.mean(list(want.values())), abs=1e-9)
    # by_rule: the live rule as simulated, the others re-applied with their defaults
    by_rule = compare_rules(live, live_rule)
    assert list(by_rule) == ["none", "paper", "filter"]
    assert by_rule["filter"]["params"]["dwell_s"] == 1.0
    assert by_rule["paper"]["params"]["min_duration_s"] == 2.0
    for key in ("within_window", "within_budget", "missed", "false_switches_per_trial", "ia"):
        assert by_rule["filter"][key] == summary[key], key
    assert by_rule["filter"]["acc"] == summary["acc_post"]
    assert by_rule["none"]["acc"] == pytest.approx(summary["acc_raw"])
    assert by_rule["none"]["ia"] == pytest.approx(summary["raw"]["ia"])
    paper = [_noisy(s, "paper", {}) for s in streams]
    assert by_rule["paper"] == {"params": decision_rule("paper").config(), **rule_report(paper)}
    assert set(by_rule["paper"]["delays"]["turn"]) == {
        "median_s", "detected", "missed", "within_window", "within_budget"
    }  # fmt: skip
    assert by_rule["paper"]["within_window"] == pytest.approx(
        np.mean([within_window(r.delays) for r in paper])  # 4 transitions in every trial
    )


def test_run_replay_writes_the_new_figures(
    tiny_synthetic: Path, model_file: Path, tmp_path: Path
) -> None:
    out = tmp_path / "sim"
    summary = run_replay(model_file, data_dir=tiny_synthetic, out=out, test="3", plots=False)
    saved = json.loads((out / "summary.json").read_text())
    for key in ("within_window", "missed", "false_switches", "false_switches_per_trial"):
        assert saved[key] == summary[key] is not None, key
    assert set(saved["frame_ap"]) == set(CLASSES) and 0.0 <= saved["frame_map"] <= 1.0
    assert all("within_window" in d for d in saved["delays"].values())
    assert list(saved["by_rule"]) == ["none", "paper", "filter"]
    assert saved["by_rule"]["paper"]["acc"] == saved["acc_post"]  # the default rule is paper
    with open(out / "trials.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    assert sum(int(r["false_switches"]) for r in rows) == saved["false_switches"]
    with open(out / "rules.csv", newline="") as f:
        rules = list(csv.DictReader(f))
    assert [r["rule"] for r in rules] == ["none", "paper", "filter"]
    for row in rules:
        figures = saved["by_rule"][row["rule"]]
        assert float(row["acc"]) == pytest.approx(figures["acc"], rel=1e-5)
        assert int(row["missed"]) == figures["missed"]
        assert json.loads(row["params"]) == figures["params"]


def _run_with_online(tmp_path: Path, online: str, monkeypatch: pytest.MonkeyPatch) -> Path:
    """A run folder with only a config.yaml whose ``online`` section is given; its network is
    tiny_net() (a real run's would cost minutes on the tiny data: the rule is what is tested)."""
    run = tmp_path / "run"
    run.mkdir()
    (run / "config.yaml").write_text(f"name: fake\nonline:\n{online}")

    def from_path(source: Path, rule: object = None, device: str = "cpu") -> StreamingDecoder:
        assert Path(source) == run
        return StreamingDecoder(tiny_net(), contract(), rule)

    monkeypatch.setattr(replay_run, "streaming_decoder", from_path)
    return run


def test_run_folder_config_gives_the_default_rule_and_parameters(
    tiny_synthetic: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    online = "  rule: filter\n  min_duration_s: 1.0\n  filter:\n    dwell_s: 1.5\n"
    online += "    class_prior: [0.4, 0.3, 0.15, 0.15]\n"
    run = _run_with_online(tmp_path, online, monkeypatch)
    common = {"data_dir": tiny_synthetic, "test": "3", "plots": False, "force": True}
    summary = run_replay(run, out=tmp_path / "a", **common)
    assert summary["rule"] == "filter" and summary["min_duration_s"] is None
    assert summary["rule_params"]["dwell_s"] == 1.5
    assert summary["rule_params"]["class_prior"] == [0.4, 0.3, 0.15, 0.15]
    assert summary["by_rule"]["paper"]["params"]["min_duration_s"] == 1.0  # the config's
    # --rule wins over the config; the config still gives its parameters; --rule-param wins
    paper = run_replay(run, out=tmp_path / "b", rule="paper", **common)
    assert paper["rule"] == "paper" and paper["min_duration_s"] == 1.0
    assert paper["by_rule"]["filter"]["params"]["dwell_s"] == 1.5
    shorter = run_replay(
        run, out=tmp_path / "c", rule="paper", rule_params={"min_duration_s": "0.5"}, **common
    )
    assert shorter["min_duration_s"] == 0.5
    with pytest.raises(ConfigError, match="--min-duration is the paper rule's"):
        run_replay(run, out=tmp_path / "d", min_duration_s=1.0, **common)  # config: filter


def test_rule_params_on_the_command_line(
    tiny_synthetic: Path, model_file: Path, tmp_path: Path
) -> None:
    from walkintent_cli.main import app
    from walkintent_cli.simulate import RULE_PARAM_DEPRECATED

    out = tmp_path / "cli"
    args = ["simulate-trials", str(model_file), "--data", str(tiny_synthetic), "--out", str(out)]
    args += ["--test", "3", "--quiet", "--no-plots", "--force", "--no-ceiling"]
    runner = CliRunner()
    result = runner.invoke(app, [*args, "--rule", "filter", "--rule-param", "dwell_s=1.5",
                                 "--rule-param", "class_prior=0.4,0.3,0.15,0.15"])  # fmt: skip
    assert result.exit_code == 0, result.output
    assert result.stderr.count(RULE_PARAM_DEPRECATED) == 1  # one line, however many given
    saved = json.loads((out / "summary.json").read_text())
    assert saved["rule"] == "filter" and saved["rule_params"]["dwell_s"] == 1.5
    assert saved["rule_params"]["class_prior"] == [0.4, 0.3, 0.15, 0.15]
    # --rule-param is the deprecated spelling of --set online.filter.<key>: the same summary
    elsewhere = [str(tmp_path / "set") if a == str(out) else a for a in args]
    settings = ["--set", "online.filter.dwell_s=1.5"]
    settings += ["--set", "online.filter.class_prior=[0.4,0.3,0.15,0.15]"]
    same = runner.invoke(app, [*elsewhere, "--rule", "filter", *settings])
    assert same.exit_code == 0 and RULE_PARAM_DEPRECATED not in same.stderr, same.output
    again = json.loads((tmp_path / "set" / "summary.json").read_text())
    for key in ("rule", "rule_params", "by_rule", "ia", "wia", "ip", "acc_post"):
        assert again[key] == saved[key], key
    # the table of the three rules, one line each
    lines = result.output.splitlines()
    start = lines.index("the rules on the same probabilities:") + 1
    table = lines[start : start + 4]
    assert [line.split()[0] for line in table] == ["rule", "none", "paper", "filter"]
    # then the same rules' shares within the window per speed
    assert lines[start + 4].startswith("within ±0.64 s per speed")
    assert [line.split()[0] for line in lines[start + 6 : start + 9]] == ["none", "paper", "filter"]
    # --min-duration still sets the paper rule's minimum duration
    result = runner.invoke(app, [*args, "--min-duration", "0.5"])
    assert result.exit_code == 0, result.output
    saved = json.loads((out / "summary.json").read_text())
    assert saved["rule"] == "paper" and saved["min_duration_s"] == 0.5
    bad = {
        ("--rule-param", "foo=1"): "decision rule 'paper' has no parameter 'foo'",
        ("--rule", "filter", "--rule-param", "dwell_s=abc"): "dwell_s='abc': not a number",
        ("--rule", "filter", "--rule-param", "dwell_s"): "write it as key=value",
        ("--rule", "filter", "--rule-param", "dwell_s=-1"): "online.filter.dwell_s must be > 0",
        ("--rule", "filter", "--set", "online.filter.dwell_s=-1"): "filter.dwell_s must be > 0",
        ("--set", "online.rule=viterbi"): "online.rule must be one of paper, filter, none",
        ("--rule", "none", "--rule-param", "dwell_s=1"): "'none' has no parameter 'dwell_s'",
        ("--rule", "filter", "--min-duration", "1"): "--min-duration is the paper rule's",
        ("--rule", "filter", "--rule-param", "class_prior=1,x"): "comma-separated numbers",
    }
    for extra, message in bad.items():
        result = runner.invoke(app, [*args, *extra])
        assert result.exit_code == 2, (extra, result.output)
        lines = result.output.strip().splitlines()
        if "--rule-param" in extra:  # the deprecation notice comes first, on stderr
            assert lines[0] == RULE_PARAM_DEPRECATED, lines
            lines = lines[1:]
        assert len(lines) == 1 and lines[0].startswith("error:"), (extra, result.output)
        assert message in lines[0], (extra, lines[0])
