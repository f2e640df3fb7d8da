"""Count the figures of the code's shape that docs/architecture.md promises, from the source alone.

Reads every ``.py`` file under ``walkintent/`` (and ``cli/``, installed as ``walkintent_cli``)
with :mod:`ast` and reports:

- the file-level import graph, top-level *and* in-function imports, and its circles (strongly
  connected components of more than one file);
- the arrows that climb: an import from a lower layer into a higher one (layers below);
- the in-function ``walkintent`` imports (each hides a dependency from a reader of the header);
- the ``config["..."]`` subscripts outside the config and recipe modules (a builder that reads
  the whole dict instead of its own typed section).

Nothing is imported or executed, so the figures hold for any checkout:
``python tools/architecture.py [--json]``. ``tests/test_layers.py`` enforces the targets.
"""

from __future__ import annotations

import argparse
import ast
import json
import sys
from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = {"walkintent": ROOT / "walkintent", "walkintent_cli": ROOT / "cli"}

# Layers, lowest first: a module may import its own layer and any below it. A module's layer is
# the first prefix that matches (longest prefixes listed first where they overlap).
LAYERS: tuple[tuple[str, tuple[str, ...]], ...] = (
    (
        "foundation",
        (
            "walkintent.errors",
            "walkintent.atomic",
            "walkintent.yaml_errors",
            "walkintent.resources",
            "walkintent.interrupt",
            "walkintent.run_lock",
            "walkintent.plots",
            "walkintent.vocab",
            "walkintent.parallel",
            "walkintent.image_size",
            "walkintent.ids",
            "walkintent.timing",
        ),
    ),
    ("config", ("walkintent.config",)),
    ("metrics", ("walkintent.metrics",)),
    ("data", ("walkintent.data", "walkintent.synthetic", "walkintent.importers")),
    ("perception", ("walkintent.masks", "walkintent.kinematics")),
    ("models", ("walkintent.models", "walkintent.gradcam")),
    ("export", ("walkintent.export",)),
    ("tasks", ("walkintent.tasks", "walkintent.callbacks", "walkintent.online")),
    (
        "run",
        (
            "walkintent.run",
            "walkintent.input_check",
            "walkintent.focus",
            "walkintent.replay",
            "walkintent.bench",
        ),
    ),
    ("study", ("walkintent.study",)),
    ("cli", ("walkintent_cli",)),
)


def layer_of(module: str) -> int:
    """Index of ``module``'s layer in :data:`LAYERS` (the longest matching prefix wins)."""
    if module == "walkintent":  # the package's own __init__: a version and a docstring
        return 0
    best, best_len = len(LAYERS), -1
    for index, (_, prefixes) in enumerate(LAYERS):
        for prefix in prefixes:
            if (module == prefix or module.startswith(prefix + ".")) and len(prefix) > best_len:
                best, best_len = index, len(prefix)
    return best


@dataclass
class Graph:
    """Files (dotted module names) and the imports between them."""

    files: dict[str, Path] = field(default_factory=dict)
    edges: dict[str, set[str]] = field(default_factory=dict)
    lazy: list[tuple[str, int, str]] = field(default_factory=list)  # (module, line, targets)
    subscripts: list[tuple[str, int]] = field(default_factory=list)  # config["..."] sites


def module_files() -> dict[str, Path]:
    files: dict[str, Path] = {}
    for package, folder in PACKAGES.items():
        for path in sorted(folder.rglob("*.py")):
            parts = list(path.relative_to(folder).with_suffix("").parts)
            if parts[-1] == "__init__":
                parts = parts[:-1]
            files[".".join([package, *parts])] = path
    return files


def _resolve(name: str, files: dict[str, Path]) -> str | None:
    """The file a dotted name lives in: the name itself, else its longest known parent."""
    while name:
        if name in files:
            return name
        name = name.rpartition(".")[0]
    return None


def _targets(node: ast.AST, module: str, is_package: bool, files: dict[str, Path]) -> list[str]:
    out: list[str] = []
    if isinstance(node, ast.Import):
        for alias in node.names:
            hit = _resolve(alias.name, files)
            if hit:
                out.append(hit)
    elif isinstance(node, ast.ImportFrom):
        base = node.module or ""
        if node.level:
            anchor = module if is_package else module.rpartition(".")[0]
            for _ in range(node.level - 1):
                anchor = anchor.rpartition(".")[0]
            base = f"{anchor}.{base}" if base else anchor
        for alias in node.names:
            hit = base and (f"{base}.{alias.name}" if f"{base}.{alias.name}" in files else None)
            hit = hit or _resolve(base, files)
            if hit:
                out.append(hit)
    return out


def _is_type_checking(node: ast.If) -> bool:
    test = node.test
    return (isinstance(test, ast.Name) and test.id == "TYPE_CHECKING") or (
        isinstance(test, ast.Attribute) and test.attr == "TYPE_CHECKING"
    )


def build_graph() -> Graph:
    graph = Graph(files=module_files())
    for module, path in graph.files.items():
        tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
        is_package = path.name == "__init__.py"
        graph.edges[module] = set()
        skip: set[int] = set()
        for node in ast.walk(tree):
            if isinstance(node, ast.If) and _is_type_checking(node):
                skip.update(id(n) for n in ast.walk(node))
        functions = [
            n for n in ast.walk(tree) if isinstance(n, ast.FunctionDef | ast.AsyncFunctionDef)
        ]
        inside = {id(n) for f in functions for n in ast.walk(f) if n is not f}
        for node in ast.walk(tree):
            if not isinstance(node, ast.Import | ast.ImportFrom) or id(node) in skip:
                continue
            targets = [t for t in _targets(node, module, is_package, graph.files) if t != module]
            graph.edges[module].update(targets)
            if id(node) in inside and targets:
                graph.lazy.append((module, node.lineno, ", ".join(sorted(set(targets)))))
        if module not in {"walkintent.config", "walkintent.run.recipe"}:
            for node in ast.walk(tree):
                if (
                    isinstance(node, ast.Subscript)
                    and isinstance(node.value, ast.Name)
                    and node.value.id == "config"
                    and isinstance(node.slice, ast.Constant)
                    and isinstance(node.slice.value, str)
                ):
                    graph.subscripts.append((module, node.lineno))
    return graph


def circles(edges: dict[str, set[str]]) -> list[list[str]]:
    """Strongly connected components of more than one file (Tarjan, iterative)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    on_stack: set[str] = set()
    stack: list[str] = []
    result: list[list[str]] = []
    counter = 0
    for start in sorted(edges):
        if start in index:
            continue
        work: list[tuple[str, Iterable[str]]] = [(start, iter(sorted(edges[start])))]
        index[start] = low[start] = counter
        counter += 1
        stack.append(start)
        on_stack.add(start)
        while work:
            node, children = work[-1]
            advanced = False
            for child in children:
                if child not in edges:
                    continue
                if child not in index:
                    index[child] = low[child] = counter
                    counter += 1
                    stack.append(child)
                    on_stack.add(child)
                    work.append((child, iter(sorted(edges[child]))))
                    advanced = True
                    break
                if child in on_stack:
                    low[node] = min(low[node], index[child])
            if advanced:
                continue
            work.pop()
            if work:
                low[work[-1][0]] = min(low[work[-1][0]], low[node])
            if low[node] == index[node]:
                component = []
                while True:
                    member = stack.pop()
                    on_stack.discard(member)
                    component.append(member)
                    if member == node:
                        break
                if len(component) > 1:
                    result.append(sorted(component))
    return sorted(result)


def climbing(edges: dict[str, set[str]]) -> list[tuple[str, str]]:
    """Imports from a module into a higher layer than its own."""
    return sorted(
        (source, target)
        for source, targets in edges.items()
        for target in targets
        if layer_of(target) > layer_of(source)
    )


def figures() -> dict[str, object]:
    graph = build_graph()
    return {
        "files": len(graph.files),
        "circles": circles(graph.edges),
        "climbing": [f"{a} -> {b}" for a, b in climbing(graph.edges)],
        "lazy_imports": [f"{m}:{line} -> {t}" for m, line, t in sorted(graph.lazy)],
        "config_subscripts": [f"{m}:{line}" for m, line in sorted(graph.subscripts)],
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--json", action="store_true", help="print every item, as JSON")
    args = parser.parse_args(argv)
    found = figures()
    if args.json:
        print(json.dumps(found, indent=2))
        return 0
    print(f"files: {found['files']}")
    print(f"import circles: {len(found['circles'])}")
    for component in found["circles"]:  # type: ignore[union-attr]
        print(f"  {len(component)} files: {', '.join(component)}")
    for key in ("climbing", "lazy_imports", "config_subscripts"):
        items = found[key]
        print(f"{key.replace('_', ' ')}: {len(items)}")  # type: ignore[arg-type]
        for item in items:  # type: ignore[union-attr]
            print(f"  {item}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
