"""Layers import only downward: what a module pulls in when imported alone, in a fresh process."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest


def imported_by(module: str) -> set[str]:
    code = (
        f"import json, sys, {module}\n"
        "print(json.dumps(sorted(m for m in sys.modules if m.startswith('walkintent'))))"
    )
    out = subprocess.run(
        [sys.executable, "-c", code], check=True, capture_output=True, text=True
    ).stdout
    return set(json.loads(out.splitlines()[-1]))


@pytest.mark.parametrize(
    ("module", "forbidden"),
    [
        # reading a run never needs the training pipeline
        ("walkintent.run.folder", ("walkintent.run.fit", "walkintent.focus")),
        ("walkintent.online.decoder", ("walkintent.run.",)),
        # the export library knows a network, a contract and a DataModule: no run, no config
        (
            "walkintent.export",
            ("walkintent.run.", "walkintent.config", "walkintent.tasks", "walkintent.callbacks"),
        ),
        ("walkintent.export.int8", ("walkintent.run.", "walkintent.config", "walkintent.tasks")),
        ("walkintent.replay.run", ("walkintent.run.fit",)),
        ("walkintent.bench.runtimes", ("walkintent.run.fit",)),
        ("walkintent.focus.evaluate", ("walkintent.run.fit",)),
        # the focus callback takes Grad-CAM from a low-level module, not the focus command's
        ("walkintent.callbacks.focus", ("walkintent.focus", "walkintent.run.fit")),
        ("walkintent.config", ("walkintent.run.fit", "walkintent.data")),
    ],
)
def test_module_does_not_import_higher_layers(module: str, forbidden: tuple[str, ...]) -> None:
    loaded = imported_by(module)
    wrong = sorted(m for m in loaded if m.startswith(forbidden))
    assert not wrong, f"{module} imports {wrong}"
