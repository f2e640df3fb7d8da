"""Run a config into a folder once: skip it when finished, resume it when interrupted.

The state of a run is read from its folder, never from a separate record that could disagree:

* ``finished`` — ``metrics.json`` exists (``fit`` writes it last, atomically);
* ``interrupted`` — ``config.yaml`` exists but no ``metrics.json``: ``fit(..., resume=True)``
  continues from ``checkpoints/last.ckpt`` (or trains from the start when no checkpoint was
  saved yet; a run stopped after its last epoch only redoes the final evaluation);
* ``new`` — anything else (no folder, or one without ``config.yaml``, which holds nothing to
  resume and is replaced).

A finished or interrupted run made with another config than the one asked for is refused: its
figures would silently stand for settings they were not trained with.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

import lightning as L
import yaml

from walkintent.errors import ConfigError
from walkintent.training import fit

__all__ = ["RunOutcome", "ensure_run", "read_metrics", "run_state"]

RunState = Literal["new", "interrupted", "finished"]
Status = Literal["skipped", "resumed", "trained"]


@dataclass
class RunOutcome:
    run_dir: Path
    status: Status
    metrics: dict[str, Any]


def run_state(run_dir: Path) -> RunState:
    if (run_dir / "metrics.json").is_file():
        return "finished"
    if (run_dir / "config.yaml").is_file():
        return "interrupted"
    return "new"


def read_metrics(run_dir: Path) -> dict[str, Any]:
    return json.loads((run_dir / "metrics.json").read_text(encoding="utf-8"))


def _flatten(node: Any, prefix: str = "") -> dict[str, Any]:
    if not isinstance(node, dict):
        return {prefix: node}
    flat: dict[str, Any] = {}
    for key, value in node.items():
        flat.update(_flatten(value, f"{prefix}.{key}" if prefix else str(key)))
    return flat


def config_differences(saved: dict[str, Any], wanted: dict[str, Any]) -> list[str]:
    """Dotted keys whose values differ between two configs (sorted)."""
    a, b = _flatten(saved), _flatten(wanted)
    return sorted(k for k in a.keys() | b.keys() if a.get(k, ...) != b.get(k, ...))


def check_same_config(run_dir: Path, config: dict[str, Any]) -> None:
    saved = yaml.safe_load((run_dir / "config.yaml").read_text(encoding="utf-8"))
    # Round-trip the wanted config through YAML so both sides have the same types.
    wanted = yaml.safe_load(yaml.safe_dump(config, sort_keys=False))
    differences = config_differences(saved, wanted)
    if differences:
        shown = ", ".join(differences[:5]) + (" …" if len(differences) > 5 else "")
        raise ConfigError(
            f"{run_dir} was trained with another config (differs at {shown}); use another "
            "--out, the same --preset/--set as before, or delete that folder to retrain it"
        )


def ensure_run(
    config: dict[str, Any],
    run_dir: Path,
    *,
    data_dir: str | Path | None = None,
    progress: bool = True,
    callbacks: Sequence[L.Callback] = (),
) -> RunOutcome:
    """Make ``run_dir`` hold the finished run of ``config`` (see the module doc)."""
    state = run_state(run_dir)
    if state != "new":
        check_same_config(run_dir, config)
    if state == "finished":
        return RunOutcome(run_dir, "skipped", read_metrics(run_dir))
    result = fit(
        config,
        data_dir=data_dir,
        out=run_dir,
        resume=state == "interrupted",
        force=state == "new",
        progress=progress,
        callbacks=callbacks,
    )
    return RunOutcome(run_dir, "resumed" if state == "interrupted" else "trained", result.metrics)
