"""Per-decision latency of a kinematic decoder (approach 4, ``temporal.inputs: kinematics``),
the geometry extraction included.

What the walker pays per 15 Hz tick: the depth frame's leg mask and its quality control, the
leg geometry and its rates (:class:`walkintent.kinematics.depth.LegKinematics`: one depth frame
in, one feature row out), one step of the decoder with its state, the softmax and the decision
rule. Every runtime of the model is timed that way side by side (eager, and each exported
per-step file of the run: TorchScript, torch.export, ONNX Runtime fp32 and int8), then the
decoder step alone (``network_*``) and the geometry alone (the report's
``preprocess_median_ms``).

The depth frames are the first trial of the run's dataset (or ``data_dir``), at the model rate
and cycled: random depth has no legs, so its geometry would cost nothing like a real frame's.
"""

from __future__ import annotations

import os
import time
from pathlib import Path
from typing import Any

import numpy as np
import torch

from walkintent.bench.compute import matmul_gflops_per_s
from walkintent.bench.latency import LatencyReport, LatencyRow, compute_floor, torch_threads
from walkintent.data.api import load_recordings
from walkintent.data.cache import PrepParams
from walkintent.errors import ConfigError, WalkIntentError
from walkintent.export import is_kinematic_contract, load_exported, read_contract
from walkintent.kinematics.depth import LegKinematics
from walkintent.masks.depth import floor_plane
from walkintent.models.temporal import StatefulModel, stateful_model
from walkintent.online.rules import decision_rule, rule_decide
from walkintent.replay.kinematic import load_kinematic_model
from walkintent.run.folder import RunFolder
from walkintent.run.source import source_config

__all__ = ["bench_kinematic_latency", "is_kinematic_target", "kinematic_runtimes"]

#: Exported per-step files timed beside the eager step, in this order.
FILES = (("torchscript", "model.ts"), ("export", "model.pt2"), ("onnxruntime", "model.onnx"),
         ("onnxruntime int8", "model.int8.onnx"))  # fmt: skip


def is_kinematic_target(target: Path | str) -> bool:
    """Whether ``target`` (a run folder, an export folder or a model file) is a kinematic
    decoder, told by its config or its contract without loading a network."""
    target = Path(target)
    config = source_config(target)
    if config is not None:
        temporal = config.get("temporal") or {}
        return temporal.get("inputs", "frames") == "kinematics"
    file = target / "model.onnx" if target.is_dir() else target
    for candidate in (file, target / "model.ts") if target.is_dir() else (file,):
        if candidate.is_file():
            return is_kinematic_contract(read_contract(candidate))
    return False


def kinematic_runtimes(target: Path) -> tuple[Any, list[tuple[str, str, StatefulModel]]]:
    """The contract and ``(name, source, step)`` of every runtime of a kinematic run folder,
    export folder or per-step file."""
    model = load_kinematic_model(target)
    if model is None:
        raise ConfigError(f"{target}: not a kinematic decoder (temporal.inputs: kinematics)")
    runtimes: list[tuple[str, str, StatefulModel]] = []
    folder = target if target.is_dir() else None
    if model.net is not None:
        runtimes.append(("eager", "checkpoint", stateful_model(model.net.eval())))
    if folder is None:
        assert model.step is not None
        runtimes.append((target.suffix.lstrip("."), str(target), model.step))
    else:
        for name, file in FILES:
            if (folder / file).is_file():
                step = load_exported(folder / file, threads=torch.get_num_threads()).model
                assert isinstance(step, StatefulModel)
                runtimes.append((name, file, step))
    return model.contract, runtimes


def _depth_frames(target: Path, data_dir: Path | str | None, limit: int) -> tuple[Any, np.ndarray]:
    """The first trial of the dataset and its depth frames at the model rate (at most
    ``limit``)."""
    if data_dir is None:
        run_dir = target if target.is_dir() else target.parent
        if not RunFolder.is_run(run_dir):
            raise ConfigError(f"{target}: give the dataset (--data) whose depth frames to time")
        data_dir = RunFolder(run_dir).dataset(None)
    recordings = load_recordings(data_dir, progress=False)
    trial = recordings.trials_of(list(recordings.participant_ids()))[0]
    selection = PrepParams().frames(trial)
    frames = trial.read_depth_stream(selection.depth[:limit])
    return trial, np.asarray(frames)


def _geometry(trial: Any, depth: np.ndarray) -> Any:
    plane = floor_plane(depth[: min(len(depth), 8)], trial.camera)
    return LegKinematics(trial.camera, plane)


def _row(features: np.ndarray, valid: np.ndarray, width: int) -> torch.Tensor:
    """The decoder's input of one tick: the leg row with NaN where invalid, padded with NaN to
    ``width`` (odometry columns a bench frame does not have)."""
    x = np.full(width, np.nan, dtype=np.float32)
    x[: len(features)] = np.where(valid, features, np.nan)
    return torch.from_numpy(x)[None]


def _stats(times: list[float]) -> tuple[float, float, float, float]:
    arr = np.asarray(times)
    return float(np.median(arr)), float(np.percentile(arr, 95)), float(arr.max()), float(arr.mean())


def bench_kinematic_latency(
    target: Path | str,
    *,
    decisions: int = 300,
    warmup: int = 20,
    threads: int | None = None,
    data_dir: Path | str | None = None,
    rule: str = "filter",
) -> LatencyReport:
    """Time every runtime of a kinematic decoder per whole decision (module docstring)."""
    target = Path(target)
    if decisions < 1 or warmup < 0:
        raise ConfigError(f"need decisions >= 1 and warmup >= 0, got {decisions} and {warmup}")
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else None
    with torch_threads(threads) as used:
        contract, runtimes = kinematic_runtimes(target)
        width = int(contract.extra.get("num_features") or len(contract.extra["kinematic_features"]))
        trial, depth = _depth_frames(target, data_dir, 150)
        if not len(depth):
            raise WalkIntentError(f"{trial.path}: no depth frame to time")
        matmul_before = matmul_gflops_per_s()
        rows, geometry_times = [], []
        for name, source, step in runtimes:
            geometry = _geometry(trial, depth)
            decider = decision_rule(rule)
            step.reset()
            whole, net = [], []
            with torch.inference_mode():
                for i in range(warmup + decisions):
                    start = time.perf_counter()
                    features, valid = geometry.step(depth[i % len(depth)], i, i / contract.fps)
                    mid = time.perf_counter()
                    x = _row(features, valid, width)
                    logits = step(x)
                    after = time.perf_counter()
                    p = torch.softmax(torch.as_tensor(logits).float(), 1)[0].numpy()
                    rule_decide(decider, p, i / contract.fps)
                    end = time.perf_counter()
                    if i >= warmup:
                        whole.append((end - start) * 1e3)
                        net.append((after - mid) * 1e3)
                        geometry_times.append((mid - start) * 1e3)
            median, p95, worst, mean = _stats(whole)
            rows.append(LatencyRow(
                runtime=name, source=source, decisions=len(whole), median_ms=median, p95_ms=p95,
                max_ms=worst, mean_ms=mean, decisions_per_s=1000.0 / mean,
                network_median_ms=float(np.median(net)),
                network_p95_ms=float(np.percentile(net, 95)),
            ))  # fmt: skip
        matmul = max(matmul_before, matmul_gflops_per_s())
    geometry_ms = float(np.median(geometry_times))
    notes = (
        "whole decision = depth leg mask + quality control + leg geometry and rates "
        f"(median {geometry_ms:.2f} ms alone) + decoder step + softmax + the {rule} rule; "
        "net = the decoder step alone",
        f"depth frames: {len(depth)} frames of {trial.meta.trial_id} at the model rate, cycled",
    )
    return LatencyReport(
        model=f"kinematic_decoder ({contract.extra.get('kinematics', 'depth')} kinematics, "
        f"{width} features)",
        rows=tuple(rows),
        notes=notes,
        **compute_floor(None, matmul),
        preprocess_median_ms=geometry_ms,
        image_size=contract.image_size,
        input_form="kinematics",
        frames=f"depth of {trial.meta.trial_id} ({depth.shape[2]}x{depth.shape[1]}, cycled)",
        warmup=warmup,
        decisions=decisions,
        torch_version=torch.__version__,
        threads=used,
        device=f"cpu ({os.cpu_count()} logical cores)",
        load_average=load,
    )
