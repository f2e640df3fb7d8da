"""The runtimes an export runs in: TorchScript, ``torch.export``, ONNX Runtime and OpenVINO.

Each loader gives a callable on CPU tensors, set up as the walker should run it (ONNX Runtime
and OpenVINO pinned to ``threads`` threads, no spinning). TorchScript is deprecated from torch
2.11 on; its ``FutureWarning`` (``torch.jit.X is deprecated``) is silenced here, and only that
one, because the on-board runtime still needs it.
"""

from __future__ import annotations

import importlib.util
import warnings
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import torch
from torch import Tensor

from walkintent.errors import ConfigError, WalkIntentError

__all__ = [
    "ORT_CPU",
    "StepFn",
    "load_program",
    "load_torchscript",
    "onnx_runner",
    "onnx_step",
    "openvino_model",
    "ort_session",
    "silence_torchscript_deprecation",
]

ORT_CPU = "CPUExecutionProvider"

#: A per-step model: ``(window, state) -> (logits, state)``.
StepFn = Callable[[Tensor, Tensor], Any]

# The FutureWarning of every torch.jit entry point reads "`torch.jit.<name>` is deprecated. ..."
_TS_DEPRECATION = r"`torch\.jit\.[\w.]+` is deprecated"


@contextmanager
def silence_torchscript_deprecation() -> Iterator[None]:
    """Hide torch ≥ 2.11's TorchScript deprecation ``FutureWarning`` — and no other warning."""
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message=_TS_DEPRECATION, category=FutureWarning)
        yield


def load_torchscript(path: Path) -> Callable[[Tensor], Any]:
    with silence_torchscript_deprecation():
        return torch.jit.load(str(path), map_location="cpu")


def load_program(path: Path) -> Callable[[Tensor], Any]:
    return torch.export.load(str(path)).module()


def ort_session(path: Path | str, provider: str = ORT_CPU, threads: int | None = None) -> Any:
    """An ONNX Runtime session on one execution provider, pinned as the walker should run it.

    ``intra_op_num_threads = threads`` (the calling thread is one of them; ``None``: torch's
    current thread count, so that ``--threads`` / ``torch.set_num_threads`` governs both
    runtimes), one inter-op thread, sequential execution, and no spinning after a run: ONNX
    Runtime's default spins its pool on every core, which steals the cores from the camera,
    the preprocessing and the rest of the walker (and from other jobs on a shared machine).
    """
    if importlib.util.find_spec("onnxruntime") is None:
        raise WalkIntentError(f"{path}: running ONNX needs onnxruntime, which is not installed")
    import onnxruntime as ort

    threads = torch.get_num_threads() if threads is None else int(threads)
    if threads < 1:
        raise ConfigError(f"threads must be >= 1, got {threads}")
    options = ort.SessionOptions()
    options.intra_op_num_threads = threads
    options.inter_op_num_threads = 1
    options.execution_mode = ort.ExecutionMode.ORT_SEQUENTIAL
    options.add_session_config_entry("session.intra_op.allow_spinning", "0")
    providers = [provider] if provider == ORT_CPU else [provider, ORT_CPU]
    try:
        return ort.InferenceSession(str(path), sess_options=options, providers=providers)
    except Exception as exc:  # noqa: BLE001  (ORT raises its own Fail/InvalidGraph types)
        first = str(exc).strip().splitlines()[0] if str(exc) else type(exc).__name__
        raise WalkIntentError(f"{path}: ONNX Runtime cannot load it ({first})") from None


def onnx_runner(
    path: Path, provider: str = ORT_CPU, threads: int | None = None
) -> Callable[[Tensor], Tensor]:
    session = ort_session(path, provider, threads)
    name = session.get_inputs()[0].name

    def run(x: Tensor) -> Tensor:
        return torch.from_numpy(session.run(None, {name: x.cpu().numpy()})[0])

    return run


def onnx_step(path: Path, provider: str = ORT_CPU, threads: int | None = None) -> StepFn:
    """A per-step ONNX file as ``(window, state) → (logits, state)`` in ONNX Runtime
    (``provider``, ``threads``: see :func:`ort_session`)."""
    session = ort_session(path, provider, threads)
    names = [i.name for i in session.get_inputs()]

    def run(window: Tensor, state: Tensor) -> tuple[Tensor, Tensor]:
        feeds = {names[0]: window.cpu().numpy(), names[1]: state.cpu().numpy()}
        logits, new_state = session.run(None, feeds)
        return torch.from_numpy(logits), torch.from_numpy(new_state)

    return run


def openvino_model(path: Path, threads: int | None, int8: bool) -> Callable[[Tensor], Tensor]:
    """An ONNX file compiled by OpenVINO's CPU plugin, batch 1, ``threads`` inference threads
    (one stream, latency hint); f32 precision unless the file is int8 (QDQ runs as int8)."""
    import openvino as ov

    core = ov.Core()
    model = core.read_model(str(path))
    if len(model.inputs) != 1:
        raise WalkIntentError(f"{path}: OpenVINO rows take one-input models (no per-step state)")
    shape = model.input(0).get_partial_shape()
    shape[0] = 1
    model.reshape({model.input(0): shape})
    # OpenVINO's compile properties (not an experiment config)
    properties: dict[str, Any] = {"PERFORMANCE_HINT": "LATENCY", "NUM_STREAMS": 1}
    if threads is not None:
        properties["INFERENCE_NUM_THREADS"] = int(threads)
    if not int8:
        properties["INFERENCE_PRECISION_HINT"] = "f32"
    request = core.compile_model(model, "CPU", properties).create_infer_request()

    def run(x: Tensor) -> Tensor:
        request.infer({0: x.detach().cpu().numpy()})
        return torch.from_numpy(request.get_output_tensor(0).data.copy())

    return run
