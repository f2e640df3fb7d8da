"""Run a config into a folder once: skip it when finished, resume it when interrupted.

The state of a run is :meth:`walkintent.run.folder.RunFolder.state`:

* ``finished`` — skipped;
* ``interrupted`` — ``fit(..., resume=True)`` continues from its last checkpoint (or trains from
  the start when no checkpoint was saved yet; a run stopped after its last epoch only redoes the
  final evaluation);
* ``failed`` — resumed the same way when it holds a checkpoint, else trained again;
* ``running`` — refused (another process is training it);
* ``new`` — trained.

A finished or interrupted run made with another config than the one asked for is refused: its
figures would silently stand for settings they were not trained with.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

import lightning as L

from walkintent.config import validate
from walkintent.errors import ConfigError, OutputExistsError
from walkintent.run.fit import fit
from walkintent.run.folder import RunFolder

__all__ = ["RunOutcome", "ensure_run"]

Status = Literal["skipped", "resumed", "trained"]


@dataclass
class RunOutcome:
    run_dir: Path
    status: Status
    metrics: dict[str, Any]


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
    # Both validated against the schema, so both sides have the same types and keys.
    differences = config_differences(RunFolder(run_dir).config(), validate(config))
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
    run = RunFolder(run_dir)
    state = run.state()
    if state == "running":
        raise OutputExistsError(f"{run_dir}: another process is training this run")
    if run.config_file.is_file():
        check_same_config(run_dir, config)
    if state == "finished":
        return RunOutcome(run_dir, "skipped", run.metrics())
    resume = state in ("interrupted", "failed") and bool(run.checkpoints())
    result = fit(
        config,
        data_dir=data_dir,
        out=run_dir,
        resume=resume,
        force=not resume,
        progress=progress,
        callbacks=callbacks,
    )
    return RunOutcome(run_dir, "resumed" if resume else "trained", result.metrics)
