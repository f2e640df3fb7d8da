"""Export a one-window network for the walker's on-board computer, which has no walkintent.

:func:`export_model` writes, into one folder:

* ``model.ts`` — TorchScript (``torch.jit.trace`` of the eval-mode network, ``torch.jit.script``
  as the fall-back), loadable with ``torch.jit.load`` alone;
* ``model.pt2`` — ``torch.export`` with a dynamic batch dimension, loadable with
  ``torch.export.load(path).module()``;
* ``model.onnx`` — only when ``onnx`` and ``onnxscript`` are importable (dynamo exporter,
  ``dynamic_shapes``), verified with ``onnxruntime`` when that is importable too;
* ``contract.json`` — the :class:`~walkintent.export.contract.PreprocessingContract` plus each
  format's verification (for humans: every loader reads the contract from the model file).

Each file is reloaded and compared with the eager network on the example batch and on a random
batch of another batch size, and kept only when all requested formats agree within ``atol``
times the output scale (:func:`output_scale`)
(:mod:`walkintent.export.staging`). On the walker::

    import json, torch
    files = {"walkintent.json": ""}
    model = torch.jit.load("model.ts", _extra_files=files)
    contract = json.loads(files["walkintent.json"])
    logits = model(batch)          # batch: float32 [B, 3, S, S], prepared as the contract says

    import onnxruntime as ort      # the same from an ONNX file
    session = ort.InferenceSession("model.int8.onnx")
    contract = json.loads(session.get_modelmeta().custom_metadata_map["walkintent.json"])

Why ``trace`` first: it works for any network built from standard layers (no TorchScript typing
rules to follow, no ``__jit_unused_properties__`` bookkeeping) and gives the same graph that
``torch.export`` sees.  Its known weakness — Python control flow and shapes frozen at the
example's values — is caught by the second batch of another size; in that case (or when tracing
raises) the exporter tries ``torch.jit.script``, which keeps control flow, and records which
method it used.
"""

from __future__ import annotations

import copy
import importlib.util
import math
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

import torch
from torch import Tensor, nn

from walkintent.errors import ConfigError, WalkIntentError
from walkintent.export.contract import CONTRACT_ENTRY, PreprocessingContract, embed_onnx_contract
from walkintent.export.formats import DEFAULT_FORMATS, MAX_BATCH, check_formats
from walkintent.export.runtimes import (
    load_program,
    load_torchscript,
    ort_session,
    silence_torchscript_deprecation,
)
from walkintent.export.staging import export_formats

__all__ = ["export_model", "output_scale"]


def output_scale(outputs: Sequence[Tensor]) -> float:
    """What ``atol`` is relative to: the largest absolute output, at least 1. Float32 rounding
    grows with the values, and a runtime's fused kernels reorder the sums (ONNX Runtime), so a
    network with logits of 10 differs by about ten times what one with logits of 1 does."""
    peak = max(float(t.detach().float().abs().max()) for t in outputs)
    return max(1.0, peak) if math.isfinite(peak) else 1.0


def _max_abs_diff(got: Any, want: Tensor) -> float:
    if isinstance(got, list | tuple) and len(got) == 1:
        got = got[0]
    if not isinstance(got, Tensor) or got.shape != want.shape:
        shape = tuple(got.shape) if isinstance(got, Tensor) else type(got).__name__
        raise WalkIntentError(f"exported model returns {shape}, the eager one {tuple(want.shape)}")
    diff = (got.detach().float() - want.float()).abs().max().item()
    return diff if math.isfinite(diff) else math.inf


def _torchscript(net: nn.Module, example: Tensor, method: str, path: Path, extra: str) -> None:
    with silence_torchscript_deprecation(), torch.no_grad():
        if method == "trace":
            # check_trace re-runs the network; our own check below covers more (a 2nd batch size)
            module = torch.jit.trace(net, example, check_trace=False)
        else:
            module = torch.jit.script(net)
        torch.jit.save(module, str(path), _extra_files={CONTRACT_ENTRY: extra})


def _export_program(net: nn.Module, example: Tensor) -> tuple[torch.export.ExportedProgram, str]:
    """``torch.export`` with a dynamic batch; static shapes (and the reason) when that fails."""
    batch = torch.export.Dim("batch", min=1, max=MAX_BATCH)
    try:
        return torch.export.export(net, (example,), dynamic_shapes=({0: batch},)), ""
    except Exception as exc:  # noqa: BLE001  (any tracing failure: retry static, record why)
        reason = f"{type(exc).__name__}: {str(exc).strip().splitlines()[0] if str(exc) else ''}"
        return torch.export.export(net, (example,)), reason


def _run(model: Callable[[Tensor], Any], x: Tensor) -> Any:
    with torch.no_grad():
        return model(x)


def export_model(
    net: nn.Module,
    example: Tensor,
    out_dir: Path | str,
    contract: Mapping[str, Any] | PreprocessingContract,
    formats: Sequence[str] = DEFAULT_FORMATS,
    atol: float = 1e-4,
) -> dict[str, dict[str, Any]]:
    """Export ``net`` (a copy of it, in eval mode, on the CPU) in ``formats`` to ``out_dir``.

    ``example`` is a float batch ``[B, C, S, S]`` as the contract prepares it (a batch of 1 is
    repeated to 2: ``torch.export`` specialises a dynamic dimension seen at size 1).

    Returns ``{format: {"path", "max_abs_diff", ...}}``; a format that cannot be produced here
    (ONNX without ``onnx``) gets ``{"skipped": reason}`` instead.  Raises
    :class:`~walkintent.errors.WalkIntentError` — with nothing written — when a reloaded export
    differs from the eager network by more than ``atol`` times the output scale
    (:func:`output_scale`: the largest absolute eager output, at least 1).
    """
    check_formats(formats)
    spec = PreprocessingContract.from_dict(contract)
    if example.ndim != 4 or example.shape[1] != spec.in_channels:
        raise ConfigError(
            f"example must be [B, {spec.in_channels}, S, S] (contract in_channels), "
            f"got {list(example.shape)}"
        )
    if tuple(example.shape[-2:]) != (spec.image_size, spec.image_size):
        raise ConfigError(
            f"example is {example.shape[-2]}x{example.shape[-1]} but the contract's image_size "
            f"is {spec.image_size}"
        )
    net = copy.deepcopy(net).cpu().eval()
    example = example.detach().cpu()
    if example.shape[0] == 1:
        example = example.repeat(2, 1, 1, 1)
    generator = torch.Generator().manual_seed(0)
    second = torch.rand(
        (example.shape[0] + 1, *example.shape[1:]), generator=generator, dtype=example.dtype
    )
    want = (_run(net, example), _run(net, second))
    tolerance = atol * output_scale(want)
    extra = spec.to_json()

    def check(_fmt: str, model: Callable[[Tensor], Any], inputs: Sequence[Tensor]) -> float:
        return max(_max_abs_diff(_run(model, x), want[k]) for k, x in enumerate(inputs))

    def stage(fmt: str, tmp: Path) -> dict[str, Any]:
        if fmt == "torchscript":
            info = _stage_torchscript(net, example, second, tmp, extra, check, tolerance)
        elif fmt == "export":
            info = _stage_program(net, example, second, tmp, extra, check)
        else:
            info = _stage_onnx(net, example, second, tmp, extra, check)
        diff = info["max_abs_diff"]
        if diff is not None and not diff <= tolerance:
            raise WalkIntentError(
                f"{fmt} export differs from the eager model by {diff:.3g} (> atol {atol:g} x "
                f"the output scale = {tolerance:.3g}); nothing was written to {Path(out_dir)}"
            )
        return info

    record = {
        "contract": spec.to_dict(),
        "input_shape": ["batch", *example.shape[1:]],
        "atol": atol,
        "tolerance": tolerance,
    }
    return export_formats(out_dir, formats, stage, record)


Check = Callable[[str, Callable[[Tensor], Any], Sequence[Tensor]], float]


def _stage_torchscript(
    net: nn.Module,
    example: Tensor,
    second: Tensor,
    tmp: Path,
    extra: str,
    check: Check,
    atol: float,
) -> dict[str, Any]:
    """Trace; if tracing raises or fails the check (e.g. a frozen shape), script instead."""
    failures: list[str] = []
    info: dict[str, Any] | None = None
    for method in ("trace", "script"):
        try:
            _torchscript(net, example, method, tmp, extra)
        except Exception as exc:  # noqa: BLE001
            failures.append(f"{method}: {type(exc).__name__}: {str(exc).splitlines()[0][:200]}")
            continue
        info = {
            "method": method,
            "max_abs_diff": check("torchscript", load_torchscript(tmp), (example, second)),
            "batch_sizes": [example.shape[0], second.shape[0]],
        }
        if failures:
            info["fallback_reason"] = "; ".join(failures)
        if info["max_abs_diff"] <= atol:
            return info
        failures.append(f"{method}: max abs diff {info['max_abs_diff']:.3g}")
    if info is None:
        raise WalkIntentError("TorchScript export failed: " + "; ".join(failures))
    return info  # neither matched: the caller reports the difference and removes the file


def _stage_program(
    net: nn.Module, example: Tensor, second: Tensor, tmp: Path, extra: str, check: Check
) -> dict[str, Any]:
    program, static_reason = _export_program(net, example)
    torch.export.save(program, str(tmp), extra_files={CONTRACT_ENTRY: extra})
    model = load_program(tmp)
    if static_reason:
        return _static_batch_check(net, model, example, second, static_reason)
    return {
        "max_abs_diff": check("export", model, (example, second)),
        "dynamic_batch": True,
        "batch_sizes": [example.shape[0], second.shape[0]],
    }


def _static_batch_check(
    net: nn.Module, model: Callable[[Tensor], Any], example: Tensor, second: Tensor, reason: str
) -> dict[str, Any]:
    """A file whose batch size was specialised accepts only the example's: check it on the
    example and on a second random batch of the same size."""
    same = second[: example.shape[0]]
    if same.shape[0] < example.shape[0]:
        same = torch.rand_like(example)
    diff = max(
        _max_abs_diff(_run(model, example), _run(net, example)),
        _max_abs_diff(_run(model, same), _run(net, same)),
    )
    return {
        "max_abs_diff": diff,
        "dynamic_batch": False,
        "static_reason": reason,
        "batch_sizes": [example.shape[0]],
    }


def _stage_onnx(
    net: nn.Module, example: Tensor, second: Tensor, tmp: Path, extra: str, check: Check
) -> dict[str, Any]:
    """Dynamo ONNX exporter (``dynamic_shapes``, not ``dynamic_axes``); needs the ``onnx`` extra.

    The exporter may specialise the batch dimension silently (batch-dependent control flow);
    the graph's declared input shape says so, and such a file is checked at its own batch size.
    The contract goes into the file's metadata before it is verified.
    """
    batch = torch.export.Dim("batch", min=1, max=MAX_BATCH)
    torch.onnx.export(
        net,
        (example,),
        str(tmp),
        dynamo=True,
        dynamic_shapes=({0: batch},),
        input_names=["input"],
        output_names=["logits"],
        external_data=False,
        verbose=False,  # no [torch.onnx] progress lines
    )
    embed_onnx_contract(tmp, extra)
    if importlib.util.find_spec("onnxruntime") is None:
        return {
            "max_abs_diff": None,
            "verified": False,
            "reason": "onnxruntime not installed: written but not verified",
        }
    session = ort_session(tmp)

    def run(x: Tensor) -> Tensor:
        return torch.from_numpy(session.run(None, {"input": x.numpy()})[0])

    declared_batch = session.get_inputs()[0].shape[0]
    if isinstance(declared_batch, int):
        reason = f"the exporter fixed the batch size at {declared_batch}"
        return {**_static_batch_check(net, run, example, second, reason), "verified": True}
    info = {"max_abs_diff": check("onnx", run, (example, second)), "verified": True}
    return {**info, "dynamic_batch": True, "batch_sizes": [example.shape[0], second.shape[0]]}
