"""Checkpoints that survive a kill or a full disk, and the choice of the one to resume from.

* :class:`AtomicCheckpointIO` — a Lightning ``CheckpointIO`` (``Trainer(plugins=[...])``) that
  writes each checkpoint to a temporary file in the checkpoint's own folder, fsyncs it and
  renames it onto the final name (:mod:`walkintent.atomic`). Lightning's ``TorchCheckpointIO``
  goes through ``fsspec``'s transaction instead, whose temporary file lies in ``$TMPDIR``: on
  another file system the "move" is a copy into the final name, which a kill or a full disk
  leaves truncated.
* :class:`FlushLoggersOnCheckpoint` — writes the loggers' buffered rows (``CSVLogger`` keeps
  them in memory for 100 steps) before each checkpoint, so a kill right after a checkpoint
  loses none of the rows that checkpoint covers.
* :func:`resumable_checkpoint` — the checkpoint ``--resume`` uses: ``last.ckpt`` when it loads,
  else the newest one that does, with a :class:`ResumeWarning` naming what was skipped.
"""

from __future__ import annotations

import io
import pickle
import warnings
import zipfile
from pathlib import Path
from typing import Any

import lightning.pytorch as L
import torch
from lightning.fabric.plugins.io.torch_io import TorchCheckpointIO
from lightning.fabric.utilities.cloud_io import _is_local_file_protocol

from walkintent import atomic
from walkintent.errors import ConfigError

__all__ = [
    "RESUME_KEYS",
    "AtomicCheckpointIO",
    "FlushLoggersOnCheckpoint",
    "ResumeWarning",
    "checkpoint_problem",
    "resumable_checkpoint",
]

#: What Lightning reads from a checkpoint to resume a fit (a ``save_weights_only`` one lacks
#: the optimizer and scheduler states).
RESUME_KEYS = ("epoch", "global_step", "state_dict", "loops", "optimizer_states", "lr_schedulers")

LAST = "last.ckpt"


class AtomicCheckpointIO(TorchCheckpointIO):
    """``TorchCheckpointIO`` whose saves are atomic and durable on a local file system.

    The checkpoint is serialised in memory first (as Lightning does), so a failure to pickle
    writes nothing, and a full disk is an ``OSError`` naming the checkpoint. Remote paths
    (``s3://`` …) keep Lightning's own save.
    """

    def save_checkpoint(
        self, checkpoint: dict[str, Any], path: Any, storage_options: Any | None = None
    ) -> None:
        if storage_options is not None or not _is_local_file_protocol(path):
            super().save_checkpoint(checkpoint, path, storage_options)
            return
        buffer = io.BytesIO()
        torch.save(checkpoint, buffer)
        atomic.write_bytes(Path(path), buffer.getbuffer())


class FlushLoggersOnCheckpoint(L.Callback):
    """Save every logger's buffered rows to disk just before a checkpoint is written."""

    def on_save_checkpoint(
        self, trainer: L.Trainer, pl_module: L.LightningModule, checkpoint: dict[str, Any]
    ) -> None:
        for logger in trainer.loggers:
            logger.save()  # rank-zero only in Lightning's loggers


class RestoreRngState(L.Callback):
    """Keep torch's global random state in every checkpoint and restore it on resume.

    Dropout (VGG16-BN's classifier, approach 4's temporal head) draws from the global generator,
    which Lightning does not checkpoint: without this a resumed fit trains on with other dropout
    masks than the uninterrupted one. The state is put back in ``on_train_start``, after the
    sanity validation, so the first training step after a resume draws exactly what the
    uninterrupted run drew after that checkpoint.
    """

    def __init__(self) -> None:
        self._pending: dict[str, Any] | None = None

    def state_dict(self) -> dict[str, Any]:
        state: dict[str, Any] = {"torch": torch.get_rng_state()}
        if torch.cuda.is_available():
            state["cuda"] = torch.cuda.get_rng_state_all()
        return state

    def load_state_dict(self, state_dict: dict[str, Any]) -> None:
        self._pending = dict(state_dict)

    def on_train_start(self, trainer: L.Trainer, pl_module: L.LightningModule) -> None:
        if self._pending is None:
            return
        torch.set_rng_state(self._pending["torch"])
        cuda = self._pending.get("cuda")
        same_gpus = torch.cuda.is_available() and len(cuda or ()) == torch.cuda.device_count()
        if cuda is not None and same_gpus:
            torch.cuda.set_rng_state_all(cuda)
        self._pending = None


class ResumeWarning(UserWarning):
    """``--resume`` skips a checkpoint that does not load, or finds none that does."""


def checkpoint_problem(path: Path) -> str | None:
    """Why ``path`` cannot be resumed from (``None`` when it can).

    Loads it with ``weights_only=True`` and checks it holds what Lightning needs to resume.
    """
    try:
        checkpoint = torch.load(path, map_location="cpu", weights_only=True)
    except (OSError, RuntimeError, EOFError, pickle.UnpicklingError, zipfile.BadZipFile) as exc:
        first = (str(exc).strip().splitlines() or [type(exc).__name__])[0]
        return f"does not load ({first})"
    if not isinstance(checkpoint, dict):
        return "is not a Lightning checkpoint"
    missing = [key for key in RESUME_KEYS if key not in checkpoint]
    if missing:
        return f"lacks {', '.join(missing)} (not a full training checkpoint)"
    return None


def resumable_checkpoint(checkpoints_dir: Path) -> Path | None:
    """The checkpoint to resume from in ``checkpoints_dir``, or ``None`` to start afresh.

    ``last.ckpt`` when it loads; otherwise the most recently written ``*.ckpt`` that loads
    (a best checkpoint holds the full training state too), with a :class:`ResumeWarning` that
    names each unreadable file and the one used. With none that loads it is a
    :class:`~walkintent.errors.ConfigError` naming each. A folder without checkpoints (a stage
    that had not started: approach 3's classifier after its segmentation) starts from scratch;
    a run with no checkpoint at all is refused earlier, by ``fit``.
    """
    folder = Path(checkpoints_dir)
    if not folder.is_dir():
        return None
    others = [p for p in folder.glob("*.ckpt") if p.name != LAST and p.is_file()]
    others.sort(key=lambda p: (p.stat().st_mtime_ns, p.name), reverse=True)
    last = folder / LAST
    candidates = ([last] if last.is_file() else []) + others
    skipped: list[str] = []
    for path in candidates:
        problem = checkpoint_problem(path)
        if problem is None:
            if skipped:
                warnings.warn(
                    f"{'; '.join(skipped)}; resuming from {path} instead",
                    ResumeWarning,
                    stacklevel=2,
                )
            return path
        skipped.append(f"{path} {problem}")
    if skipped:
        raise ConfigError(
            f"{'; '.join(skipped)}: no checkpoint in {folder} can be resumed from (run again "
            "without --resume, with --force, to start over)"
        )
    return None
