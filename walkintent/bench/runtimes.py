"""The runtimes a latency benchmark compares, each a callable network with its contract.

From ``--model NAME``: the eager network (random weights, ``weights="none"``) and its exports
made here by :func:`walkintent.export.export_model` (so each is checked against eager, and is
what the walker would get).  From a file: that file.  From an export folder: every export in
it.  From a run folder: its best checkpoint (eager) and its exports, TorchScript exported here
when the run has none.  ONNX Runtime is measured only when ``onnxruntime`` is importable;
otherwise a note says why it is missing.
"""

from __future__ import annotations

import importlib.util
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import torch
from torch import Tensor, nn

from walkintent.errors import ConfigError, WalkIntentError
from walkintent.export import FILE_NAMES, PreprocessingContract, export_model, load_exported

__all__ = ["RUNTIME_NAMES", "Runtime", "Runtimes", "runtimes_for_model", "runtimes_for_path"]

#: Export format → the runtime's name in the results.
RUNTIME_NAMES: dict[str, str] = {
    "torchscript": "torchscript",
    "export": "torch.export",
    "onnx": "onnxruntime",
}
_NO_ORT = "onnxruntime not installed: ONNX Runtime not measured"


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


def _add_exports(runtimes: Runtimes, folder: Path) -> None:
    """Every export file in ``folder`` (ONNX only when onnxruntime can run it)."""
    for fmt, file_name in FILE_NAMES.items():
        path = folder / file_name
        if not path.is_file():
            continue
        if fmt == "onnx" and not _has_ort():
            runtimes.notes.append(f"{path}: {_NO_ORT}")
            continue
        exported = load_exported(path)
        runtimes.items.append(Runtime(RUNTIME_NAMES[fmt], exported, exported.contract, str(path)))


def _export_here(
    runtimes: Runtimes,
    net: nn.Module,
    workdir: Path,
    formats: list[str],
    contract: PreprocessingContract | None = None,
    suffix: str = "",
) -> None:
    """Export ``net`` into ``workdir`` (checked against eager) and add each export; an
    approach-4 network is exported as its per-step module (its state carried by the decoder)."""
    from walkintent.models.temporal import is_stateful

    contract = contract or runtimes.contract
    if is_stateful(net):
        from walkintent.export_step import export_step_model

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
        exported = load_exported(info["path"])
        runtimes.items.append(Runtime(name, exported, exported.contract, "in memory"))


def _formats_to_make() -> list[str]:
    return ["torchscript", "onnx"] if _has_ort() else ["torchscript"]


def runtimes_for_model(
    name: str,
    image_size: int,
    input_form: str,
    workdir: Path,
    temporal: str | None = None,
) -> Runtimes:
    """A registered network with random weights: eager, TorchScript (and ONNX Runtime).

    ``temporal`` (``tcn`` or ``gru``) adds approach 4 around the same backbone, in the same run:
    its eager decoder streamed step by step (``eager+tcn``) and its per-step exports
    (``torchscript+tcn`` ...), the head's default size (``temporal_decoder``'s defaults).
    """
    from walkintent.models import get_model

    contract = PreprocessingContract(input_form=input_form, image_size=image_size, model=name)
    net = get_model(name, num_classes=len(contract.classes), weights="none").eval()
    runtimes = Runtimes(name, [Runtime("eager", net, contract, "in memory")])
    if not _has_ort():
        runtimes.notes.append(_NO_ORT)
    _export_here(runtimes, net, workdir, _formats_to_make())
    if temporal is not None:
        decoder = get_model("temporal_decoder", backbone=name, head=temporal,
                            num_classes=len(contract.classes), weights="none").eval()  # fmt: skip
        suffix = f"+{temporal}"
        runtimes.items.append(Runtime("eager" + suffix, decoder, contract, "in memory"))
        folder = workdir / f"temporal-{temporal}"
        _export_here(runtimes, decoder, folder, _formats_to_make(), contract, suffix)
        runtimes.model_name = f"{name} (+ approach 4, {temporal} head)"
    return runtimes


def runtimes_for_path(path: Path, workdir: Path) -> Runtimes:
    """A model file, an export folder or a run folder (see the module docstring)."""
    path = Path(path)
    if path.is_file():
        exported = load_exported(path)
        runtime = Runtime(RUNTIME_NAMES[exported.format], exported, exported.contract, str(path))
        return Runtimes(exported.contract.model or path.name, [runtime])
    if not path.is_dir():
        raise WalkIntentError(f"{path}: no such model file or folder")
    runtimes = Runtimes(path.name)
    from walkintent.run_folder import RunFolder

    if RunFolder.is_run(path):
        module = RunFolder(path).classifier()
        contract = PreprocessingContract.from_dict(dict(module.hparams.get("contract") or {}))
        runtimes.items.append(Runtime("eager", module.net, contract, f"{path} (checkpoint)"))
    _add_exports(runtimes, path)
    if not runtimes.items:
        raise ConfigError(f"{path}: holds no exported model and is not a run folder")
    names = {r.name for r in runtimes.items}
    if runtimes.eager is not None and "torchscript" not in names:
        _export_here(runtimes, runtimes.eager, workdir, ["torchscript"])
    runtimes.model_name = runtimes.contract.model or path.name
    return runtimes
