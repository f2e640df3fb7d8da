"""Export approach 4 as a **per-step** model: ``(window, state) → (logits, state)``.

A temporal decoder streams: each new 15 Hz window is encoded once and the head's state moves
on by one step. What the walker runs is therefore :class:`~walkintent.models.temporal.TemporalStep`,
written in the same files as the other approaches' exports (``model.ts``, ``model.pt2``,
``model.onnx`` with inputs ``window`` and ``state`` and outputs ``logits`` and ``state_out``),
batch 1, the contract inside every file (the archives' extra file, the ONNX metadata) and in
``contract.json``; ``model.int8.onnx`` is quantised from ``model.onnx`` by
:mod:`walkintent.export.int8`, its state still an input and an output. The contract adds
``stateful: true`` and ``state_shape``: a client starts a
stream with a zero tensor of that shape and feeds every returned state back in::

    files = {"walkintent.json": ""}
    step = torch.jit.load("model.ts", _extra_files=files)
    contract = json.loads(files["walkintent.json"])
    state = torch.zeros(contract["state_shape"])
    logits, state = step(window, state)      # once per new frame

**Verification.** Before a file is kept, it is run step by step over a random clip of
``verify_steps`` windows from the zero state, and its logits are compared with the eager
*clip* forward (:meth:`TemporalDecoder.forward`) at every window: the per-step file must compute
what training computed, within ``atol``. As for the window export, every file is staged,
verified and committed by :mod:`walkintent.export.staging`.
"""

from __future__ import annotations

import copy
import importlib.util
import warnings
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import torch
from torch import Tensor

from walkintent.errors import WalkIntentError
from walkintent.export.contract import CONTRACT_ENTRY, PreprocessingContract, embed_onnx_contract
from walkintent.export.formats import check_formats
from walkintent.export.runtimes import (
    StepFn,
    load_program,
    load_torchscript,
    onnx_step,
    silence_torchscript_deprecation,
)
from walkintent.export.staging import export_formats
from walkintent.export.window import output_scale
from walkintent.models.stateful import is_kinematic
from walkintent.models.temporal import TemporalDecoder, TemporalStep

__all__ = ["export_step_model", "stateful_contract"]


def stateful_contract(
    decoder: TemporalDecoder | torch.nn.Module, contract: Mapping[str, Any] | PreprocessingContract
) -> PreprocessingContract:
    """``contract`` plus what a per-step client needs: ``stateful``, ``state_shape``, the
    head and its receptive field."""
    data = PreprocessingContract.from_dict(contract).to_dict()
    if is_kinematic(decoder):
        data.update(num_features=decoder.num_features)
    data.update(
        stateful=True,
        state_shape=list(decoder.head.state_shape(1)),
        inputs=["window", "state"],
        outputs=["logits", "state_out"],
        temporal_head=type(decoder.head).__name__,
        receptive_field=decoder.receptive_field,
    )
    return PreprocessingContract.from_dict(data)


def _steps(step: StepFn, clip: Tensor, state: Tensor) -> Tensor:
    """Run ``step`` over ``clip [1, L, 3, S, S]`` from ``state``: logits ``[L, C]``."""
    out = []
    with torch.no_grad():
        for t in range(clip.shape[1]):
            logits, state = step(clip[:, t], state)
            out.append(torch.as_tensor(logits).float().reshape(1, -1))
    return torch.cat(out)


def _diff(got: Tensor, want: Tensor) -> float:
    if got.shape != want.shape:
        raise WalkIntentError(
            f"per-step export returns {tuple(got.shape)}, eager {tuple(want.shape)}"
        )
    value = (got - want.float()).abs().max().item()
    return value if value == value else float("inf")  # NaN → inf


def _stage(
    fmt: str, step: TemporalStep, window: Tensor, state: Tensor, tmp: Path, extra: str
) -> str:
    """Write one format to ``tmp``; returns how (for the record)."""
    if fmt == "torchscript":
        with silence_torchscript_deprecation(), torch.no_grad(), warnings.catch_warnings():
            # nn.GRU's shape check warns while tracing; the step is checked below anyway
            warnings.simplefilter("ignore", torch.jit.TracerWarning)
            module = torch.jit.trace(step, (window, state), check_trace=False)
            torch.jit.save(module, str(tmp), _extra_files={CONTRACT_ENTRY: extra})
        return "trace"
    if fmt == "export":
        program = torch.export.export(step, (window, state))
        torch.export.save(program, str(tmp), extra_files={CONTRACT_ENTRY: extra})
        return "torch.export (static batch 1)"
    torch.onnx.export(
        step,
        (window, state),
        str(tmp),
        dynamo=True,
        input_names=["window", "state"],
        output_names=["logits", "state_out"],
        external_data=False,
        verbose=False,  # no [torch.onnx] progress lines
    )
    embed_onnx_contract(tmp, extra)
    return "dynamo (static batch 1)"


def _reload(fmt: str, tmp: Path) -> StepFn | None:
    if fmt == "torchscript":
        return load_torchscript(tmp)
    if fmt == "export":
        return load_program(tmp)
    if importlib.util.find_spec("onnxruntime") is None:
        return None
    return onnx_step(tmp)


def export_step_model(
    decoder: TemporalDecoder | torch.nn.Module,
    out_dir: Path | str,
    contract: Mapping[str, Any] | PreprocessingContract,
    formats: Sequence[str] = ("torchscript", "export", "onnx"),
    atol: float = 1e-4,
    verify_steps: int = 12,
) -> dict[str, dict[str, Any]]:
    """Export ``decoder``'s step (a CPU eval copy) in ``formats`` to ``out_dir``; each file is
    verified against the eager clip forward before any is kept (see the module), within
    ``atol`` times the output scale (:func:`~walkintent.export.window.output_scale`)."""
    check_formats(formats)
    spec = stateful_contract(decoder, contract)
    size, channels = spec.image_size, spec.in_channels
    decoder = copy.deepcopy(decoder).cpu().eval()
    step = TemporalStep(decoder).eval()
    generator = torch.Generator().manual_seed(0)
    if is_kinematic(decoder):  # features per tick, some missing (NaN)
        clip = decoder.example_clip(verify_steps, generator)
        input_shape = [1, decoder.num_features]
    else:
        clip = torch.rand((1, verify_steps, channels, size, size), generator=generator)
        input_shape = [1, channels, size, size]
    with torch.no_grad():
        want = decoder(clip)[0]
    state0 = decoder.initial_state(1)
    tolerance = atol * output_scale([want])
    extra = spec.to_json()

    def stage(fmt: str, tmp: Path) -> dict[str, Any]:
        method = _stage(fmt, step, clip[:, 0], state0, tmp, extra)
        loaded = _reload(fmt, tmp)
        info: dict[str, Any] = {"method": method, "per_step": True, "batch_sizes": [1]}
        if loaded is None:
            info.update(
                max_abs_diff=None,
                verified=False,
                reason="onnxruntime not installed: written but not verified",
            )
            return info
        diff = _diff(_steps(loaded, clip, state0), want)
        if not diff <= tolerance:
            raise WalkIntentError(
                f"{fmt} per-step export differs from the eager clip forward by {diff:.3g} "
                f"(> atol {atol:g} x the output scale = {tolerance:.3g}); nothing was written "
                f"to {Path(out_dir)}"
            )
        info.update(max_abs_diff=diff, verified=True, verified_steps=verify_steps)
        return info

    record = {
        "contract": spec.to_dict(),
        "input_shape": input_shape,
        "state_shape": spec.extra["state_shape"],
        "atol": atol,
        "tolerance": tolerance,
    }
    return export_formats(out_dir, formats, stage, record)
