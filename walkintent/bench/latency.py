"""Per-decision latency of the online decoder, for every available runtime side by side.

Each runtime runs in its own :class:`~walkintent.online.StreamingDecoder`, so a latency is
exactly what the walker pays per decision: window build + preprocessing + network +
post-processing (``Decision.latency_ms``).  ``warmup`` decisions are made and dropped first
(thread pools, allocator, TorchScript's profiling runs), then ``decisions`` are timed.  Then
the **network alone** is timed on one prepared input ``[1, C, S, S]`` (``decisions`` calls after
``warmup``), and the preprocessing alone (``make_input`` of one window) once for the report:
whole − network − preprocessing is the window, the softmax and the decision rule.  Every
runtime uses ``threads`` intra-op threads (torch, ONNX Runtime, OpenVINO).

Frames are random ``uint8`` images (a pool of 16, cycled) or a video's frames down-sampled to
the contract's rate; only their size matters to the cost.  ``decisions_per_s`` is
``1000 / mean latency``: the rate one decoder sustains back to back (the walker needs 15).
Beside the measurements, the report states the network's GFLOPs per decision, this machine's
float32 matmul GFLOP/s and their quotient, a lower bound on the network's part of the latency.
"""

from __future__ import annotations

import os
import tempfile
import time
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch

from walkintent.bench.compute import (
    MATMUL_REPEATS,
    MATMUL_SIZE,
    count_gflops,
    matmul_gflops_per_s,
)
from walkintent.bench.runtimes import Runtime, Runtimes, runtimes_for_model, runtimes_for_path
from walkintent.data.inputs import make_input
from walkintent.errors import ConfigError, WalkIntentError
from walkintent.export import PreprocessingContract
from walkintent.image_size import DEFAULT_IMAGE_SIZE
from walkintent.online import (
    PAPER_MIN_DURATION_S,
    StreamingDecoder,
    downsample,
    open_source,
    postprocessor_for,
)
from walkintent.vocab import TEMPORAL_HEADS

__all__ = [
    "LatencyReport",
    "LatencyRow",
    "bench_latency",
    "measure_network",
    "measure_runtime",
    "prepared_input",
]

#: Frame size (width, height) of synthetic frames when neither the user nor the contract says.
DEFAULT_FRAME_SIZE = (160, 160)
SYNTHETIC_POOL = 16


@dataclass(frozen=True)
class LatencyRow:
    """Latency statistics of one runtime, milliseconds per decision."""

    runtime: str
    source: str
    decisions: int
    median_ms: float
    p95_ms: float
    max_ms: float
    mean_ms: float
    decisions_per_s: float
    #: The network alone on a prepared input (same number of timed calls).
    network_median_ms: float
    network_p95_ms: float


@dataclass(frozen=True)
class LatencyReport:
    """Everything measured, with what is needed to judge it."""

    model: str
    rows: tuple[LatencyRow, ...]
    notes: tuple[str, ...]
    #: GFLOPs of one decision's forward pass (``None``: could not be counted).
    gflops: float | None
    #: Best of ``matmul_repeats`` float32 ``matmul_size``² matmuls, timed before and after
    #: the rows (the better of the two).
    matmul_gflops_per_s: float
    matmul_size: int
    matmul_repeats: int
    #: ``gflops / matmul_gflops_per_s`` in ms (``None`` without ``gflops``): the fp32
    #: compute floor every row's median is divided by.
    lower_bound_ms: float | None
    #: ``make_input`` of one window alone (crop, form, resize, pad), median ms.
    preprocess_median_ms: float
    image_size: int
    input_form: str
    frames: str
    warmup: int
    decisions: int
    torch_version: str
    threads: int
    device: str
    #: The 1-minute load average at the start (it lags; above ``threads``, other work competed).
    load_average: float | None

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


def compute_floor(gflops: float | None, matmul: float) -> dict[str, Any]:
    """A :class:`LatencyReport`'s compute-floor fields, the same for every benchmark: the matmul
    rate ``matmul`` and how it was measured, and ``gflops`` over it in ms (None without
    ``gflops``), the floor that every row's median is divided by."""
    return {
        "gflops": gflops,
        "matmul_gflops_per_s": matmul,
        "matmul_size": MATMUL_SIZE,
        "matmul_repeats": MATMUL_REPEATS,
        "lower_bound_ms": None if gflops is None else gflops / matmul * 1e3,
    }


@contextmanager
def torch_threads(threads: int | None) -> Iterator[int]:
    """Use ``threads`` intra-op threads inside the block (torch's default when ``None``)."""
    before = torch.get_num_threads()
    if threads is not None:
        if threads < 1:
            raise ConfigError(f"threads must be >= 1, got {threads}")
        torch.set_num_threads(threads)
    try:
        yield torch.get_num_threads()
    finally:
        torch.set_num_threads(before)


def synthetic_frames(frame_size: tuple[int, int], count: int = SYNTHETIC_POOL) -> list[np.ndarray]:
    """Random RGB frames ``uint8 [height, width, 3]`` (seeded: every run sees the same)."""
    width, height = frame_size
    if width < 1 or height < 1:
        raise ConfigError(f"frame size must be positive, got {width}x{height}")
    rng = np.random.default_rng(0)
    return list(rng.integers(0, 256, (count, height, width, 3), dtype=np.uint8))


def source_frames(source: Path | str, fps: float, limit: int) -> list[np.ndarray]:
    """Up to ``limit`` frames of a video (or camera), down-sampled to ``fps``."""
    frames: list[np.ndarray] = []
    with open_source(source) as opened:
        for frame, _ in downsample(opened, opened.fps, fps):
            frames.append(frame)
            if len(frames) >= limit:
                break
    return frames


def prepared_input(contract: Any, frames: Sequence[np.ndarray]) -> tuple[torch.Tensor, float]:
    """The network input of the first window ``[1, C, S, S]`` and the median ms of building it
    (``make_input`` over 20 runs)."""
    roi = contract.crop_roi if contract.crop else None
    window = np.stack([frames[i % len(frames)] for i in range(contract.window)])
    times = []
    for _ in range(20):
        start = time.perf_counter()
        image = make_input(window, contract.input_form, contract.image_size, roi)
        times.append((time.perf_counter() - start) * 1e3)
    batch = torch.from_numpy(np.ascontiguousarray(image.transpose(2, 0, 1)))[None]
    return batch, float(np.median(times))


def measure_network(
    model: Any, batch: torch.Tensor, calls: int, warmup: int
) -> tuple[float, float]:
    """Median and p95 ms of ``model(batch)`` alone (after ``warmup`` calls)."""
    times = []
    with torch.inference_mode():
        for k in range(warmup + calls):
            start = time.perf_counter()
            model(batch)
            if k >= warmup:
                times.append((time.perf_counter() - start) * 1e3)
    return float(np.median(times)), float(np.percentile(times, 95))


def measure_runtime(
    runtime: Runtime,
    frames: Sequence[np.ndarray],
    decisions: int,
    warmup: int,
    device: str = "cpu",
    min_duration_s: float = PAPER_MIN_DURATION_S,
) -> LatencyRow:
    """Push frames (cycled) until ``warmup + decisions`` decisions; statistics of the last ones.
    Then the network alone, as many calls, on the first window's input."""
    contract = runtime.contract
    decoder = StreamingDecoder(runtime.model, contract, postprocessor_for(min_duration_s), device)
    latencies: list[float] = []
    index = 0
    while len(latencies) < warmup + decisions:
        decision = decoder.push(frames[index % len(frames)], index / contract.fps)
        if decision is not None:
            latencies.append(decision.latency_ms)
        index += 1
    timed = np.asarray(latencies[warmup:])
    mean = float(timed.mean())
    batch, _ = prepared_input(contract, frames)
    batch = batch.to(decoder.device)
    net_median, net_p95 = measure_network(decoder.model, batch, decisions, warmup)
    decoder.reset()
    return LatencyRow(
        runtime=runtime.name,
        source=runtime.source,
        decisions=len(timed),
        median_ms=float(np.median(timed)),
        p95_ms=float(np.percentile(timed, 95)),
        max_ms=float(timed.max()),
        mean_ms=mean,
        decisions_per_s=1000.0 / mean,
        network_median_ms=net_median,
        network_p95_ms=net_p95,
    )


def _gflops(runtimes: Runtimes) -> float | None:
    """Count on the eager network when there is one, else on the first runtime that allows it."""
    candidates = sorted(runtimes.items, key=lambda r: r.name != "eager")
    for runtime in candidates:
        if runtime.name.startswith(("onnxruntime", "openvino")):
            continue
        try:
            flops = count_gflops(runtime.model, runtime.contract.image_size)
        except Exception:  # noqa: BLE001  (a runtime the counter cannot see into: try the next)
            continue
        if flops > 0:
            return flops
    return None


def _device_name(device: str) -> str:
    dev = torch.device(device)
    if dev.type == "cuda":
        return f"{device} ({torch.cuda.get_device_name(dev)})"
    return f"{device} ({os.cpu_count()} logical cores)"


def _frames(
    contract: PreprocessingContract,
    source: Path | str | None,
    frame_size: tuple[int, int] | None,
    limit: int,
) -> tuple[list[np.ndarray], str]:
    if source is not None:
        frames = source_frames(source, contract.fps, limit)
        if len(frames) < contract.window:
            raise WalkIntentError(
                f"{source}: fewer than {contract.window} frames at {contract.fps:g} Hz"
            )
        height, width = frames[0].shape[:2]
        return frames, f"{len(frames)} frames of {source} ({width}x{height}, cycled)"
    stored = contract.extra.get("frame_size")
    size = frame_size or (tuple(stored) if stored else DEFAULT_FRAME_SIZE)
    frames = synthetic_frames((int(size[0]), int(size[1])))
    return frames, f"random uint8 {size[0]}x{size[1]} RGB (pool of {len(frames)}, cycled)"


def bench_latency(
    target: Path | str | None = None,
    *,
    model: str | None = None,
    image_size: int = DEFAULT_IMAGE_SIZE,
    input_form: str = "dif",
    decisions: int = 300,
    warmup: int = 20,
    frame_size: tuple[int, int] | None = None,
    source: Path | str | None = None,
    threads: int | None = None,
    device: str = "cpu",
    min_duration_s: float = PAPER_MIN_DURATION_S,
    temporal: str | None = None,
    int8: bool = True,
) -> LatencyReport:
    """Measure every runtime of ``target`` (a file or folder) or of the registered ``model``
    (with ``temporal``, approach 4 around the same backbone too: rows ``eager+tcn`` ...;
    ``int8``: an int8 ONNX file quantised here too).

    ``frame_size`` is (width, height) of synthetic frames (default: the contract's
    ``frame_size``, else 160x160); ``source`` uses a video's frames instead.
    """
    if (target is None) == (model is None):
        raise ConfigError("give either a model file/folder or a registered model name, not both")
    if temporal is not None and model is None:
        raise ConfigError("--temporal adds approach 4 around a --model backbone")
    if temporal is not None and temporal not in TEMPORAL_HEADS:
        known = " or ".join(TEMPORAL_HEADS)
        raise ConfigError(f"--temporal must be {known}, got {temporal!r}")
    if decisions < 1 or warmup < 0:
        raise ConfigError(f"need decisions >= 1 and warmup >= 0, got {decisions} and {warmup}")
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else None
    with torch_threads(threads) as used, tempfile.TemporaryDirectory() as workdir:
        if model is not None:
            # the int8 model made here is calibrated on windows of the benchmark's frames
            spec = PreprocessingContract(input_form=input_form, image_size=image_size)
            pool = _frames(spec, source, frame_size, 64)[0]
            runtimes = runtimes_for_model(model, image_size, input_form, Path(workdir),
                                          temporal, used, int8, pool)  # fmt: skip
        else:
            runtimes = runtimes_for_path(Path(target), Path(workdir), used)
        contract = runtimes.contract
        limit = warmup + decisions + contract.window - 1
        frames, frames_text = _frames(contract, source, frame_size, limit)
        gflops = _gflops(runtimes)  # before the decoders move the networks to `device`
        # the floor is timed before and after the rows, the best kept: on a machine whose
        # load changes during the run, one timing alone would move every ratio
        matmul_before = matmul_gflops_per_s(device=device)
        rows = tuple(
            measure_runtime(r, frames, decisions, warmup, device, min_duration_s)
            for r in runtimes.items
        )
        _, preprocess_ms = prepared_input(contract, frames)
        matmul = max(matmul_before, matmul_gflops_per_s(device=device))
    notes = list(runtimes.notes)
    if any(r.runtime.startswith(("onnxruntime", "openvino")) for r in rows):
        notes.append(
            f"ONNX Runtime and OpenVINO use {used} intra-op thread(s) too (ORT: inter-op 1, "
            "sequential, no spinning; OpenVINO: 1 stream, latency hint)"
        )
    return LatencyReport(
        model=runtimes.model_name,
        rows=rows,
        notes=tuple(notes),
        **compute_floor(gflops, matmul),
        preprocess_median_ms=preprocess_ms,
        image_size=contract.image_size,
        input_form=contract.input_form,
        frames=frames_text,
        warmup=warmup,
        decisions=decisions,
        torch_version=torch.__version__,
        threads=used,
        device=_device_name(device),
        load_average=load,
    )
