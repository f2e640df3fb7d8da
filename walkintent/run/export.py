"""``walkintent export``: a run's best network in the export formats, int8 on the run's data.

The run-level half of exporting: which checkpoint (the run's best), which contract (the one
the checkpoint carries) and which calibration data (the run's DataModule on the dataset it was
trained on). Writing and verifying the files is :mod:`walkintent.export`'s.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import torch

from walkintent.data.datamodule import WalkIntentDataModule
from walkintent.errors import ConfigError
from walkintent.export import (
    DEFAULT_FORMATS,
    FILE_NAMES,
    INT8_FORMAT,
    export_model,
    export_step_model,
)
from walkintent.export.int8 import (
    DEFAULT_CALIBRATION,
    DEFAULT_TOLERANCE_POINTS,
    Int8Refused,
    export_int8,
    update_int8_record,
)
from walkintent.image_size import DEFAULT_IMAGE_SIZE
from walkintent.models.stateful import is_stateful
from walkintent.run.folder import RunFolder
from walkintent.run.recipe import build_datamodule, load_classifier

__all__ = ["calibration_datamodule", "export_run", "export_run_formats"]


def export_run(run_dir: str | Path, *, formats: Sequence[str] = DEFAULT_FORMATS) -> dict[str, Any]:
    """Export a finished run's best network (what the ExportCallback does at the end of fit)."""
    run = RunFolder(run_dir)
    module = load_classifier(run)
    contract = dict(module.hparams.get("contract") or {})
    if is_stateful(module.net):  # approach 4: the per-step module
        return export_step_model(module.net, run.path, contract, formats=tuple(formats))
    size = int(contract.get("image_size", DEFAULT_IMAGE_SIZE))
    example = torch.rand(2, 3, size, size, generator=torch.Generator().manual_seed(0))
    return export_model(module.net, example, run.path, contract, formats=tuple(formats))


def calibration_datamodule(run: RunFolder, data_dir: str | Path | None) -> WalkIntentDataModule:
    """The run's DataModule on its dataset (or ``data_dir``): int8 calibration and check data."""
    return build_datamodule(run.experiment(), run.dataset(data_dir))


def export_run_formats(
    run_dir: Path | str,
    formats: Sequence[str],
    *,
    calibration: int | None = None,
    tolerance_points: float | None = None,
    data_dir: Path | str | None = None,
) -> dict[str, dict[str, Any]]:
    """``walkintent export``: the fp32 formats (:func:`export_run`), then ``onnx-int8`` when
    asked (``model.onnx`` exported too when the run has none).

    ``calibration`` and ``tolerance_points`` default to the run config's ``export`` section.
    A refused int8 file is ``{"refused": message}`` in the answer (the fp32 ones stand).
    """
    unknown = [f for f in formats if f not in (*FILE_NAMES, INT8_FORMAT)]
    if unknown or not formats:
        choices = ", ".join([*FILE_NAMES, INT8_FORMAT])
        raise ConfigError(f"unknown export format(s) {unknown}; choose from {choices}")
    run = RunFolder(run_dir)
    fp32 = [f for f in dict.fromkeys(formats) if f != INT8_FORMAT]
    int8 = INT8_FORMAT in formats
    if int8 and "onnx" not in fp32 and not (run.path / FILE_NAMES["onnx"]).is_file():
        fp32.append("onnx")
    results: dict[str, dict[str, Any]] = dict(export_run(run.path, formats=fp32)) if fp32 else {}
    if not int8:
        return results
    if "skipped" in results.get("onnx", {}):
        results[INT8_FORMAT] = {"skipped": f"no model.onnx ({results['onnx']['skipped']})"}
        update_int8_record(run.path, results[INT8_FORMAT])
        return results
    section = dict(run.config().get("export") or {})
    if calibration is None:
        calibration = int(section.get("int8_calibration") or DEFAULT_CALIBRATION)
    if tolerance_points is None:
        tolerance_points = float(section.get("int8_tolerance", DEFAULT_TOLERANCE_POINTS))
    try:
        results[INT8_FORMAT] = export_int8(
            run.path,
            calibration_datamodule(run, data_dir),
            calibration=calibration,
            tolerance_points=tolerance_points,
        )
    except Int8Refused as exc:
        results[INT8_FORMAT] = {"refused": str(exc), **exc.check.to_dict()}
    return results
