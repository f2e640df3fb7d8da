"""The built distribution: every package and module of the source tree, the shipped configs.

The packages are found by setuptools' automatic discovery (pyproject.toml lists none by hand),
so this builds the wheel, as ``pip wheel`` does for a user, and compares it with the source tree.
Installing that wheel into a fresh virtual environment and running it is ``.ci/wheel-check``.
"""

from __future__ import annotations

import shutil
import subprocess
import sys
import zipfile
from email.parser import Parser
from pathlib import Path

import pytest

from walkintent.errors import ConfigError
from walkintent.resources import config_dir, config_names, read_config_text

ROOT = Path(__file__).resolve().parent.parent
# source folder -> the package it installs as
ROOTS = {"walkintent": "walkintent", "cli": "walkintent_cli"}


def _installed_name(path: Path) -> str:
    """Its name in the wheel: ``cli/fit.py`` -> ``walkintent_cli/fit.py``."""
    parts = path.relative_to(ROOT).parts
    return "/".join((ROOTS[parts[0]], *parts[1:]))


def _source_modules() -> set[str]:
    return {
        _installed_name(p)
        for folder in ROOTS
        for p in (ROOT / folder).rglob("*.py")
        if "__pycache__" not in p.parts
    }


@pytest.fixture(scope="module")
def wheel(tmp_path_factory: pytest.TempPathFactory) -> zipfile.ZipFile:
    """The wheel of the working tree, built from a copy (a build in place writes ``build/``)."""
    tmp = tmp_path_factory.mktemp("wheel")
    src = tmp / "src"
    src.mkdir()
    for name in ("pyproject.toml", "README.md"):
        shutil.copy2(ROOT / name, src / name)
    for folder in ROOTS:
        shutil.copytree(ROOT / folder, src / folder, ignore=shutil.ignore_patterns("__pycache__"))
    proc = subprocess.run(
        [sys.executable, "-m", "pip", "wheel", "--no-deps", "-q", "-w", str(tmp / "dist"), "."],
        cwd=src,
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert proc.returncode == 0, proc.stdout + proc.stderr
    (built,) = (tmp / "dist").glob("walkintent-*.whl")
    return zipfile.ZipFile(built)


def _dist_info(wheel: zipfile.ZipFile, name: str) -> str:
    (path,) = [n for n in wheel.namelist() if n.endswith(f".dist-info/{name}")]
    return wheel.read(path).decode()


def test_wheel_holds_every_module_of_the_source_tree(wheel: zipfile.ZipFile) -> None:
    modules = {n for n in wheel.namelist() if n.endswith(".py")}
    found = _source_modules()
    assert modules == found, f"missing: {sorted(found - modules)}, extra: {sorted(modules - found)}"
    packages = {n.rsplit("/", 1)[0].replace("/", ".") for n in modules if n.endswith("__init__.py")}
    assert {"walkintent", "walkintent.data", "walkintent.metrics.functional"} <= packages
    assert "walkintent_cli" in packages and "cli" not in packages


def test_wheel_holds_only_the_two_packages(wheel: zipfile.ZipFile) -> None:
    tops = {n.split("/", 1)[0] for n in wheel.namelist()}
    assert {t for t in tops if not t.endswith(".dist-info")} == {"walkintent", "walkintent_cli"}
    assert _dist_info(wheel, "top_level.txt").split() == ["walkintent", "walkintent_cli"]


def test_wheel_ships_the_configs_and_py_typed(wheel: zipfile.ZipFile) -> None:
    names = set(wheel.namelist())
    assert "walkintent/py.typed" in names
    assert "walkintent/study/paper_results.yaml" in names  # the paper's figures (study reports)
    configs = sorted(p.name for p in (ROOT / "walkintent" / "configs").glob("*.yaml"))
    assert {"base.yaml", "approach1.yaml", "approach2.yaml", "approach3.yaml"} <= set(configs)
    shipped = sorted(n.rsplit("/", 1)[1] for n in names if n.startswith("walkintent/configs/"))
    assert shipped == configs
    for name in configs:
        text = (ROOT / "walkintent" / "configs" / name).read_bytes()
        assert wheel.read(f"walkintent/configs/{name}") == text


def test_wheel_metadata(wheel: zipfile.ZipFile) -> None:
    assert "walkintent = walkintent_cli.main:app" in _dist_info(wheel, "entry_points.txt")
    meta = Parser().parsestr(_dist_info(wheel, "METADATA"))
    requires = [r.replace(" ", "") for r in meta.get_all("Requires-Dist")]
    assert "omegaconf<2.5,>=2.3" in requires or "omegaconf>=2.3,<2.5" in requires
    assert {"onnx", "openvino", "dev"} <= set(meta.get_all("Provides-Extra"))
    for package in ("onnx", "onnxscript", "onnxruntime"):
        assert any(r.startswith(package) and 'extra=="onnx"' in r for r in requires), package
    assert any(r.startswith("openvino") and 'extra=="openvino"' in r for r in requires)
    # the tests run with both extras: the ONNX export and the OpenVINO rows of bench latency
    assert any(r.startswith("walkintent[onnx,openvino]") and 'extra=="dev"' in r for r in requires)


# ---------------------------------------------------------------------------------------------
# walkintent.resources: the shipped configs, as the config loader reads them
# ---------------------------------------------------------------------------------------------


def test_top_level_configs_is_the_package_data() -> None:
    link = ROOT / "configs"
    assert link.is_symlink() and not Path(link.readlink()).is_absolute()
    assert link.resolve() == (ROOT / "walkintent" / "configs").resolve()


def test_config_names_and_text() -> None:
    here = ROOT / "walkintent" / "configs"
    assert config_names() == sorted(p.stem for p in here.glob("*.yaml"))
    assert (config_dir() / "base.yaml").is_file()
    for name in ("base", "approach2.yaml"):
        expected = (here / (name if name.endswith(".yaml") else f"{name}.yaml")).read_text()
        assert read_config_text(name) == expected


@pytest.mark.parametrize("name", ["approach9", "../pyproject", "configs/base", ""])
def test_unknown_config_names_the_known_ones(name: str) -> None:
    known = "known: approach1, approach2, approach3, approach4, base"
    with pytest.raises(ConfigError, match=known):
        read_config_text(name)
