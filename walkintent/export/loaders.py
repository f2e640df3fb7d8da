"""Load an export for walkintent users (the walker itself needs only torch or ONNX Runtime).

Any model file (``model.ts``, ``model.pt2``, ``model.onnx``, ``model.int8.onnx``) or export
folder becomes an :class:`ExportedModel`: a callable from a prepared batch to logits, with the
contract read from the file itself. A per-step file (approach 4) is wrapped so that it is
called like the others and carries its state.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import torch
from torch import Tensor

from walkintent.errors import WalkIntentError
from walkintent.export.contract import PreprocessingContract, read_contract
from walkintent.export.formats import FILE_NAMES, INT8_FORMAT
from walkintent.export.runtimes import (
    ORT_CPU,
    StepFn,
    load_program,
    load_torchscript,
    onnx_runner,
    onnx_step,
)
from walkintent.models.temporal import StatefulModel

__all__ = ["ExportedModel", "load_exported", "wrap_stateful"]


@dataclass
class ExportedModel:
    """A loaded export: call it on a prepared batch to get logits."""

    model: Callable[[Tensor], Any]
    contract: PreprocessingContract
    path: Path
    format: str

    def __call__(self, x: Tensor) -> Tensor:
        with torch.no_grad():
            return self.model(x)

    def __iter__(self) -> Iterator[Any]:
        """``model, contract = load_exported(path)``."""
        yield self.model
        yield self.contract


def load_exported(
    path: Path | str, provider: str = ORT_CPU, threads: int | None = None
) -> ExportedModel:
    """Load ``model.ts`` / ``model.pt2`` / ``model.onnx`` / ``model.int8.onnx`` (any ``.onnx``),
    or the best format in an export folder; the contract comes from the file itself.

    ``provider`` and ``threads`` apply to ONNX files (see :func:`ort_session`).
    ``model, contract = load_exported(p)`` also works (:class:`ExportedModel` unpacks to the
    callable and the contract).
    """
    path = Path(path)
    if path.is_dir():
        for fmt in ("export", "torchscript", "onnx"):
            if (path / FILE_NAMES[fmt]).is_file():
                return load_exported(path / FILE_NAMES[fmt], provider, threads)
        raise WalkIntentError(f"{path}: no exported model ({', '.join(FILE_NAMES.values())})")
    if not path.is_file():
        raise WalkIntentError(f"{path}: no such model file")
    contract = read_contract(path)
    if contract.extra.get("stateful"):
        return _load_stateful(path, contract, provider, threads)
    if path.suffix == ".ts":
        return ExportedModel(load_torchscript(path), contract, path, "torchscript")
    if path.suffix == ".pt2":
        return ExportedModel(load_program(path), contract, path, "export")
    if path.suffix == ".onnx":
        fmt = INT8_FORMAT if contract.extra.get("quantization") else "onnx"
        return ExportedModel(onnx_runner(path, provider, threads), contract, path, fmt)
    raise WalkIntentError(f"{path}: unknown model file type (expected .ts, .pt2 or .onnx)")


def _load_stateful(
    path: Path, contract: PreprocessingContract, provider: str = ORT_CPU, threads: int | None = None
) -> ExportedModel:
    """An approach-4 per-step file (``(window, state) → (logits, state)``), wrapped so that it is
    called like the others (window → logits) and carries its state (``reset()``: a new stream)."""
    if path.suffix == ".ts":
        step, fmt = load_torchscript(path), "torchscript"
    elif path.suffix == ".pt2":
        step, fmt = load_program(path), "export"
    elif path.suffix == ".onnx":
        step = onnx_step(path, provider, threads)
        fmt = INT8_FORMAT if contract.extra.get("quantization") else "onnx"
    else:
        raise WalkIntentError(f"{path}: unknown model file type (expected .ts, .pt2 or .onnx)")
    return ExportedModel(wrap_stateful(step, contract), contract, path, fmt)


def wrap_stateful(step: StepFn, contract: PreprocessingContract) -> StatefulModel:
    """A loaded per-step file as the window → logits callable the online decoder calls, its
    state starting at zeros of the contract's ``state_shape``."""
    shape = contract.extra.get("state_shape")
    if not isinstance(shape, list) or not all(isinstance(v, int) and v > 0 for v in shape):
        raise WalkIntentError(f"a stateful model's contract needs a state_shape, got {shape!r}")
    return StatefulModel(step, torch.zeros(shape))
