"""Export a trained network for the walker's on-board computer, which has no walkintent.

A leaf library: it knows an ``nn.Module`` and a :class:`PreprocessingContract`, never a run
folder or a config (the run-level export, which picks the checkpoint and the calibration data,
is :mod:`walkintent.run.export`). Its rooms:

* :mod:`~walkintent.export.contract` — the contract, inside every model file;
* :mod:`~walkintent.export.formats` — the formats and their file names;
* :mod:`~walkintent.export.runtimes` — TorchScript, ``torch.export``, ONNX Runtime, OpenVINO;
* :mod:`~walkintent.export.staging` — stage → verify → commit, for every format;
* :mod:`~walkintent.export.window` — a one-window network (approaches 1–3);
* :mod:`~walkintent.export.step` — approach 4's per-step ``(window, state)`` module;
* :mod:`~walkintent.export.loaders` — any export file back as a callable;
* :mod:`~walkintent.export.int8` — ``model.int8.onnx``, calibrated on a DataModule, verified.
"""

from walkintent.export.contract import (
    CONTRACT_ENTRY,
    CONTRACT_FILE,
    NORMALISATION,
    PreprocessingContract,
    embed_onnx_contract,
    is_kinematic_contract,
    read_contract,
)
from walkintent.export.formats import (
    ALL_FILE_NAMES,
    DEFAULT_FORMATS,
    FILE_NAMES,
    INT8_FILE,
    INT8_FORMAT,
    check_formats,
)
from walkintent.export.loaders import ExportedModel, load_exported, wrap_stateful
from walkintent.export.runtimes import ORT_CPU, ort_session, silence_torchscript_deprecation
from walkintent.export.step import export_step_model, stateful_contract
from walkintent.export.window import export_model

__all__ = [
    "ALL_FILE_NAMES",
    "CONTRACT_ENTRY",
    "CONTRACT_FILE",
    "DEFAULT_FORMATS",
    "FILE_NAMES",
    "INT8_FILE",
    "INT8_FORMAT",
    "NORMALISATION",
    "ORT_CPU",
    "ExportedModel",
    "PreprocessingContract",
    "check_formats",
    "embed_onnx_contract",
    "export_model",
    "export_step_model",
    "is_kinematic_contract",
    "load_exported",
    "ort_session",
    "read_contract",
    "silence_torchscript_deprecation",
    "stateful_contract",
    "wrap_stateful",
]
