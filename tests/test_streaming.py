"""The streaming decoder, its frame sources and ``walkintent stream``.

The reference everywhere is a direct batched run: every stride-1 window of the same frames
through :func:`make_inputs` and the network at once, as the offline evaluation does.
"""

from __future__ import annotations

import importlib.util
import json
from pathlib import Path

import cv2
import numpy as np
import pytest
import torch
from conftest import TinyCNN, make_fake_run
from torch import Tensor, nn
from typer.testing import CliRunner
from walkintent_cli.main import app
from walkintent_cli.simulate import RULE_PARAM_DEPRECATED

from walkintent.data.inputs import make_inputs
from walkintent.errors import WalkIntentError
from walkintent.export import PreprocessingContract, export_model
from walkintent.online import (
    FrameError,
    PostProcessor,
    StreamingDecoder,
    downsample,
    postprocess,
    run_stream,
    video_frames,
)
from walkintent.run.recipe import load_classifier
from walkintent.run.source import streaming_decoder

HEIGHT, WIDTH = 24, 32
SIZE = 16
CONTRACT = PreprocessingContract(
    input_form="dif", crop=True, crop_roi=[4, 2, 24, 20], image_size=SIZE, window=4, fps=15.0
)
NO_POSTPROCESSING = (0.0, ())


def tiny_net() -> TinyCNN:
    """The network of these tests: 8 padded channels and a ReLU (outputs differ per window)."""
    return TinyCNN(8, padding=1, relu=True)


class MeanClassNet(nn.Module):
    """Class = the input's mean brightness in quarters: the output follows the frames."""

    def forward(self, x: Tensor) -> Tensor:
        cls = (x.mean(dim=(1, 2, 3)) * 4).clamp(0, 3.999).floor().long()
        return nn.functional.one_hot(cls, 4).float() * 10.0


def random_frames(n: int, seed: int = 0) -> np.ndarray:
    return np.random.default_rng(seed).integers(0, 256, (n, HEIGHT, WIDTH, 3), dtype=np.uint8)


def times(n: int, fps: float = 15.0) -> list[float]:
    return [i / fps for i in range(n)]


def batched_probabilities(
    model: nn.Module, frames: np.ndarray, contract: PreprocessingContract
) -> np.ndarray:
    """Softmax of every stride-1 window at once (the offline reference)."""
    windows = np.lib.stride_tricks.sliding_window_view(frames, contract.window, axis=0)
    windows = np.moveaxis(windows, -1, 1)  # [N, k, H, W, 3]
    roi = contract.crop_roi if contract.crop else None
    images = make_inputs(windows, contract.input_form, contract.image_size, roi)
    with torch.no_grad():
        logits = model.eval()(torch.from_numpy(images).permute(0, 3, 1, 2).contiguous())
    return torch.softmax(logits, dim=1).numpy()


def write_video(path: Path, frames_rgb: np.ndarray, fps: float = 30.0) -> Path:
    height, width = frames_rgb.shape[1:3]
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"mp4v"), fps, (width, height))
    assert writer.isOpened()
    for frame in frames_rgb:
        writer.write(cv2.cvtColor(frame, cv2.COLOR_RGB2BGR))
    writer.release()
    return path


def grey_ramp(n: int, step: int = 12) -> np.ndarray:
    """Frame ``i`` is uniformly ``step * i``: survives lossy MP4 coding within a few levels."""
    values = (np.arange(n) * step).astype(np.uint8)
    return np.broadcast_to(values[:, None, None, None], (n, HEIGHT, WIDTH, 3)).copy()


@pytest.fixture(scope="module")
def export_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """tiny_net() exported as model.ts and model.pt2 with CONTRACT."""
    out = tmp_path_factory.mktemp("tiny-export")
    example = torch.rand(2, 3, SIZE, SIZE)
    export_model(tiny_net(), example, out, CONTRACT, formats=("torchscript", "export"))
    return out


@pytest.fixture(scope="module")
def ramp_video(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """20 frames at 30 Hz, frame i grey level 12·i."""
    return write_video(tmp_path_factory.mktemp("video") / "ramp.mp4", grey_ramp(20))


# -- the decoder ------------------------------------------------------------------------------


def test_decisions_equal_a_batched_run() -> None:
    frames, model = random_frames(30), tiny_net()
    decoder = StreamingDecoder(model, CONTRACT, PostProcessor(*NO_POSTPROCESSING))
    decisions = list(decoder.decode(zip(frames, times(30), strict=True)))
    want = batched_probabilities(model, frames, CONTRACT)

    assert len(decisions) == len(want) == 27
    got = np.array([d.probabilities for d in decisions])
    np.testing.assert_allclose(got, want, atol=1e-5)
    assert [d.raw_class for d in decisions] == want.argmax(axis=1).tolist()
    assert np.ptp(got, axis=0).max() > 1e-3  # windows differ: the comparison is not trivial
    assert [d.time_s for d in decisions] == times(30)[3:]
    assert all(d.latency_ms > 0 for d in decisions)


def test_no_decision_before_a_full_window() -> None:
    decoder = StreamingDecoder(tiny_net(), CONTRACT)
    frames = random_frames(5)
    results = [decoder.push(frame, t) for frame, t in zip(frames, times(5), strict=True)]
    assert results[:3] == [None, None, None]
    assert results[3] is not None and results[4] is not None
    decoder.reset()
    assert decoder.push(frames[0], 10.0) is None  # a new stream needs a new window


def test_postprocessing_is_applied_to_a_flickering_model() -> None:
    # per-frame class pattern: a steady stop, then walk/stop flicker, then a steady turn right
    pattern = [0] * 8 + [1, 1, 0, 0] * 6 + [2] * 12
    values = np.array([32 + 64 * c for c in pattern], dtype=np.uint8)
    frames = np.broadcast_to(values[:, None, None, None], (len(pattern), 8, 8, 3)).copy()
    contract = PreprocessingContract(input_form="add", image_size=16)
    stamps = times(len(pattern))

    decisions = list(
        StreamingDecoder(MeanClassNet(), contract).decode(zip(frames, stamps, strict=True))
    )
    raw = np.array([d.raw_class for d in decisions])
    labels = np.array([d.label for d in decisions])

    np.testing.assert_array_equal(labels, postprocess(raw, stamps[3:]))
    assert (labels != raw).any(), "the flicker must be suppressed somewhere"
    assert np.count_nonzero(np.diff(labels)) < np.count_nonzero(np.diff(raw))
    assert [d.label_name for d in decisions] == [contract.classes[c] for c in labels]


def test_bad_frames_are_refused() -> None:
    decoder = StreamingDecoder(tiny_net(), CONTRACT)
    with pytest.raises(FrameError, match="uint8"):
        decoder.push(random_frames(1)[0].astype(np.float32), 0.0)
    with pytest.raises(ValueError, match=r"\[H, W, 3\]"):
        decoder.push(random_frames(1)[0][:, :, 0], 0.0)
    decoder.push(random_frames(1)[0], 0.0)
    with pytest.raises(WalkIntentError, match="changed mid-stream"):
        decoder.push(np.zeros((HEIGHT + 2, WIDTH, 3), np.uint8), 0.1)


def test_a_kinematic_decoder_is_refused_rgb_frames() -> None:
    """A kinematics-only decoder reads leg-kinematic rows from depth; an RGB stream would feed
    it windows as if they were rows, so it is a clear error naming what to use instead."""
    contract = PreprocessingContract(extra={"input_stream": "kinematics", "stateful": True})
    with pytest.raises(WalkIntentError, match="leg kinematics.*simulate-trials"):
        StreamingDecoder(tiny_net(), contract)


@pytest.mark.parametrize("name", ["model.ts", "model.pt2", "."])
def test_exported_model_decodes_like_the_eager_one(export_dir: Path, name: str) -> None:
    frames = random_frames(12, seed=1)
    stream = list(zip(frames, times(12), strict=True))
    eager = list(StreamingDecoder(tiny_net(), CONTRACT).decode(stream))
    exported = list(StreamingDecoder.from_exported(export_dir / name).decode(stream))

    assert [d.raw_class for d in exported] == [d.raw_class for d in eager]
    assert [d.label for d in exported] == [d.label for d in eager]
    np.testing.assert_allclose(
        [d.probabilities for d in exported], [d.probabilities for d in eager], atol=1e-5
    )


def test_run_folder_uses_its_checkpoint_or_its_export(tmp_path: Path) -> None:
    from walkintent.run.folder import RunFolder

    contract = PreprocessingContract(input_form="add", image_size=32)
    net = load_classifier(RunFolder(make_fake_run(tmp_path, contract.to_dict()))).net

    frames = random_frames(6, seed=2)
    stream = list(zip(frames, times(6), strict=True))
    want = list(StreamingDecoder(net, contract).decode(stream))

    from_checkpoint = streaming_decoder(tmp_path)  # no export yet
    assert from_checkpoint.contract.image_size == 32
    np.testing.assert_allclose(
        [d.probabilities for d in from_checkpoint.decode(stream)],
        [d.probabilities for d in want],
        atol=1e-5,
    )

    export_model(net, torch.rand(2, 3, 32, 32), tmp_path, contract, ("torchscript",))
    from_export = streaming_decoder(tmp_path)
    assert isinstance(from_export.model, torch.jit.ScriptModule)
    np.testing.assert_allclose(
        [d.probabilities for d in from_export.decode(stream)],
        [d.probabilities for d in want],
        atol=1e-5,
    )


# -- sources ----------------------------------------------------------------------------------


def test_video_source_and_30_to_15_hz_adapter(ramp_video: Path) -> None:
    source = video_frames(ramp_video)
    assert source.fps == 30.0
    frames = list(downsample(source, source.fps, 15.0))

    index = [round(float(frame.mean()) / 12) for frame, _ in frames]
    assert index == list(range(0, 20, 2))  # camera frames 0, 2, 4, ... as training keeps
    np.testing.assert_allclose([t for _, t in frames], [i / 30 for i in index])
    assert all(f.shape == (HEIGHT, WIDTH, 3) and f.dtype == np.uint8 for f, _ in frames)
    assert not source._capture.isOpened()  # released at the end of the stream


def test_video_frames_are_rgb(tmp_path: Path) -> None:
    red = np.zeros((3, HEIGHT, WIDTH, 3), np.uint8)
    red[..., 0] = 220
    frame, _ = next(iter(video_frames(write_video(tmp_path / "red.mp4", red))))
    assert frame[..., 0].mean() > 150 and frame[..., 2].mean() < 80


def test_missing_or_corrupt_video_is_a_clear_error(tmp_path: Path) -> None:
    with pytest.raises(WalkIntentError, match="missing.mp4"):
        video_frames(tmp_path / "missing.mp4")
    corrupt = tmp_path / "corrupt.mp4"
    corrupt.write_bytes(b"not a video" * 100)
    with pytest.raises(WalkIntentError, match="corrupt.mp4"):
        list(video_frames(corrupt))


def test_ctrl_c_stops_the_stream_cleanly(ramp_video: Path) -> None:
    records: list[dict] = []

    def emit(record: dict) -> None:
        if len(records) == 2:
            raise KeyboardInterrupt
        records.append(record)

    source = video_frames(ramp_video)
    summary = run_stream(StreamingDecoder(tiny_net(), CONTRACT), source, emit)
    assert summary.stopped == "interrupted" and summary.decisions == 2
    assert not source._capture.isOpened()
    assert "2 decisions" in summary.line()


# -- walkintent stream ------------------------------------------------------------------------

runner = CliRunner()


def test_stream_command_prints_json_lines(export_dir: Path, ramp_video: Path) -> None:
    args = ["stream", str(export_dir), "--source", str(ramp_video), "--max-decisions", "4"]
    result = runner.invoke(app, args)
    assert result.exit_code == 0, result.output
    lines = result.stdout.strip().splitlines()
    assert len(lines) == 4
    for line in lines:
        record = json.loads(line)
        assert set(record) == {"time_s", "class", "raw_class", "probabilities", "latency_ms"}
        assert list(record["probabilities"]) == CONTRACT.classes
        assert record["class"] in CONTRACT.classes
    assert "4 decisions" in result.stderr and "max decisions" in result.stderr


def test_stream_command_to_the_end_of_the_video(export_dir: Path, ramp_video: Path) -> None:
    args = ["stream", str(export_dir / "model.ts"), "--source", str(ramp_video)]
    result = runner.invoke(app, [*args, "--min-duration", "0"])
    assert result.exit_code == 0, result.output
    assert len(result.stdout.strip().splitlines()) == 10 - 3  # 10 frames at 15 Hz
    assert "end of stream" in result.stderr


def test_stream_command_rules(export_dir: Path, ramp_video: Path) -> None:
    args = ["stream", str(export_dir / "model.ts"), "--source", str(ramp_video)]
    for rule in ("filter", "none"):
        result = runner.invoke(app, [*args, "--rule", rule])
        assert result.exit_code == 0, result.output
        records = [json.loads(line) for line in result.stdout.strip().splitlines()]
        assert len(records) == 7 and all(r["class"] in CONTRACT.classes for r in records)
        if rule == "none":
            assert all(r["class"] == r["raw_class"] for r in records)
    bad = runner.invoke(app, [*args, "--rule", "viterbi"])
    assert bad.exit_code == 2 and "unknown decision rule 'viterbi'" in bad.output


def _run_with_online(tmp_path: Path, online: str) -> Path:
    """A fake run folder (random resnet18, CONTRACT) whose config has this ``online`` section."""
    run = make_fake_run(tmp_path / "run", CONTRACT.to_dict())
    (run / "config.yaml").write_text(f"name: fake\nonline:\n{online}")
    return run


def test_configured_rule_from_a_run_folder_and_overrides(tmp_path: Path, export_dir: Path) -> None:
    from walkintent.errors import ConfigError
    from walkintent.online import ProbabilisticFilter
    from walkintent.online.stream import configured_rule
    from walkintent.run.source import online_section

    run = _run_with_online(tmp_path, "  rule: filter\n  min_duration_s: 1.0\n  filter:\n"
                                     "    dwell_s: 1.5\n")  # fmt: skip
    section = online_section(run)
    assert online_section(export_dir / "model.ts") is None and online_section(export_dir) is None
    rule = configured_rule(None, section)  # the config's rule and parameters
    assert isinstance(rule, ProbabilisticFilter) and rule.params.dwell_s == 1.5
    assert configured_rule(None, section, {"dwell_s": "3"}).params.dwell_s == 3.0
    paper = configured_rule("paper", section)  # --rule wins, the config's min_duration_s stays
    assert paper.config() == {"min_duration_s": 1.0, "forbidden": [[2, 3], [3, 2]]}
    # --min-duration 0 turns post-processing off entirely, as it always did
    assert configured_rule("paper", section, min_duration_s=0.0).config()["forbidden"] == []
    both = configured_rule("paper", section, {"forbidden": "none"}, min_duration_s=0.5)
    assert both.config() == {"min_duration_s": 0.5, "forbidden": []}
    # a model file: the schema's defaults
    assert configured_rule(None, None).config()["min_duration_s"] == 2.0
    with pytest.raises(ConfigError, match="--min-duration is the paper rule's"):
        configured_rule(None, section, min_duration_s=1.0)
    with pytest.raises(ConfigError, match="has no parameter 'min_duration_s'"):
        configured_rule(None, section, {"min_duration_s": "1"})


def test_stream_command_rule_from_the_run_config_and_rule_params(
    tmp_path: Path, export_dir: Path, ramp_video: Path
) -> None:
    run = _run_with_online(tmp_path, "  rule: none\n")
    result = runner.invoke(app, ["stream", str(run), "--source", str(ramp_video)])
    assert result.exit_code == 0, result.output
    records = [json.loads(line) for line in result.stdout.strip().splitlines()]
    assert len(records) == 7 and all(r["class"] == r["raw_class"] for r in records)
    args = ["stream", str(export_dir / "model.ts"), "--source", str(ramp_video)]
    ok = runner.invoke(app, [*args, "--rule", "filter", "--rule-param", "dwell_s=1.5"])
    assert ok.exit_code == 0, ok.output
    assert ok.stderr.splitlines()[0] == RULE_PARAM_DEPRECATED  # one line, then the summary
    # --rule-param is the deprecated spelling of --set online.<key>: the same decisions
    same = runner.invoke(app, [*args, "--rule", "filter", "--set", "online.filter.dwell_s=1.5"])
    assert same.exit_code == 0 and RULE_PARAM_DEPRECATED not in same.stderr, same.output
    assert same.stdout.count("\n") == ok.stdout.count("\n")
    decided = [[json.loads(line)["class"] for line in r.stdout.splitlines()] for r in (ok, same)]
    assert decided[0] == decided[1]
    for extra, message in (
        (["--rule-param", "foo=1"], "decision rule 'paper' has no parameter 'foo'"),
        (["--rule", "filter", "--rule-param", "switch_threshold=2"], "switch_threshold must be"),
        (
            ["--rule", "filter", "--set", "online.filter.switch_threshold=2"],
            "switch_threshold must",
        ),
        (["--set", "online.filter.dwel_s=1"], "unknown config key 'online.filter.dwel_s'"),
        (["--set", "trainer.max_epochs=1"], "only online.* keys set the decision rule"),
        (["--rule", "none", "--min-duration", "1"], "--min-duration is the paper rule's"),
    ):
        bad = runner.invoke(app, [*args, *extra])
        lines = bad.output.strip().splitlines()
        if "--rule-param" in extra:  # the deprecation notice comes first, on stderr
            assert lines[0] == RULE_PARAM_DEPRECATED, lines
            lines = lines[1:]
        assert bad.exit_code == 2 and len(lines) == 1 and lines[0].startswith("error:"), extra
        assert message in lines[0], lines[0]


def test_stream_command_bad_model_is_one_line(tmp_path: Path, ramp_video: Path) -> None:
    result = runner.invoke(app, ["stream", str(tmp_path / "nope.ts"), "--source", str(ramp_video)])
    assert result.exit_code == 2
    lines = result.output.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error:") and "nope.ts" in lines[0]


@pytest.mark.skipif(
    not all(importlib.util.find_spec(m) for m in ("onnx", "onnxscript", "onnxruntime")),
    reason="the onnx extra is not installed (pip install -e '.[onnx]')",
)
def test_stream_runs_an_onnx_and_an_int8_file_alone(tmp_path: Path, ramp_video: Path) -> None:
    """`stream` on a lone ONNX file, fp32 (decodes as eager) and int8 (its contract inside)."""
    from walkintent.export.int8 import quantize_onnx

    export_model(tiny_net(), torch.rand(2, 3, SIZE, SIZE), tmp_path, CONTRACT, ("onnx",))
    frames = random_frames(12, seed=1)
    windows = np.stack([frames[i : i + 4] for i in range(8)])
    images = make_inputs(windows, "dif", SIZE, CONTRACT.crop_roi)
    feeds = [{"input": np.ascontiguousarray(images.transpose(0, 3, 1, 2))}]
    alone = tmp_path / "walker"
    alone.mkdir()
    quantize_onnx(tmp_path / "model.onnx", alone / "model.int8.onnx", feeds)
    (alone / "model.onnx").write_bytes((tmp_path / "model.onnx").read_bytes())

    stream = list(zip(frames, times(12), strict=True))
    eager = [d.raw_class for d in StreamingDecoder(tiny_net(), CONTRACT).decode(stream)]
    fp32 = StreamingDecoder.from_exported(alone / "model.onnx")
    assert fp32.contract == CONTRACT  # from the file's metadata: no contract.json here
    assert [d.raw_class for d in fp32.decode(stream)] == eager
    int8 = StreamingDecoder.from_exported(alone / "model.int8.onnx")
    assert int8.contract.crop_roi == CONTRACT.crop_roi
    assert len(list(int8.decode(stream))) == len(eager)

    args = ["stream", str(alone / "model.int8.onnx"), "--source", str(ramp_video)]
    result = runner.invoke(app, [*args, "--max-decisions", "3"])
    assert result.exit_code == 0, result.output
    assert len(result.stdout.strip().splitlines()) == 3
