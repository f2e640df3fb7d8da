"""The installed distribution must contain every package of the source tree."""

from __future__ import annotations

from pathlib import Path

import pytest

tomllib = pytest.importorskip("tomllib")  # Python >= 3.11 (CI runs 3.11)

ROOT = Path(__file__).resolve().parent.parent


def test_every_package_is_listed_in_pyproject() -> None:
    config = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]
    listed = set(config["packages"])
    found = set()
    for init in (ROOT / "walkintent").rglob("__init__.py"):
        found.add(".".join(init.parent.relative_to(ROOT).parts))
    if (ROOT / "cli" / "__init__.py").is_file():
        found.add("walkintent_cli")
    assert config["package-dir"]["walkintent_cli"] == "cli"
    assert found == listed, f"missing: {sorted(found - listed)}, stale: {sorted(listed - found)}"
