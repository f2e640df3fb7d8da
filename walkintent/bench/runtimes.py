"""The runtimes a latency benchmark compares, each a callable network with its contract.

From ``--model NAME``: the eager network (random weights, ``weights="none"``) and its exports
made here by :func:`walkintent.export.export_model` (so each is checked against eager, and is
what the walker would get), plus ``model.int8.onnx`` quantised here (:mod:`walkintent.export.int8`)
on windows of the benchmark's own frames — random weights, so only its speed means something.
From a file: that file.  From an export folder: every export in it.  From a run folder: its best
checkpoint (eager) and its exports, TorchScript exported here when the run has none.

Every ONNX file (fp32 and int8) gets a row per ONNX Runtime execution provider available here
(``onnxruntime.get_available_providers()``; the CPU provider's row is ``onnxruntime``, the
others ``onnxruntime[cuda]`` ...), and, when ``openvino`` is importable, an ``openvino`` row
(its CPU plugin, batch fixed at 1, f32 precision for the fp32 file: OpenVINO would otherwise
run bf16 on CPUs with AMX). All of them use ``threads`` intra-op threads. A missing runtime or
provider is a note, never an error.
"""

from __future__ import annotations

import importlib.util
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import Tensor, nn

from walkintent.data.inputs import make_input
from walkintent.errors import ConfigError, WalkIntentError
from walkintent.export import (
    ALL_FILE_NAMES,
    INT8_FILE,
    INT8_FORMAT,
    ORT_CPU,
    PreprocessingContract,
    export_model,
    export_step_model,
    load_exported,
)
from walkintent.export.int8 import quantize_onnx
from walkintent.export.runtimes import openvino_model
from walkintent.models import get_model
from walkintent.models.stateful import is_stateful
from walkintent.run.folder import RunFolder
from walkintent.run.source import is_run_folder, run_network

__all__ = [
    "RUNTIME_NAMES",
    "Runtime",
    "Runtimes",
    "ort_providers",
    "runtimes_for_model",
    "runtimes_for_path",
]

#: Export format → the runtime's name in the results.
RUNTIME_NAMES: dict[str, str] = {
    "torchscript": "torchscript",
    "export": "torch.export",
    "onnx": "onnxruntime",
    INT8_FORMAT: "onnxruntime-int8",
}
_NO_ORT = "onnxruntime not installed: ONNX Runtime not measured"
#: Providers that are not a local runtime (Azure sends the inputs to a remote endpoint).
_REMOTE_PROVIDERS = {"AzureExecutionProvider"}
#: Windows of the benchmark's frames that calibrate the int8 model of ``--model``.
BENCH_CALIBRATION = 8


@dataclass(frozen=True)
class Runtime:
    """One way of running the network."""

    name: str
    model: Callable[[Tensor], Any]
    contract: PreprocessingContract
    #: Where the network came from: a file, or "in memory".
    source: str


@dataclass
class Runtimes:
    """The runtimes to compare, and why any expected one is missing."""

    model_name: str
    items: list[Runtime] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)

    @property
    def contract(self) -> PreprocessingContract:
        return self.items[0].contract

    @property
    def eager(self) -> nn.Module | None:
        found = [r.model for r in self.items if r.name == "eager"]
        return found[0] if found else None  # type: ignore[return-value]


def _has_ort() -> bool:
    return importlib.util.find_spec("onnxruntime") is not None


def _has_openvino() -> bool:
    return importlib.util.find_spec("openvino") is not None


def ort_providers() -> list[str]:
    """ONNX Runtime's execution providers here, the CPU one first, remote ones left out."""
    if not _has_ort():
        return []
    import onnxruntime as ort

    found = [p for p in ort.get_available_providers() if p not in _REMOTE_PROVIDERS]
    return sorted(found, key=lambda p: p != ORT_CPU)


def _provider_suffix(provider: str) -> str:
    return "" if provider == ORT_CPU else f"[{provider.removesuffix('ExecutionProvider').lower()}]"


def _add_onnx(
    runtimes: Runtimes, path: Path, threads: int | None, source: str, suffix: str = ""
) -> None:
    """Rows for one ONNX file: each ONNX Runtime provider, then OpenVINO."""
    if not _has_ort():
        runtimes.notes.append(f"{path.name}: {_NO_ORT}")
        return
    int8 = path.name.endswith(INT8_FILE)
    base = RUNTIME_NAMES[INT8_FORMAT if int8 else "onnx"]
    for provider in ort_providers():
        name = base + _provider_suffix(provider) + suffix
        try:
            exported = load_exported(path, provider=provider, threads=threads)
        except WalkIntentError as exc:
            runtimes.notes.append(f"{name} not measured: {exc}")
            continue
        runtimes.items.append(Runtime(name, exported, exported.contract, source))
    name = ("openvino-int8" if int8 else "openvino") + suffix
    if not _has_openvino():
        runtimes.notes.append(f"{name} not measured: openvino not installed")
        return
    exported = load_exported(path, threads=threads)  # the contract
    if exported.contract.extra.get("stateful"):
        runtimes.notes.append(f"{name} not measured: per-step files carry a state input")
        return
    try:
        model = openvino_model(path, threads, int8)
    except Exception as exc:  # noqa: BLE001  (OpenVINO raises RuntimeError subclasses)
        first = str(exc).strip().splitlines()[0] if str(exc) else type(exc).__name__
        runtimes.notes.append(f"{name} not measured: {first[:200]}")
        return
    runtimes.items.append(Runtime(name, model, exported.contract, source))


def _add_exports(runtimes: Runtimes, folder: Path, threads: int | None) -> None:
    """Every export file in ``folder`` (ONNX files on every runtime that can run them)."""
    for fmt, file_name in ALL_FILE_NAMES.items():
        path = folder / file_name
        if not path.is_file():
            continue
        if path.suffix == ".onnx":
            _add_onnx(runtimes, path, threads, str(path))
            continue
        exported = load_exported(path)
        runtimes.items.append(Runtime(RUNTIME_NAMES[fmt], exported, exported.contract, str(path)))


def _calibration_feeds(
    contract: PreprocessingContract, frames: list[np.ndarray] | None, stateful: bool
) -> list[dict[str, np.ndarray]]:
    """Windows of the benchmark's frames through the contract's preprocessing (random frames
    when none are given); a per-step file's state starts at zeros."""

    if not frames:
        rng = np.random.default_rng(0)
        frames = list(rng.integers(0, 256, (16, 160, 160, 3), dtype=np.uint8))
    roi = contract.crop_roi if contract.crop else None
    images = []
    for k in range(BENCH_CALIBRATION):
        window = np.stack([frames[(k + i) % len(frames)] for i in range(contract.window)])
        image = make_input(window, contract.input_form, contract.image_size, roi)
        images.append(np.ascontiguousarray(image.transpose(2, 0, 1))[None])
    if stateful:
        state = np.zeros(contract.extra["state_shape"], np.float32)
        return [{"window": x, "state": state} for x in images]
    return [{"input": np.concatenate(images)}]


def _export_here(
    runtimes: Runtimes,
    net: nn.Module,
    workdir: Path,
    formats: list[str],
    threads: int | None,
    contract: PreprocessingContract | None = None,
    suffix: str = "",
    frames: list[np.ndarray] | None = None,
) -> None:
    """Export ``net`` into ``workdir`` (checked against eager) and add each export; an
    approach-4 network is exported as its per-step module (its state carried by the decoder).
    ``onnx-int8`` is quantised from the ONNX file on windows of ``frames``."""
    contract = contract or runtimes.contract
    int8 = INT8_FORMAT in formats
    formats = [f for f in formats if f != INT8_FORMAT]
    workdir.mkdir(parents=True, exist_ok=True)
    if is_stateful(net):
        results = export_step_model(net, workdir, contract, formats=formats)  # type: ignore[arg-type]
    else:
        size = contract.image_size
        generator = torch.Generator().manual_seed(0)
        example = torch.rand(2, contract.in_channels, size, size, generator=generator)
        results = export_model(net, example, workdir, contract, formats=formats)
    for fmt, info in results.items():
        name = RUNTIME_NAMES[fmt] + suffix
        if "skipped" in info:
            runtimes.notes.append(f"{name} not measured: {info['skipped']}")
            continue
        if fmt == "onnx":
            _add_onnx(runtimes, Path(info["path"]), threads, "in memory", suffix)
            continue
        exported = load_exported(info["path"])
        runtimes.items.append(Runtime(name, exported, exported.contract, "in memory"))
    if int8 and "path" in results.get("onnx", {}):
        fp32 = Path(results["onnx"]["path"])
        spec = load_exported(fp32, threads=threads).contract
        feeds = _calibration_feeds(spec, frames, bool(spec.extra.get("stateful")))
        quantize_onnx(fp32, workdir / INT8_FILE, feeds, spec,
                      calibration_note="benchmark frames (random weights: speed only)")  # fmt: skip
        _add_onnx(runtimes, workdir / INT8_FILE, threads, "in memory", suffix)
        if not suffix:
            runtimes.notes.append(
                f"int8 rows: random weights calibrated on {BENCH_CALIBRATION} windows of the "
                "benchmark's frames, not verified: their speed is a trained model's, their "
                "decisions are not"
            )


def _formats_to_make(int8: bool) -> list[str]:
    if not _has_ort():
        return ["torchscript"]
    return ["torchscript", "onnx", *([INT8_FORMAT] if int8 else [])]


def runtimes_for_model(
    name: str,
    image_size: int,
    input_form: str,
    workdir: Path,
    temporal: str | None = None,
    threads: int | None = None,
    int8: bool = True,
    frames: list[np.ndarray] | None = None,
) -> Runtimes:
    """A registered network with random weights: eager, TorchScript, ONNX (fp32 and int8) on
    every runtime available (see the module docstring).

    ``temporal`` (``tcn`` or ``gru``) adds approach 4 around the same backbone, in the same run:
    its eager decoder streamed step by step (``eager+tcn``) and its per-step exports
    (``torchscript+tcn`` ...), the head's default size (``temporal_decoder``'s defaults).
    """
    contract = PreprocessingContract(input_form=input_form, image_size=image_size, model=name)
    net = get_model(name, num_classes=len(contract.classes), weights="none").eval()
    runtimes = Runtimes(name, [Runtime("eager", net, contract, "in memory")])
    if not _has_ort():
        runtimes.notes.append(_NO_ORT)
    _export_here(runtimes, net, workdir, _formats_to_make(int8), threads, frames=frames)
    if temporal is not None:
        decoder = get_model("temporal_decoder", backbone=name, head=temporal,
                            num_classes=len(contract.classes), weights="none").eval()  # fmt: skip
        suffix = f"+{temporal}"
        runtimes.items.append(Runtime("eager" + suffix, decoder, contract, "in memory"))
        folder = workdir / f"temporal-{temporal}"
        _export_here(runtimes, decoder, folder, _formats_to_make(int8), threads, contract,
                     suffix, frames)  # fmt: skip
        runtimes.model_name = f"{name} (+ approach 4, {temporal} head)"
    return runtimes


def runtimes_for_path(path: Path, workdir: Path, threads: int | None = None) -> Runtimes:
    """A model file, an export folder or a run folder (see the module docstring)."""
    path = Path(path)
    if path.is_file():
        runtimes = Runtimes(path.name)
        if path.suffix == ".onnx":
            _add_onnx(runtimes, path, threads, str(path))
            if not runtimes.items:
                raise WalkIntentError(f"{path}: no runtime here can run it ({runtimes.notes})")
        else:
            exported = load_exported(path)
            runtime = Runtime(RUNTIME_NAMES[exported.format], exported, exported.contract,
                              str(path))  # fmt: skip
            runtimes.items.append(runtime)
        runtimes.model_name = runtimes.contract.model or path.name
        return runtimes
    if not path.is_dir():
        raise WalkIntentError(f"{path}: no such model file or folder")
    runtimes = Runtimes(path.name)
    if is_run_folder(path):
        net, contract = run_network(RunFolder(path))
        runtimes.items.append(Runtime("eager", net, contract, f"{path} (checkpoint)"))
    _add_exports(runtimes, path, threads)
    if not runtimes.items:
        raise ConfigError(f"{path}: holds no exported model and is not a run folder")
    names = {r.name for r in runtimes.items}
    if runtimes.eager is not None and "torchscript" not in names:
        _export_here(runtimes, runtimes.eager, workdir, ["torchscript"], threads)
    runtimes.model_name = runtimes.contract.model or path.name
    return runtimes
