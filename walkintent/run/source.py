"""One way to open a model: a run folder, an export folder or a model file.

``stream``, ``simulate-trials``, ``bench``, ``focus`` and the kinematic replay all take any of
the three and need the same three things from it: a network to call, the preprocessing
contract it expects and, for a run folder, the run's config (its ``online`` section, its
``temporal`` inputs). :func:`open_model` is the only place that tells the three apart.

A run folder's export is preferred (it is what the walker runs and carries its contract); its
best checkpoint's eager network is used when the run holds no export, or when asked for.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import torch
from torch import Tensor, nn

from walkintent.export import FILE_NAMES, ORT_CPU, PreprocessingContract, load_exported
from walkintent.online.decoder import StreamingDecoder
from walkintent.online.postprocess import PostProcessor
from walkintent.online.rules import DecisionRule
from walkintent.run.folder import RunFolder
from walkintent.run.recipe import load_classifier

__all__ = [
    "OpenedModel",
    "is_run_folder",
    "online_section",
    "open_model",
    "run_network",
    "source_config",
    "streaming_decoder",
]


@dataclass(frozen=True)
class OpenedModel:
    """What a source opens to."""

    #: The eager network of a run's checkpoint, or a loaded export's callable.
    network: Callable[[Tensor], Any]
    contract: PreprocessingContract
    #: The run's validated config; None for an export folder or a model file.
    config: dict[str, Any] | None
    #: True when ``network`` is a run's checkpoint (an ``nn.Module``), not an export.
    eager: bool


def is_run_folder(source: str | Path) -> bool:
    source = Path(source)
    return source.is_dir() and RunFolder.is_run(source)


def source_config(source: str | Path) -> dict[str, Any] | None:
    """The run folder's config (validated); None for a model file or an export folder, which
    carry no config."""
    return RunFolder(source).config() if is_run_folder(source) else None


def online_section(source: str | Path) -> dict[str, Any] | None:
    """The ``online`` section of a run folder's config; None for a model file or an export
    folder."""
    config = source_config(source)
    return None if config is None else dict(config.get("online") or {})


def run_network(run: RunFolder) -> tuple[nn.Module, PreprocessingContract]:
    """The eager network of a run's best checkpoint and the contract saved in it."""
    module = load_classifier(run)
    contract = PreprocessingContract.from_dict(dict(module.hparams.get("contract") or {}))
    return module.net, contract


def open_model(
    source: str | Path,
    *,
    checkpoint: bool = False,
    provider: str = ORT_CPU,
    threads: int | None = None,
) -> OpenedModel:
    """Open a model file, an export folder or a run folder (see the module).

    ``checkpoint``: a run folder's best checkpoint even when it holds an export. ``provider``
    and ``threads`` apply to ONNX files (:func:`walkintent.export.ort_session`).
    """
    path = Path(source)
    config = source_config(path)
    if config is not None:
        has_export = any((path / name).is_file() for name in FILE_NAMES.values())
        if checkpoint or not has_export:
            net, contract = run_network(RunFolder(path))
            return OpenedModel(net, contract, config, eager=True)
    exported = load_exported(path, provider, threads)
    return OpenedModel(exported.model, exported.contract, config, eager=False)


def streaming_decoder(
    source: str | Path,
    rule: DecisionRule | PostProcessor | None = None,
    device: str | torch.device = "cpu",
    *,
    checkpoint: bool = False,
) -> StreamingDecoder:
    """A :class:`StreamingDecoder` on whatever ``source`` opens to (see :func:`open_model`)."""
    opened = open_model(source, checkpoint=checkpoint)
    return StreamingDecoder(opened.network, opened.contract, rule, device)
