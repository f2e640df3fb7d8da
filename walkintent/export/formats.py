"""The export formats and the file each one is written to: one table for every exporter.

``model.int8.onnx`` (format ``onnx-int8``) is not made from a network alone: it is quantised
from ``model.onnx`` on calibration windows (:mod:`walkintent.export.int8`).
"""

from __future__ import annotations

import importlib.util
from collections.abc import Sequence

from walkintent.errors import ConfigError
from walkintent.vocab import EXPORT_FORMATS, INT8_FORMAT

DEFAULT_FORMATS: tuple[str, ...] = EXPORT_FORMATS
FILE_NAMES: dict[str, str] = {
    "torchscript": "model.ts",
    "export": "model.pt2",
    "onnx": "model.onnx",
}
#: The quantised ONNX export's file (made by :mod:`walkintent.export.int8`, not the exporters).
INT8_FILE = "model.int8.onnx"
#: Every file an export folder may hold, by format (``FILE_NAMES`` plus the int8 one).
ALL_FILE_NAMES: dict[str, str] = {**FILE_NAMES, INT8_FORMAT: INT8_FILE}
#: Upper bound of the dynamic batch dimension in ``model.pt2`` (any smaller batch works).
MAX_BATCH = 4096


def check_formats(formats: Sequence[str]) -> None:
    """Every format is one the exporters make from a network (int8 has its own exporter)."""
    if INT8_FORMAT in formats:
        raise ConfigError(
            f"{INT8_FORMAT} needs calibration windows from the run's data: use "
            "`walkintent export RUN --formats ...,onnx-int8` (walkintent.run.export)"
        )
    unknown = [f for f in formats if f not in FILE_NAMES]
    if unknown or not formats:
        raise ConfigError(
            f"unknown export format(s) {unknown}; choose from {', '.join(FILE_NAMES)}"
        )


def onnx_missing() -> str:
    """Why ``model.onnx`` cannot be written here (empty when it can)."""
    missing = [m for m in ("onnx", "onnxscript") if importlib.util.find_spec(m) is None]
    return f"{' and '.join(missing)} not installed" if missing else ""
