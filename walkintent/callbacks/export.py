"""Export the best checkpoint's network when training ends (see :mod:`walkintent.export`).

Attach :class:`ExportCallback` next to a ``ModelCheckpoint``; in ``on_fit_end`` it reloads the
best checkpoint's weights into a copy of ``pl_module.net`` and writes ``model.ts``,
``model.pt2`` (and ``model.onnx`` when possible) with their preprocessing contract. An
approach-4 network is exported as its per-step module (:mod:`walkintent.export.step`).
With ``onnx-int8`` among the formats, ``model.onnx`` is then quantised on the training
windows of ``trainer.datamodule`` (without augmentation) and verified on its test split
(:func:`walkintent.export.int8.export_int8`); a refusal is a warning, never a lost run.

**Where the contract comes from.**  Sources are merged; a later one overrides an earlier one
key by key:

1. the defaults of :class:`~walkintent.export.PreprocessingContract` (the datamodule's);
2. ``trainer.datamodule.hparams`` — the fields of the contract that it names (``input_form``,
   ``crop``, ``image_size``, ``window``, ``target_fps`` → ``fps``, ...);
3. ``pl_module.hparams`` — its contract fields by name (``model_name`` → ``model`` too), or,
   if it has one, its mapping under ``"contract"`` / ``"preprocessing_contract"``;
4. ``pl_module.preprocessing_contract()`` (a mapping, a contract or None), when defined;
5. the ``contract=`` given to the callback.

**Example input.**  ``[2, in_channels, S, S]`` uniform in [0, 1] when some source gave
``image_size`` ``S``; otherwise ``pl_module.example_input_array`` (whose size then becomes the
contract's ``image_size``); otherwise the default
:data:`~walkintent.image_size.DEFAULT_IMAGE_SIZE`.

**Distributed runs.**  The output folder is resolved in ``setup()`` on every rank
(``trainer.log_dir`` broadcasts, so reading it on rank 0 only deadlocks: Lightning issue
#17468); only rank 0 writes, then every rank meets at ``trainer.strategy.barrier()``.
"""

from __future__ import annotations

import copy
import pickle
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import lightning.pytorch as L
import torch
from lightning.pytorch.utilities import rank_zero_info, rank_zero_warn
from torch import Tensor, nn

from walkintent.errors import ConfigError, WalkIntentError
from walkintent.export import (
    DEFAULT_FORMATS,
    INT8_FORMAT,
    PreprocessingContract,
    export_model,
    export_step_model,
)
from walkintent.export.int8 import Int8Refused, export_int8, int8_summary
from walkintent.models.stateful import is_stateful

try:
    from typing_extensions import override
except ImportError:  # pragma: no cover - typing_extensions ships with Lightning

    def override(func):  # type: ignore[no-redef]
        return func


class Int8RefusedWarning(UserWarning):
    """The int8 file of a fit's export was refused (its accuracy fell beyond the tolerance)."""


__all__ = ["ExportCallback", "load_net_state_dict"]

_CONTRACT_FIELDS = {
    "input_form",
    "crop",
    "crop_roi",
    "image_size",
    "normalisation",
    "window",
    "fps",
    "classes",
    "model",
    "in_channels",
}
_ALIASES = {"target_fps": "fps", "model_name": "model", "roi": "crop_roi"}


def _fields_of(hparams: Mapping[str, Any] | None) -> dict[str, Any]:
    """The contract fields a hyper-parameter mapping names (aliases translated)."""
    if not hparams:
        return {}
    for key in ("contract", "preprocessing_contract"):
        nested = hparams.get(key)
        if isinstance(nested, Mapping):
            return dict(nested)
    out = {k: v for k, v in hparams.items() if k in _CONTRACT_FIELDS and v is not None}
    for alias, name in _ALIASES.items():
        if name not in out and hparams.get(alias) is not None:
            out[name] = hparams[alias]
    return out


def load_net_state_dict(checkpoint_path: Path | str, prefix: str = "net.") -> dict[str, Tensor]:
    """The inner network's weights from a Lightning checkpoint (``prefix`` stripped).

    Loaded with ``weights_only=True``: a checkpoint is a pickle, and this never runs its code.
    """
    path = Path(checkpoint_path)
    try:
        checkpoint = torch.load(path, map_location="cpu", weights_only=True)
    except (pickle.UnpicklingError, RuntimeError) as exc:
        first = str(exc).strip().splitlines()[0] if str(exc) else type(exc).__name__
        raise WalkIntentError(
            f"{path}: cannot be loaded with weights_only=True ({first}); keep hyper-parameters "
            "to plain types (str, int, float, list, dict)"
        ) from None
    state = checkpoint.get("state_dict", checkpoint)
    net_state = {k[len(prefix) :]: v for k, v in state.items() if k.startswith(prefix)}
    if not net_state:
        raise WalkIntentError(f"{path}: the checkpoint holds no '{prefix}*' weights")
    return net_state


class ExportCallback(L.Callback):
    """Export the best checkpoint's ``pl_module.net`` at the end of ``fit``.

    ``out_dir`` None means ``<trainer.log_dir>/export`` (the logger's version folder, or
    ``default_root_dir`` without a logger).  After the fit, :attr:`results` holds
    :func:`~walkintent.export.export_model`'s answer on rank 0 (None elsewhere).
    """

    def __init__(
        self,
        out_dir: Path | str | None = None,
        formats: Sequence[str] = DEFAULT_FORMATS,
        contract: Mapping[str, Any] | None = None,
        atol: float = 1e-4,
        int8_calibration: int = 256,
        int8_tolerance: float = 0.5,
    ) -> None:
        super().__init__()
        self.out_dir = None if out_dir is None else Path(out_dir)
        self.formats = tuple(formats)
        self.int8_calibration = int8_calibration
        self.int8_tolerance = int8_tolerance
        self.contract = dict(contract or {})
        self.atol = atol
        self.dirpath: Path | None = None
        self.results: dict[str, dict[str, Any]] | None = None
        self.source: str | None = None  # the checkpoint exported, or "current weights"

    @override
    def setup(self, trainer: L.Trainer, pl_module: L.LightningModule, stage: str) -> None:
        # every rank: trainer.log_dir broadcasts (Lightning #17468)
        if self.out_dir is not None:
            self.dirpath = self.out_dir
        else:
            self.dirpath = Path(trainer.log_dir or trainer.default_root_dir) / "export"

    def resolve_contract(
        self, trainer: L.Trainer, pl_module: L.LightningModule
    ) -> tuple[PreprocessingContract, Tensor]:
        """The merged contract (see the module docstring) and the example batch."""
        merged: dict[str, Any] = {}
        datamodule = getattr(trainer, "datamodule", None)
        merged.update(_fields_of(getattr(datamodule, "hparams", None)))
        merged.update(_fields_of(getattr(pl_module, "hparams", None)))
        method = getattr(pl_module, "preprocessing_contract", None)
        if callable(method):
            given = method()  # may return None: nothing to add
            if isinstance(given, PreprocessingContract):
                given = given.to_dict()
            merged.update(given or {})
        merged.update(self.contract)

        example_array = getattr(pl_module, "example_input_array", None)
        if "image_size" in merged:
            size = int(merged["image_size"])
            channels = int(merged.get("in_channels", 3))
            example = torch.rand(
                2, channels, size, size, generator=torch.Generator().manual_seed(0)
            )
        elif isinstance(example_array, Tensor) and example_array.ndim == 4:
            example = example_array.detach().float().cpu()
            merged["image_size"] = int(example.shape[-1])
            merged.setdefault("in_channels", int(example.shape[1]))
        else:
            size = PreprocessingContract().image_size
            example = torch.rand(2, int(merged.get("in_channels", 3)), size, size)
        if not merged.get("model"):
            merged["model"] = type(pl_module.net).__name__
        return PreprocessingContract.from_dict(merged), example

    @override
    def on_fit_end(self, trainer: L.Trainer, pl_module: L.LightningModule) -> None:
        try:
            if trainer.is_global_zero:
                self._export(trainer, pl_module)
        finally:  # a failed export on rank 0 must not leave the other ranks waiting forever
            trainer.strategy.barrier("ExportCallback.on_fit_end")

    def _export(self, trainer: L.Trainer, pl_module: L.LightningModule) -> None:
        inner = getattr(pl_module, "net", None)
        if not isinstance(inner, nn.Module):
            raise ConfigError(
                f"ExportCallback needs the LightningModule's network as `net` (an nn.Module); "
                f"{type(pl_module).__name__} has none"
            )
        net = copy.deepcopy(inner).cpu()
        best = getattr(trainer.checkpoint_callback, "best_model_path", "") or ""
        if best:
            net.load_state_dict(load_net_state_dict(best), strict=True)
            self.source = best
        else:
            self.source = "current weights"
        contract, example = self.resolve_contract(trainer, pl_module)
        assert self.dirpath is not None, "setup() resolves the output folder"
        int8 = INT8_FORMAT in self.formats
        formats = [f for f in self.formats if f != INT8_FORMAT]
        if int8 and "onnx" not in formats:
            formats.append("onnx")  # what int8 is quantised from
        if is_stateful(net):  # approach 4: the per-step module, state in and out
            self.results = export_step_model(
                net, self.dirpath, contract, formats=formats, atol=self.atol
            )
        else:
            self.results = export_model(
                net, example, self.dirpath, contract, formats=formats, atol=self.atol
            )
        if int8:
            self.results[INT8_FORMAT] = self._export_int8(getattr(trainer, "datamodule", None))
        for fmt, info in self.results.items():
            if "skipped" in info:
                message = f"export {fmt}: skipped ({info['skipped']})"
            elif fmt == INT8_FORMAT:
                message = f"export {fmt}: {info['path']} ({int8_summary(info)})"
            else:
                message = f"export {fmt}: {info['path']} (max abs diff {info['max_abs_diff']:.3g})"
            rank_zero_info(message)
        rank_zero_info(f"exported from {self.source}")

    def _export_int8(self, datamodule: L.LightningDataModule | None) -> dict[str, Any]:
        """``model.int8.onnx``, calibrated on the fit's own DataModule."""
        assert self.dirpath is not None
        if "skipped" in (self.results or {}).get("onnx", {}):
            return {"skipped": f"no model.onnx to quantise ({self.results['onnx']['skipped']})"}
        if not callable(getattr(datamodule, "unaugmented", None)):
            return {"skipped": "int8 calibration needs the fit's walkintent DataModule"}
        try:
            record = export_int8(
                self.dirpath,
                datamodule,  # type: ignore[arg-type]
                calibration=self.int8_calibration,
                tolerance_points=self.int8_tolerance,
            )
        except Int8Refused as exc:
            rank_zero_warn(str(exc), category=Int8RefusedWarning)  # a warning: line, even --quiet
            return {"skipped": str(exc)}
        return record
