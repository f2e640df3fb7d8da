"""The batched replay against the streaming decoder: the same inputs, probabilities, decisions
and figures for every approach's network (tiny instances of the real classes), exported files
(TorchScript, torch.export, int8 ONNX, approach 4's per-step file), format-1.1 gaps, and the
same summary.json apart from the timing fields, whatever the number of worker processes."""

from __future__ import annotations

import csv
import json
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import torch
from torch import nn
from typer.testing import CliRunner

from walkintent.data.cache import FrameCache
from walkintent.data.datasets import TrialWindowDataset
from walkintent.data.format import open_dataset
from walkintent.data.inputs import make_input
from walkintent.export import PreprocessingContract, export_model
from walkintent.models.classifier import BackboneClassifier
from walkintent.models.temporal import CausalConvHead, GRUHead, TemporalDecoder
from walkintent.models.unet import unet_classifier
from walkintent.online import StreamingDecoder, decision_rule
from walkintent.replay.batched import BatchedReplay, InputCache, window_inputs
from walkintent.replay.run import run_replay, trial_streams
from walkintent.replay.streaming import TrialResult, stream_trial

SIZE = 32  # tiny_synthetic's frames
TRIALS = 3  # trials of participant 3 compared per network


@pytest.fixture(autouse=True)
def _one_thread() -> Iterator[None]:
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)


def contract(form: str = "dif", size: int = 16, **extra: Any) -> PreprocessingContract:
    return PreprocessingContract(input_form=form, image_size=size, model="tiny", **extra)


def _eval_bn(net: nn.Module, shift: float = 0.1) -> nn.Module:
    """Give every BatchNorm running statistics of its own, so eval mode matters."""
    g = torch.Generator().manual_seed(1)
    for m in net.modules():
        if isinstance(m, nn.BatchNorm2d):
            m.running_mean.copy_(shift * (torch.rand(m.num_features, generator=g) - 0.5))
            m.running_var.copy_(torch.rand(m.num_features, generator=g) + 0.5)
    return net


class Centre(nn.Module):
    """``x - 0.5``: a still dif window is exactly 0, so the tiny random networks below respond
    to the motion itself (on raw inputs their features barely vary from window to window, and
    scaling that variation up to decisive logits scales float rounding up with it)."""

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return x - 0.5


def backbone(attention: bool) -> BackboneClassifier:
    """Approaches 1 (no attention) and 2 (channel attention): the BackboneClassifier of
    resnet18/resnet18_ca, with a two-layer trunk."""
    torch.manual_seed(0)
    trunk = nn.Sequential(Centre(), nn.Conv2d(3, 8, 3, stride=2), nn.BatchNorm2d(8), nn.ReLU(),
                          nn.Conv2d(8, 16, 3, stride=2), nn.BatchNorm2d(16), nn.ReLU())  # fmt: skip
    net = BackboneClassifier(trunk, 16, 4, attention=attention, reduction=4)
    net.pool = nn.AdaptiveMaxPool2d(1)  # the strongest motion, not its share of the image
    return _eval_bn(net)


def _calibrate(net: nn.Module, layer: nn.Linear, run: Any, seed: int = 0) -> None:
    """Make ``layer`` (the last linear layer) a random projection of its standardised input on
    real windows, so that the tiny network's argmax moves within a trial."""
    seen: list[torch.Tensor] = []
    hook = layer.register_forward_hook(lambda _m, args, _o: seen.append(args[0].detach()))
    with torch.no_grad():
        run()
    hook.remove()
    x = torch.cat([t.reshape(-1, t.shape[-1]) for t in seen])
    w = torch.randn(layer.out_features, layer.in_features,
                    generator=torch.Generator().manual_seed(seed))  # fmt: skip
    mu = x.mean(0)
    w *= 0.8 / ((x - mu) @ w.T).std(0)[:, None]  # each logit varies by ~0.8 over the windows
    with torch.no_grad():
        layer.weight.copy_(w)
        layer.bias.copy_(-w @ mu)


def network(approach: str, windows: torch.Tensor) -> nn.Module:
    """A tiny instance of the approach's network class, calibrated on ``windows``."""
    if approach in ("1", "2"):
        net = backbone(approach == "2").eval()
        _calibrate(net, net.fc, lambda: net(windows))
        return net
    if approach == "3":
        torch.manual_seed(0)
        unet = _eval_bn(unet_classifier(base_width=4, depth=2, frozen_layers=-1))
        net = nn.Sequential(Centre(), unet).eval()
        _calibrate(net, unet.fc, lambda: net(windows))
        return net
    encoder = backbone(True).eval()
    _calibrate(encoder, encoder.fc, lambda: encoder(windows))
    torch.manual_seed(0)
    if approach == "4-tcn":
        head: nn.Module = CausalConvHead(16 + 4, 4, hidden=8, layers=2, kernel=3)
    else:
        head = GRUHead(16 + 4, 4, hidden=8, layers=1)
    net = TemporalDecoder(encoder, head).eval()
    _calibrate(net, head.out, lambda: net(windows[None]), seed=1)
    return net


@pytest.fixture(scope="module")
def windows(tiny_synthetic: Path) -> torch.Tensor:
    """The inputs of a trial the comparisons do not use (participant 2's first)."""
    decoder = StreamingDecoder(backbone(False), contract())
    stream = trial_streams(open_dataset(tiny_synthetic), [2], decoder, FrameCache())[0]
    return torch.from_numpy(window_inputs(decoder, stream))


def _streams(data: Path, decoder: StreamingDecoder, count: int = TRIALS) -> list:
    return trial_streams(open_dataset(data), [3], decoder, FrameCache())[:count]


def assert_same(streamed: TrialResult, batched: TrialResult) -> None:
    """The batched result is the streamed one: decisions equal, probabilities within 5e-5 (a
    batch of 64 and a batch of one run different float32 kernels, which round differently: a
    TCN head at one thread differed by 1.0e-5; the decisions are what must not change)."""
    np.testing.assert_array_equal(batched.raw, streamed.raw)
    np.testing.assert_array_equal(batched.post, streamed.post)
    np.testing.assert_array_equal(batched.target, streamed.target)
    np.testing.assert_array_equal(batched.times_s, streamed.times_s)
    np.testing.assert_allclose(batched.probabilities, streamed.probabilities, atol=5e-5, rtol=0)
    assert batched.means == streamed.means and batched.raw_means == streamed.raw_means
    assert batched.delays == streamed.delays and batched.onset_delays == streamed.onset_delays
    assert batched.false_switches == streamed.false_switches
    assert np.isnan(batched.latency_ms).all() and (streamed.latency_ms > 0).all()


@pytest.mark.parametrize(("form", "crop"), [("dif", False), ("add", True)])
def test_window_inputs_are_the_streaming_decoders_bytes(
    tiny_synthetic: Path, form: str, crop: bool, monkeypatch: pytest.MonkeyPatch
) -> None:
    c = contract(form, 16, crop=crop, crop_roi=[4, 2, 24, 28] if crop else None)
    decoder = StreamingDecoder(backbone(False), c)
    stream = _streams(tiny_synthetic, decoder, 1)[0]
    got = window_inputs(decoder, stream, 5, 30)
    frames = stream.cached.frames()
    roi = c.crop_roi if crop else None
    for i, end in enumerate(stream.ends[5:30]):
        want = make_input(frames[end - 3 : end + 1], form, 16, roi).transpose(2, 0, 1)
        assert np.array_equal(got[i], want)
        assert np.array_equal(got[i], stream[5 + i][0].numpy())  # the training windows too
    monkeypatch.setattr("walkintent.replay.batched.GATHER_BYTES", 1)  # one window at a time
    assert np.array_equal(window_inputs(decoder, stream, 5, 30), got)


@pytest.mark.parametrize("approach", ["1", "2", "3", "4-tcn", "4-gru"])
def test_batched_replay_equals_streaming(
    tiny_synthetic: Path, windows: torch.Tensor, approach: str
) -> None:
    rule = "filter" if approach.startswith("4") else "paper"
    decoder = StreamingDecoder(network(approach, windows), contract(), decision_rule(rule))
    replay = BatchedReplay(decoder, batch_size=24)  # not a divisor of any trial's windows
    for stream in _streams(tiny_synthetic, decoder):
        assert_same(stream_trial(decoder, stream), replay.replay(stream))
    expected = "clip forward" if approach.startswith("4") else "windows in batches of 24"
    assert replay.network.startswith(expected)


def test_the_decisions_change_within_the_trials(
    tiny_synthetic: Path, windows: torch.Tensor
) -> None:
    """The comparisons are not trivial: the raw decisions of the tiny networks vary, and so do
    the accepted ones."""
    for approach in ("1", "2", "3", "4-tcn", "4-gru"):
        decoder = StreamingDecoder(network(approach, windows), contract(), decision_rule("paper"))
        for stream in _streams(tiny_synthetic, decoder):
            result = BatchedReplay(decoder).replay(stream)
            assert len(set(result.raw.tolist())) >= 3, approach
            assert len(set(result.post.tolist())) >= 2, approach


def test_approach4_across_format_11_gaps(tmp_path: Path, windows: torch.Tensor) -> None:
    """A trial with dropped frames and a burst: windows restart after each gap, the head's state
    goes on; the clip forward over the gap-free windows is the stream."""
    from test_timestamps import _dropped_trial, _write

    root = _write(tmp_path / "data", _dropped_trial())
    trial = open_dataset(root).trials[0]
    stream = TrialWindowDataset(trial, FrameCache(tmp_path / "c").trial_frames(trial), "dif", 16)
    ticks = stream.cached.ticks
    assert ticks is not None and (np.diff(ticks) > 1).any()  # at least the burst
    for approach in ("4-tcn", "4-gru"):
        decoder = StreamingDecoder(network(approach, windows), contract(), decision_rule("filter"))
        assert_same(stream_trial(decoder, stream), BatchedReplay(decoder, 16).replay(stream))


def test_exported_window_files_and_int8(
    tiny_synthetic: Path, windows: torch.Tensor, tmp_path: Path
) -> None:
    from walkintent.export.int8 import quantize_onnx

    net = network("2", windows)
    export_model(net, torch.rand(2, 3, 16, 16), tmp_path, contract(), ("torchscript", "export",
                                                                      "onnx"))  # fmt: skip
    feeds = [{"input": windows[::8].numpy()}]
    quantize_onnx(tmp_path / "model.onnx", tmp_path / "model.int8.onnx", feeds)
    for name in ("model.ts", "model.pt2", "model.int8.onnx"):
        decoder = StreamingDecoder.from_exported(tmp_path / name)
        replay = BatchedReplay(decoder, 32)
        for stream in _streams(tiny_synthetic, decoder, 2):
            assert_same(stream_trial(decoder, stream), replay.replay(stream))
        assert replay.network == "windows in batches of 32", name


def test_exported_per_step_file_is_stepped(
    tiny_synthetic: Path, windows: torch.Tensor, tmp_path: Path
) -> None:
    from walkintent.export import export_step_model

    net = network("4-tcn", windows)
    export_step_model(net, tmp_path, contract(), ("torchscript",))
    decoder = StreamingDecoder.from_exported(tmp_path / "model.ts", decision_rule("filter"))
    replay = BatchedReplay(decoder, 32)
    for stream in _streams(tiny_synthetic, decoder, 2):
        assert_same(stream_trial(decoder, stream), replay.replay(stream))
    assert replay.network.startswith("per step")


class OneAtATime(nn.Module):
    """A network that answers one window whatever the batch (a file specialised to batch 1)."""

    def __init__(self) -> None:
        super().__init__()
        self.net = backbone(False)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.net(x[:1])


def test_a_network_that_refuses_batches_is_called_per_window(tiny_synthetic: Path) -> None:
    decoder = StreamingDecoder(OneAtATime(), contract())
    replay = BatchedReplay(decoder, 16)
    for stream in _streams(tiny_synthetic, decoder, 1):
        assert_same(stream_trial(decoder, stream), replay.replay(stream))
    assert replay.network.startswith("one window at a time (a batch of 16 gave (1, 4))")


def test_a_network_of_the_wrong_shape_is_a_clear_error(tiny_synthetic: Path) -> None:
    from walkintent.errors import WalkIntentError

    class Wrong(nn.Module):
        def forward(self, x: torch.Tensor) -> torch.Tensor:
            return torch.zeros(x.shape[0], 3)

    decoder = StreamingDecoder(Wrong(), contract())
    with pytest.raises(WalkIntentError, match=r"returns shape \(1, 3\)"):
        BatchedReplay(decoder).replay(_streams(tiny_synthetic, decoder, 1)[0])


def test_input_cache_gives_the_same_results(tiny_synthetic: Path) -> None:
    decoder = StreamingDecoder(backbone(True), contract())
    stream = _streams(tiny_synthetic, decoder, 1)[0]
    cache = InputCache()
    first = BatchedReplay(decoder, 16, cache).replay(stream)
    assert cache.nbytes == len(stream) * 3 * 16 * 16 * 4
    again = BatchedReplay(decoder, 16, cache).replay(stream)  # from the cache
    np.testing.assert_array_equal(again.probabilities, first.probabilities)
    small = InputCache(max_bytes=1000)
    BatchedReplay(decoder, 16, small).replay(stream)
    assert small.nbytes == 0  # a trial that does not fit is not kept


# -- run_replay and the CLI ---------------------------------------------------------------


@pytest.fixture(scope="module")
def model_file(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("export")
    c = contract(extra={"frame_size": [SIZE, SIZE]})
    export_model(backbone(True), torch.rand(2, 3, 16, 16), out, c, ("torchscript",))
    return out / "model.ts"


def _without_timing(summary: dict[str, Any]) -> dict[str, Any]:
    return {k: v for k, v in summary.items() if k not in ("latency_ms", "replay")}


RANKED = ("frame_map", "frame_ap")


def _assert_same(a: Any, b: Any, path: str) -> None:
    """``a == b``, except that the ranked fields at any depth are compared within 1e-5."""
    if isinstance(a, dict) and isinstance(b, dict):
        assert a.keys() == b.keys(), path
        for key in a:
            if key in RANKED:
                assert a[key] == pytest.approx(b[key], abs=1e-5, nan_ok=True), f"{path}.{key}"
            else:
                _assert_same(a[key], b[key], f"{path}.{key}")
    else:
        assert a == b, path


def assert_same_csv(a: Path, b: Path) -> None:
    """Two CSVs with the same rows, the ranked (frame AP) columns within 1e-5, as above."""
    with a.open(newline="") as fa, b.open(newline="") as fb:
        rows_a, rows_b = list(csv.DictReader(fa)), list(csv.DictReader(fb))
    assert len(rows_a) == len(rows_b), a.name
    for ra, rb in zip(rows_a, rows_b, strict=True):
        assert ra.keys() == rb.keys(), a.name
        for key in ra:
            if any(r in key for r in RANKED) and ra[key] and rb[key]:
                assert float(ra[key]) == pytest.approx(float(rb[key]), abs=1e-5), (a.name, key)
            else:
                assert ra[key] == rb[key], (a.name, key)


def assert_same_summary(batched: dict[str, Any], streamed: dict[str, Any]) -> None:
    """Equal apart from the timing fields; the frame AP ranks the probabilities themselves, so
    two windows within float rounding of a tie may swap: it is compared within 1e-5, at the
    top level and in every per-rule, per-speed and onset group."""
    _assert_same(_without_timing(batched), _without_timing(streamed), "summary")


def _decisions(path: Path) -> list[dict[str, str]]:
    with open(path, newline="") as f:
        return [{k: v for k, v in row.items() if k != "latency_ms"} for row in csv.DictReader(f)]


def _same_rows(a: list[dict[str, str]], b: list[dict[str, str]]) -> None:
    assert len(a) == len(b)
    for x, y in zip(a, b, strict=True):
        assert x.keys() == y.keys()
        for k in x:
            if k.startswith("p_"):  # printed to 6 digits: the last one may round differently
                assert float(x[k]) == pytest.approx(float(y[k]), abs=1e-5)
            else:
                assert x[k] == y[k], k


def test_summary_is_the_streaming_one_apart_from_timing(
    tiny_synthetic: Path, model_file: Path, tmp_path: Path
) -> None:
    common = {"data_dir": tiny_synthetic, "test": "3", "plots": False, "threads": 1}
    streamed = run_replay(model_file, out=tmp_path / "s", stream=True, **common)
    batched = run_replay(model_file, out=tmp_path / "b", batch_size=20, **common)
    assert_same_summary(batched, streamed)
    assert batched["latency_ms"] == {"median": None, "p95": None, "max": None}
    assert streamed["latency_ms"]["median"] > 0
    assert streamed["replay"]["mode"] == "stream" and batched["replay"]["mode"] == "batched"
    assert batched["replay"]["network"] == "windows in batches of 20"
    for s in (streamed, batched):
        r = s["replay"]
        assert r["wall_s"] > 0 and r["recording_s"] > 0
        assert r["real_time_factor"] == pytest.approx(r["recording_s"] / r["wall_s"])
        assert r["seconds_per_minute"] == pytest.approx(60 * r["wall_s"] / r["recording_s"])
    for name in ("trials.csv", "rules.csv"):
        assert_same_csv(tmp_path / "s" / name, tmp_path / "b" / name)
    _same_rows(_decisions(tmp_path / "s" / "decisions.csv"),
               _decisions(tmp_path / "b" / "decisions.csv"))  # fmt: skip
    saved = json.loads((tmp_path / "b" / "summary.json").read_text())
    assert saved["replay"]["mode"] == "batched" and saved["latency_ms"]["median"] is None


@pytest.mark.slow  # spawns two worker processes (each imports torch: ~10 s on a busy machine)
def test_workers_give_the_same_results(tiny_synthetic: Path, model_file: Path, tmp_path: Path):
    common = {"data_dir": tiny_synthetic, "test": "3", "plots": False, "threads": 1}
    alone = run_replay(model_file, out=tmp_path / "w0", **common)
    pooled = run_replay(model_file, out=tmp_path / "w2", workers=2, **common)
    assert _without_timing(pooled) == _without_timing(alone)
    assert pooled["replay"]["workers"] == 2 and alone["replay"]["workers"] == 0
    for name in ("trials.csv", "decisions.csv", "rules.csv"):
        assert (tmp_path / "w2" / name).read_text() == (tmp_path / "w0" / name).read_text()


def test_cli_stream_workers_and_batch_size(
    tiny_synthetic: Path, model_file: Path, tmp_path: Path
) -> None:
    from walkintent_cli.main import app

    base = ["simulate-trials", str(model_file), "--data", str(tiny_synthetic), "--test", "3",
            "--quiet", "--no-plots", "--threads", "1", "--no-ceiling"]  # fmt: skip
    runner = CliRunner()
    result = runner.invoke(app, [*base, "--out", str(tmp_path / "a"), "--batch-size", "7"])
    assert result.exit_code == 0, result.output
    assert "replay (batched):" in result.output and "x real time" in result.output
    saved = json.loads((tmp_path / "a" / "summary.json").read_text())
    assert saved["replay"]["batch_size"] == 7
    result = runner.invoke(app, [*base, "--out", str(tmp_path / "b"), "--stream"])
    assert result.exit_code == 0 and "replay (stream):" in result.output
    bad = runner.invoke(app, [*base, "--out", str(tmp_path / "c"), "--workers", "-1"])
    assert bad.exit_code == 2
