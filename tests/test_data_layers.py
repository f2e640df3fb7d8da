"""Layering of walkintent.data: it imports neither the synthetic generator nor the masks, and its
default dataset's generator is passed in (or registered by walkintent.synthetic)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from walkintent.data import default
from walkintent.errors import ConfigError


def _modules_after(code: str) -> list[str]:
    script = f"{code}\nimport sys\nprint('\\n'.join(sorted(sys.modules)))"
    out = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, check=True)
    return [m for m in out.stdout.splitlines() if m.startswith("walkintent")]


def test_data_imports_neither_synthetic_nor_masks() -> None:
    modules = _modules_after(
        "import walkintent.data, walkintent.data.api, walkintent.data.cache, "
        "walkintent.data.datamodule, walkintent.data.summary, walkintent.data.check"
    )
    assert "walkintent.data.datamodule" in modules
    assert not [m for m in modules if m.startswith(("walkintent.synthetic", "walkintent.masks"))]


def test_frames_does_not_import_format() -> None:
    modules = _modules_after("import walkintent.data.frames")
    assert "walkintent.data.format" not in modules


def test_mask_names_resolve_through_the_masks_registry() -> None:
    from walkintent.data.cache import get_mask_source
    from walkintent.masks.registry import MASK_SOURCES

    assert get_mask_source("depth") is MASK_SOURCES["depth"]
    assert get_mask_source(MASK_SOURCES["silhouette"]) is MASK_SOURCES["silhouette"]
    with pytest.raises(ConfigError, match="unknown mask source 'nope'"):
        get_mask_source("nope")


def test_default_dataset_uses_the_injected_generator(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setenv("WALKINTENT_HOME", str(tmp_path))
    monkeypatch.setattr(default, "_registered", None)
    settings = default.SynthSettings(participants=1, trials_per_circuit=1, size=32, seed=3)
    with pytest.raises(ConfigError, match="no generator is registered"):
        default.default_dataset_dir(settings, progress=False)
    calls: list[dict[str, object]] = []

    def fake(out_dir: Path, **options: object) -> None:
        calls.append(options)
        out_dir.mkdir(parents=True)
        (out_dir / "dataset.json").write_text("{}")

    folder = default.default_dataset_dir(settings, generate=fake, progress=False)
    assert folder == tmp_path / settings.folder_name() and (folder / "dataset.json").is_file()
    assert calls[0]["participants"] == 1 and calls[0]["seed"] == 3
    # Generated once: later calls reuse it without any generator.
    assert default.default_dataset_dir(settings, progress=False) == folder
    assert len(calls) == 1


def test_synthetic_package_registers_the_generator() -> None:
    import walkintent.synthetic  # noqa: F401

    assert default.registered_generator() is not None
