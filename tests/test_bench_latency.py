"""``walkintent bench latency``: the rows it measures and what it reports beside them."""

from __future__ import annotations

import importlib.util
import json
import os
from pathlib import Path

import cv2
import numpy as np
import pytest
import torch
from conftest import make_fake_run
from torch import nn
from typer.testing import CliRunner
from walkintent_cli.main import app

from walkintent.bench import LatencyReport, bench_latency, count_gflops
from walkintent.bench.runtimes import ort_providers
from walkintent.errors import ConfigError
from walkintent.export import export_model

runner = CliRunner()
# A --model run exports ONNX and measures it in ONNX Runtime when the onnx extra is installed
# (dev includes it, so CI measures it); without it the row is missing and a note says why.
HAS_ONNX = all(importlib.util.find_spec(m) for m in ("onnx", "onnxscript", "onnxruntime"))
#: CI installs the dev extra, which has OpenVINO: there its rows must be measured.
HAS_OPENVINO = importlib.util.find_spec("openvino") is not None or bool(os.environ.get("CI"))


def onnx_rows(int8: bool = False) -> list[str]:
    """The rows one ONNX file gets: a row per local ONNX Runtime provider, then OpenVINO."""
    base = "onnxruntime-int8" if int8 else "onnxruntime"
    suffixes = [
        "" if p == "CPUExecutionProvider" else f"[{p.removesuffix('ExecutionProvider').lower()}]"
        for p in ort_providers()
    ]
    openvino = ["openvino-int8" if int8 else "openvino"] if HAS_OPENVINO else []
    return [base + s for s in suffixes] + openvino


MODEL_ROWS = ["eager", "torchscript", *(onnx_rows() + onnx_rows(int8=True) if HAS_ONNX else [])]


def check_rows(report: LatencyReport, runtimes: list[str], decisions: int) -> None:
    assert [row.runtime for row in report.rows] == runtimes
    for row in report.rows:
        assert row.decisions == decisions
        assert 0 < row.median_ms <= row.p95_ms <= row.max_ms
        assert row.decisions_per_s == pytest.approx(1000 / row.mean_ms)
        assert 0 < row.network_median_ms <= row.network_p95_ms
    assert report.preprocess_median_ms > 0


@pytest.fixture(scope="module")
def resnet18_report() -> LatencyReport:
    return bench_latency(model="resnet18", image_size=32, decisions=20, warmup=2)


def test_model_name_gives_eager_torchscript_and_onnx_runtime(
    resnet18_report: LatencyReport,
) -> None:
    report = resnet18_report
    check_rows(report, MODEL_ROWS, 20)
    assert report.gflops is not None and report.gflops > 0
    assert report.matmul_gflops_per_s > 0
    assert report.lower_bound_ms == pytest.approx(report.gflops / report.matmul_gflops_per_s * 1e3)
    assert report.threads == torch.get_num_threads()
    assert report.torch_version == torch.__version__
    json.dumps(report.to_dict())  # JSON-ready


def test_onnx_runtime_is_measured_or_its_absence_noted(resnet18_report: LatencyReport) -> None:
    names = [row.runtime for row in resnet18_report.rows]
    if importlib.util.find_spec("onnxruntime") is None:
        assert "onnxruntime" not in names
        assert any("onnxruntime not installed" in note for note in resnet18_report.notes)
    elif HAS_ONNX:
        assert "onnxruntime" in names and "onnxruntime-int8" in names
        assert any("intra-op thread" in note for note in resnet18_report.notes)
        assert any("int8 rows: random weights" in note for note in resnet18_report.notes)
        row = resnet18_report.rows[names.index("onnxruntime")]
        assert row.source == "in memory"  # exported here, checked against eager first
        assert not any("Azure" in name for name in names)  # a remote provider is no runtime
    else:  # onnxruntime without onnx/onnxscript: nothing can be exported to run in it
        assert "onnxruntime" not in names
        assert any("onnxruntime not measured" in note for note in resnet18_report.notes)


def test_gflops_of_a_known_network() -> None:
    net = nn.Sequential(nn.Conv2d(3, 8, 3, padding=1, bias=False), nn.Flatten())
    # 2 FLOPs per multiply-add: 2 * (8 * 3 * 3 * 3) per output pixel, 16 * 16 pixels
    assert count_gflops(net, 16) == pytest.approx(2 * 8 * 27 * 256 / 1e9)


def test_export_folder_and_file(tmp_path: Path) -> None:
    net = nn.Sequential(nn.Conv2d(3, 4, 3), nn.AdaptiveAvgPool2d(1), nn.Flatten())
    contract = {"input_form": "add", "image_size": 16}
    export_model(net, torch.rand(2, 3, 16, 16), tmp_path, contract, ("torchscript", "export"))
    threads_before = torch.get_num_threads()

    folder = bench_latency(tmp_path, decisions=3, warmup=1, frame_size=(40, 30), threads=1)
    check_rows(folder, ["torchscript", "torch.export"], 3)
    assert folder.threads == 1 and torch.get_num_threads() == threads_before
    assert folder.gflops is not None and folder.gflops > 0  # counted through TorchScript
    assert "40x30" in folder.frames

    single = bench_latency(tmp_path / "model.ts", decisions=2, warmup=0)
    check_rows(single, ["torchscript"], 2)


@pytest.mark.skipif(
    not HAS_ONNX and not os.environ.get("CI"),  # CI installs the onnx extra: there it must run
    reason="the onnx extra is not installed (pip install -e '.[onnx]')",
)
def test_export_folder_with_onnx(tmp_path: Path) -> None:
    net = nn.Sequential(nn.Conv2d(3, 4, 3), nn.AdaptiveAvgPool2d(1), nn.Flatten())
    results = export_model(
        net, torch.rand(2, 3, 16, 16), tmp_path, {"image_size": 16}, ("torchscript", "onnx")
    )
    assert results["onnx"]["verified"] is True

    folder = bench_latency(tmp_path, decisions=3, warmup=1, threads=1)
    check_rows(folder, ["torchscript", *onnx_rows()], 3)
    assert folder.rows[1].source == str(tmp_path / "model.onnx")
    assert any("1 intra-op thread" in note for note in folder.notes)

    # an int8 file in the folder is measured on every runtime too
    from walkintent.export.int8 import quantize_onnx

    feeds = [{"input": torch.rand(2, 3, 16, 16).numpy()}]
    quantize_onnx(tmp_path / "model.onnx", tmp_path / "model.int8.onnx", feeds)
    single = bench_latency(tmp_path / "model.int8.onnx", decisions=2, warmup=0, threads=1)
    check_rows(single, onnx_rows(int8=True), 2)
    assert single.gflops is None and single.lower_bound_ms is None  # no network to count


def test_frames_from_a_video(tmp_path: Path) -> None:
    net = nn.Sequential(nn.Conv2d(3, 4, 3), nn.AdaptiveAvgPool2d(1), nn.Flatten())
    export_model(net, torch.rand(2, 3, 16, 16), tmp_path, {"image_size": 16}, ("torchscript",))
    video = tmp_path / "clip.mp4"
    writer = cv2.VideoWriter(str(video), cv2.VideoWriter_fourcc(*"mp4v"), 30.0, (40, 30))
    for value in range(0, 240, 20):  # 12 frames at 30 Hz: 6 at 15 Hz
        writer.write(np.full((30, 40, 3), value, np.uint8))
    writer.release()

    report = bench_latency(tmp_path / "model.ts", source=video, decisions=4, warmup=1)
    check_rows(report, ["torchscript"], 4)
    assert report.frames.startswith(f"6 frames of {video} (40x30")


def test_run_folder_gives_eager_and_an_export(tmp_path: Path) -> None:
    make_fake_run(tmp_path, {"input_form": "dif", "image_size": 32}, model="resnet18")
    report = bench_latency(tmp_path, decisions=2, warmup=0)
    check_rows(report, ["eager", "torchscript"], 2)
    assert report.rows[1].source == "in memory"  # the run had no model.ts


def test_model_or_file_not_both() -> None:
    with pytest.raises(ConfigError, match="either"):
        bench_latency()
    with pytest.raises(ConfigError, match="either"):
        bench_latency("model.ts", model="resnet18")


def test_cli_prints_the_table_and_writes_json(tmp_path: Path) -> None:
    out = tmp_path / "latency.json"
    args = ["bench", "latency", "--model", "resnet18", "--image-size", "32"]
    args += ["--decisions", "5", "--warmup", "1", "--frame-size", "64x48", "--json", str(out)]
    result = runner.invoke(app, args)
    assert result.exit_code == 0, result.output
    for text in ("eager", "torchscript", "median ms", "GFLOP/s", "threads", torch.__version__):
        assert text in result.stdout
    for text in ("/ floor", "net median", "p95/median", "compute floor", "preprocessing alone"):
        assert text in result.stdout
    saved = json.loads(out.read_text())
    assert [row["runtime"] for row in saved["rows"]] == MODEL_ROWS
    assert saved["decisions"] == 5
    assert all(row["network_median_ms"] > 0 for row in saved["rows"])


@pytest.mark.slow
def test_cli_without_int8_and_with_threads(tmp_path: Path) -> None:
    out = tmp_path / "latency.json"
    args = ["bench", "latency", "--model", "resnet18", "--image-size", "32", "--no-int8"]
    result = runner.invoke(app, [*args, "--decisions", "2", "--warmup", "0", "--threads", "1",
                                 "--json", str(out)])  # fmt: skip
    assert result.exit_code == 0, result.output
    saved = json.loads(out.read_text())
    assert saved["threads"] == 1
    assert [row["runtime"] for row in saved["rows"]] == MODEL_ROWS[: 2 + len(onnx_rows())]


def test_cli_unknown_model_is_one_line() -> None:
    result = runner.invoke(app, ["bench", "latency", "--model", "nonet", "--decisions", "1"])
    assert result.exit_code == 2
    lines = result.output.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error:") and "nonet" in lines[0]
