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


def _architecture():  # type: ignore[no-untyped-def]
    """tools/architecture.py, loaded from the checkout (it is not part of the package)."""
    import importlib.util
    from pathlib import Path

    path = Path(__file__).resolve().parents[1] / "tools" / "architecture.py"
    spec = importlib.util.spec_from_file_location("architecture", path)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules["architecture"] = module
    spec.loader.exec_module(module)
    return module


#: The arrows allowed to climb, each documented in docs/architecture.md ("The allowed exceptions").
ALLOWED_CLIMBS = {("walkintent.data.cache", "walkintent.masks.registry")}


def test_no_import_circle_between_files() -> None:
    """Counting in-function imports too: a circle closed by a lazy import is still a circle."""
    arch = _architecture()
    assert arch.circles(arch.build_graph().edges) == []


def test_only_the_documented_arrows_climb() -> None:
    arch = _architecture()
    graph = arch.build_graph()
    assert all(arch.layer_of(m) < len(arch.LAYERS) for m in graph.files), "a file has no layer"
    assert set(arch.climbing(graph.edges)) <= ALLOWED_CLIMBS


def test_the_export_library_knows_no_run_and_no_config() -> None:
    """The static twin of the import check above: in-function imports count too."""
    arch = _architecture()
    graph = arch.build_graph()
    above = ("walkintent.run", "walkintent.config", "walkintent.tasks", "walkintent.callbacks",
             "walkintent.online")  # fmt: skip
    for module, targets in graph.edges.items():
        if module.startswith("walkintent.export"):
            assert not [t for t in targets if t.startswith(above)], module


def test_the_architecture_tool_finds_a_circle_and_a_climb() -> None:
    """The checks above could pass by finding nothing: the tool must see a planted circle."""
    arch = _architecture()
    edges = {
        "walkintent.models.a": {"walkintent.run.b"},
        "walkintent.run.b": {"walkintent.models.a"},
    }
    assert arch.circles(edges) == [["walkintent.models.a", "walkintent.run.b"]]
    assert arch.climbing(edges) == [("walkintent.models.a", "walkintent.run.b")]
