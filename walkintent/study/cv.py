"""``run_cv``: leave-one-participant-out cross-validation of one cell.

For each held-out participant ``p`` of the dataset, one ``fit`` run tests on ``p``, validates on
the *next* participant id (cyclically: the last one validates on the first; ``val_rule=
"previous"`` takes the one before) — a fixed rule, so that every fold has a validation
participant for its checkpoint choice and none depends on the paper's participant 5 existing —
and trains on all the others (:func:`walkintent.data.splits.loso_fold`).

Writes into ``out`` (default ``runs/cv-<cell>``)::

    runs/p<NN>/   the fold's run folder (skipped when finished, resumed when interrupted)
    folds.csv     one row per finished fold: participants, test ACC/F1/P/R, wrong %, val F1
    cv.json       mean and std over the finished folds (std with ddof=0, as the focus and
                  segmentation figures of the project), and which folds are still missing
    cv.md         the same as a table, for people

The summary always covers every finished fold on disk, so ``--folds`` runs add up.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import lightning as L
import numpy as np

from walkintent import atomic
from walkintent.config import ExperimentConfig, experiment_config, to_dict, with_overrides
from walkintent.data.api import load_recordings
from walkintent.data.splits import Split, loso_fold
from walkintent.errors import ConfigError
from walkintent.ids import parse_ids
from walkintent.run.folder import RunFolder
from walkintent.run.options import FitOptions, resolve_config
from walkintent.study.grid import cell_of_config
from walkintent.study.markdown import Table, pct
from walkintent.study.runs import ensure_run

__all__ = ["CV_METRICS", "default_cv_dir", "fold_config", "run_cv", "summarize_folds"]

#: What a fold's line says as it starts, by the state of its run folder.
FOLD_STARTING = {
    "new": "started",
    "interrupted": "resuming",
    "failed": "resuming a run that failed",
    "running": "another process is training it",
    "finished": "skipped",
}

#: The test figures averaged over folds.
CV_METRICS = ("acc", "f1", "precision", "recall")

Echo = Callable[[str], None]


def default_cv_dir(config: ExperimentConfig) -> Path:
    return Path("runs") / f"cv-{cell_of_config(config).name}"


def fold_dir(out: Path, participant: int) -> Path:
    return out / "runs" / f"p{participant:02d}"


def fold_config(config: ExperimentConfig, split: Split) -> dict[str, Any]:
    """``config`` with the fold's participants as an explicit train/val/test split (the
    validated dict a fold's ``fit`` receives)."""
    parts = {f"split.{part}": list(split.ids(part)) for part in ("train", "val", "test")}
    return with_overrides(to_dict(config), {**parts, "name": f"{config.name}-{split.name}"})


def _row(split: Split, metrics: dict[str, Any]) -> dict[str, Any]:
    test, val = metrics["test"], metrics["val"]
    return {
        "test_participant": split.test[0],
        "val_participant": split.val[0],
        "train_participants": " ".join(map(str, split.train)),
        **{f"test_{k}": float(test[k]) for k in CV_METRICS},
        "test_wrong_pct": float(test["wrong_pct"]),
        "val_f1": float(val["f1"]),
        "train_time_s": float(metrics.get("train_time_s", 0.0)),
    }


def summarize_folds(rows: Sequence[dict[str, Any]]) -> dict[str, dict[str, float]]:
    """``{"acc": {"mean": …, "std": …}, …}`` over the folds' test figures (std: ddof=0)."""
    summary = {}
    for key in (*CV_METRICS, "wrong_pct"):
        values = np.array([row[f"test_{key}"] for row in rows], dtype=np.float64)
        summary[key] = {"mean": float(values.mean()), "std": float(values.std(ddof=0))}
    return summary


def _markdown(
    cell: str, rows: Sequence[dict[str, Any]], summary: dict[str, Any], val_rule: str
) -> Table:
    columns = ["Test", "Val", "ACC (%)", "F1 (%)", "Precision (%)", "Recall (%)", "Wrong (%)"]
    body = [
        [str(r["test_participant"]), str(r["val_participant"])]
        + [pct(r[f"test_{k}"]) for k in CV_METRICS]
        + [f"{r['test_wrong_pct']:.2f}"]
        for r in rows
    ]
    means = [f"**{pct(summary[k]['mean'])} ± {pct(summary[k]['std'])}**" for k in CV_METRICS]
    wrong = summary["wrong_pct"]
    body.append(["**mean ± std**", "", *means, f"**{wrong['mean']:.2f} ± {wrong['std']:.2f}**"])
    notes = [
        "Leave-one-participant-out: each fold tests on one participant, validates on the "
        f"{val_rule} participant id (cyclically) and trains on the others; std over folds with "
        "ddof=0."
    ]
    return Table(f"Cross-validation of {cell}", columns, body, list(rows), notes)


def run_cv(
    options: FitOptions,
    *,
    data_dir: str | Path | None = None,
    out: str | Path | None = None,
    folds: str | None = None,
    val_rule: str = "next",
    progress: bool = True,
    echo: Echo = print,
    callbacks: Sequence[L.Callback] = (),
) -> dict[str, Any]:
    """Run the folds ``folds`` selects (held-out participants, e.g. ``"1,2,3"``; default all),
    then write ``folds.csv``, ``cv.json`` and ``cv.md`` over every finished fold; returns the
    ``cv.json`` object."""
    config = experiment_config(resolve_config(options))
    cell = cell_of_config(config).name
    config = dataclasses.replace(config, name=cell)
    participants = load_recordings(data_dir, progress=progress).participant_ids()
    held_out = parse_ids(folds) if folds else tuple(participants)
    unknown = sorted(set(held_out) - set(participants))
    if unknown:
        raise ConfigError(
            f"--folds: participant(s) {', '.join(map(str, unknown))} are not in the dataset "
            f"(it has {', '.join(map(str, participants))})"
        )
    splits = {p: loso_fold(participants, p, val_rule) for p in participants}
    out = Path(out) if out is not None else default_cv_dir(config)

    for i, p in enumerate(held_out, start=1):
        run_dir = fold_dir(out, p)
        split = splits[p]
        state = RunFolder(run_dir).state()
        prefix = f"[{i}/{len(held_out)}] fold test={p} val={split.val[0]}: "
        echo(prefix + FOLD_STARTING[state])
        fold = fold_config(config, split)
        outcome = ensure_run(
            fold, run_dir, data_dir=data_dir, progress=progress, callbacks=callbacks
        )
        if outcome.status != "skipped":
            echo(prefix + f"finished: test F1 {100 * float(outcome.metrics['test']['f1']):.2f} %")

    done = [p for p in participants if RunFolder(fold_dir(out, p)).state() == "finished"]
    rows = [_row(splits[p], RunFolder(fold_dir(out, p)).metrics()) for p in done]
    summary = summarize_folds(rows) if rows else {}
    result: dict[str, Any] = {
        "cell": cell,
        "approach": int(config.approach),
        "model": config.model.name,
        "input_form": config.data.input_form,
        "crop": bool(config.data.crop),
        "preset": config.preset,
        "val_rule": val_rule,
        "participants": list(participants),
        "folds": done,
        "missing": [p for p in participants if p not in done],
        "std_ddof": 0,
        "out": str(out),
        "test": summary,
    }
    if rows:
        table = _markdown(cell, rows, summary, val_rule)
        atomic.write_text(out / "folds.csv", table.csv())
        atomic.write_text(out / "cv.md", table.markdown())
    atomic.write_json(out / "cv.json", result)
    return result
