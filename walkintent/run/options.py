"""From command-line choices to a resolved config, then a run (kept out of the CLI).

The order in which choices apply: the approach's YAML, then the preset, then ``--set``
overrides, then the named options (``--model``, ``--input``, ``--crop``, ``--devices`` …), so the
most specific choice wins.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from walkintent.config import load_config, with_overrides
from walkintent.run.fit import RunResult, fit


def default_preset() -> str:
    """``paper`` when a CUDA GPU is present, else ``quick`` (a small CPU run)."""
    import torch

    return "paper" if torch.cuda.is_available() else "quick"


@dataclass
class FitOptions:
    approach: int = 2
    config: Path | None = None
    preset: str | None = None
    model: str | None = None
    input_form: str | None = None
    crop: bool | None = None
    overrides: list[str] = field(default_factory=list)
    seed: int | None = None
    name: str | None = None
    val: str | None = None
    test: str | None = None
    accelerator: str | None = None
    devices: str | None = None
    num_nodes: int | None = None
    strategy: str | None = None
    focus_every: int | None = None


def _devices(value: str) -> Any:
    return int(value) if value.isdigit() else value


def resolve_config(options: FitOptions) -> dict[str, Any]:
    config = load_config(
        options.config or f"approach{options.approach}",
        preset=options.preset or default_preset(),
        overrides=options.overrides,
    )
    named: dict[str, Any] = {
        "model.name": options.model,
        "data.input_form": options.input_form,
        "data.crop": options.crop,
        "seed": options.seed,
        "name": options.name,
        "split.val": options.val,  # "5" / "8,11,15": the schema reads id lists
        "split.test": options.test,
        "trainer.accelerator": options.accelerator,
        "trainer.devices": None if options.devices is None else _devices(options.devices),
        "trainer.num_nodes": options.num_nodes,
        "trainer.strategy": options.strategy,
        "focus.every_n_epochs": options.focus_every,
    }
    return with_overrides(config, {k: v for k, v in named.items() if v is not None})


def fit_from_options(
    options: FitOptions,
    *,
    data_dir: str | Path | None = None,
    out: str | Path | None = None,
    resume: bool = False,
    force: bool = False,
    progress: bool = True,
) -> RunResult:
    return fit(
        resolve_config(options),
        data_dir=data_dir,
        out=out,
        resume=resume,
        force=force,
        progress=progress,
    )
