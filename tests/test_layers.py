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
        ("walkintent.run_folder", ("walkintent.training", "walkintent.focus")),
        ("walkintent.online.decoder", ("walkintent.training",)),
        ("walkintent.replay.run", ("walkintent.training",)),
        ("walkintent.bench.runtimes", ("walkintent.training",)),
        ("walkintent.focus.evaluate", ("walkintent.training",)),
        # the focus callback takes Grad-CAM from a low-level module, not the focus command's
        ("walkintent.callbacks.focus", ("walkintent.focus", "walkintent.training")),
        ("walkintent.config", ("walkintent.training", "walkintent.data")),
    ],
)
def test_module_does_not_import_higher_layers(module: str, forbidden: tuple[str, ...]) -> None:
    loaded = imported_by(module)
    wrong = sorted(m for m in loaded if m.startswith(forbidden))
    assert not wrong, f"{module} imports {wrong}"
