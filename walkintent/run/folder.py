"""The run folder: one class owns its layout, its state and what the run was made from.

::

    runs/<name>/
      config.yaml        the resolved, validated config
      run.json           state (running, interrupted, finished, failed), the dataset's absolute
                         path and fingerprint, the split, the seed, the package versions
      checkpoints/       best (by the monitored metric) and last Lightning checkpoints
      logs/              metrics.csv (CSV log) and tensorboard/
      curves.png, confusion.png
      metrics.json       val/test figures of the best checkpoint (written last by fit)
      model.ts, model.pt2, model.onnx, contract.json    the exports
      segmentation/      approach 3's first stage, laid out the same way
      replay/, focus.json, focus.png                     what later commands add (replay/:
                         simulation/ in older runs, still read)
      run.lock           while a fit runs: its flock (walkintent.run_lock)

Every command that reads a run (``test``, ``export``, ``focus``, ``simulate-trials``,
``stream``, ``bench``, ``study``) goes through :class:`RunFolder`, so the layout is known in one
place, and each uses the dataset the run was trained on unless it is given another: a recorded
dataset that is missing or has changed since is a clear :class:`ConfigError` saying which.

The state is derived from the files, never kept twice: ``metrics.json`` means finished;
``run.json`` says failed, or running — which, when the process that wrote it is gone, means
interrupted; a ``config.yaml`` without ``run.json`` (a run of an older walkintent) is
interrupted. A run that failed or was interrupted before its first checkpoint holds nothing
worth keeping, so ``fit`` replaces it without ``--force``.
"""

from __future__ import annotations

import json
import os
import socket
import time
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, Literal

from walkintent import __version__, atomic
from walkintent.config import (
    ExperimentConfig,
    dump,
    read_config_file,
    read_experiment_file,
    to_dict,
)
from walkintent.data.format import Recordings, open_dataset
from walkintent.errors import ConfigError
from walkintent.interrupt import Interrupted
from walkintent.replay.folder import replay_folder
from walkintent.run_lock import LOCK_NAME, pid_alive

if TYPE_CHECKING:
    from walkintent.data.splits import Split

RunState = Literal["new", "running", "interrupted", "finished", "failed"]

#: approach 3's first stage lives in this sub-folder, laid out like a run.
SEGMENTATION_STAGE = "segmentation"


@dataclass(frozen=True)
class DatasetRecord:
    """Which recordings a run was made from."""

    path: str
    fingerprint: str

    @classmethod
    def of(cls, recordings: Recordings) -> DatasetRecord:
        return cls(str(Path(recordings.root).resolve()), recordings.fingerprint())


def versions() -> dict[str, str]:
    import lightning  # third-party, heavy: only a fit records them
    import torch

    return {
        "walkintent": __version__,
        "torch": torch.__version__,
        "lightning": lightning.__version__,
    }


class RunFolder:
    """A run's folder: paths, state and provenance (its network: :mod:`walkintent.run.recipe`)."""

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)

    def __repr__(self) -> str:
        return f"RunFolder({str(self.path)!r})"

    # -- layout --------------------------------------------------------------------------------

    @property
    def config_file(self) -> Path:
        return self.path / "config.yaml"

    @property
    def record_file(self) -> Path:
        return self.path / "run.json"

    @property
    def metrics_file(self) -> Path:
        return self.path / "metrics.json"

    @property
    def checkpoints_dir(self) -> Path:
        return self.path / "checkpoints"

    @property
    def last_checkpoint(self) -> Path:
        return self.checkpoints_dir / "last.ckpt"

    @property
    def logs_dir(self) -> Path:
        return self.path / "logs"

    @property
    def log_csv(self) -> Path:
        return self.logs_dir / "metrics.csv"

    @property
    def timing_file(self) -> Path:
        return self.path / "timing.json"

    @property
    def curves_png(self) -> Path:
        return self.path / "curves.png"

    @property
    def confusion_png(self) -> Path:
        return self.path / "confusion.png"

    @property
    def replay_dir(self) -> Path:
        """``simulate-trials``' folder (an older run's ``simulation/`` when only that exists)."""
        return replay_folder(self.path)

    @property
    def focus_file(self) -> Path:
        return self.path / "focus.json"

    def stage(self, name: str = SEGMENTATION_STAGE) -> RunFolder:
        """A training stage that has a folder of its own (approach 3's segmentation)."""
        return RunFolder(self.path / name)

    # -- what it holds -------------------------------------------------------------------------

    @staticmethod
    def is_run(path: str | Path) -> bool:
        return (Path(path) / "config.yaml").is_file()

    def checkpoints(self) -> list[Path]:
        """Every checkpoint of the run and its stages."""
        return sorted(self.path.glob("**/checkpoints/*.ckpt"))

    def record(self) -> dict[str, Any]:
        """``run.json`` (empty for runs made before it existed)."""
        if not self.record_file.is_file():
            return {}
        try:
            return json.loads(self.record_file.read_text(encoding="utf-8"))
        except (OSError, ValueError) as exc:
            raise ConfigError(f"{self.record_file}: unreadable ({exc})") from None

    def state(self) -> RunState:
        if self.metrics_file.is_file():
            return "finished"
        record = self.record()
        state = record.get("state")
        if state in ("failed", "interrupted"):
            return state
        if state == "running":
            same_host = record.get("host") == socket.gethostname()
            pid = int(record.get("pid") or 0)
            if same_host and pid and pid != os.getpid() and pid_alive(pid):
                return "running"
            return "interrupted"
        if self.config_file.is_file():
            return "interrupted"
        return "new"

    def config(self) -> dict[str, Any]:
        """The run's config, validated against today's schema."""
        if not self.config_file.is_file():
            raise ConfigError(f"{self.path}: not a run folder (no config.yaml)")
        return read_config_file(self.config_file)

    def experiment(self) -> ExperimentConfig:
        """The run's config, validated against today's schema into its typed sections."""
        if not self.config_file.is_file():
            raise ConfigError(f"{self.path}: not a run folder (no config.yaml)")
        return read_experiment_file(self.config_file)

    def metrics(self) -> dict[str, Any]:
        if not self.metrics_file.is_file():
            state = self.state()
            if state == "new":
                raise ConfigError(f"{self.path}: not a run folder (no config.yaml)")
            raise ConfigError(f"{self.path}: the run has not finished (it is {state})")
        return json.loads(self.metrics_file.read_text(encoding="utf-8"))

    def best_checkpoint(self) -> Path:
        best = self.metrics().get("best_checkpoint")
        path = Path(str(best))
        if not path.is_absolute() and not path.is_file():
            path = self.path / path
        if not best or not path.is_file():
            raise ConfigError(f"{path}: best checkpoint is missing")
        return path

    # -- the data it was made from -------------------------------------------------------------

    def dataset(self, data_dir: str | Path | None = None) -> str | Path | None:
        """The dataset folder to use with this run: ``data_dir`` when given, else the run's.

        ``None`` (the synthetic default) only for runs made before ``run.json`` recorded it.
        The recorded dataset is checked: missing or changed since the run is an error.
        """
        if data_dir is not None:
            return data_dir
        recorded = self.record().get("dataset")
        if not recorded:
            return None
        path = Path(recorded["path"])
        if not (path / "dataset.json").is_file():
            raise ConfigError(
                f"{self.path} was trained on {path}, which is missing now; pass --data to use "
                "another dataset"
            )
        now = open_dataset(path).fingerprint()
        if now != recorded.get("fingerprint"):
            raise ConfigError(
                f"{path} has changed since {self.path} was trained on it (fingerprint "
                f"{recorded.get('fingerprint')} then, {now} now); pass --data {path} to use it "
                "as it is now"
            )
        return path

    # -- lifecycle (fit) -----------------------------------------------------------------------

    def contents(self) -> list[Path]:
        """What the folder holds, less the lock file of a fit (``[]`` when it does not exist)."""
        if not self.path.is_dir():
            return []
        return sorted(p for p in self.path.iterdir() if p.name != LOCK_NAME)

    def replaceable(self) -> bool:
        """True when the folder holds nothing worth keeping: empty, or a run that failed or was
        interrupted before its first checkpoint."""
        if not self.contents():
            return True
        return self.state() in ("failed", "interrupted", "new") and not self.checkpoints()

    def begin(
        self,
        config: ExperimentConfig,
        *,
        recordings: Recordings,
        split: Split,
        resume: bool,
    ) -> None:
        """Write the config (new runs) and mark the run as running, with its provenance."""
        self.path.mkdir(parents=True, exist_ok=True)
        if not resume:
            atomic.write_text(self.config_file, dump(to_dict(config)))
        record = self.record() if resume else {}
        record.update(
            state="running",
            started=record.get("started") or _now(),
            updated=_now(),
            pid=os.getpid(),
            host=socket.gethostname(),
            dataset=DatasetRecord.of(recordings).__dict__,
            split={k: list(split.ids(k)) for k in ("train", "val", "test")},
            seed=int(config.seed),
            versions=versions(),
        )
        record.pop("error", None)
        atomic.write_json(self.record_file, record)

    def _mark(self, state: RunState, **extra: Any) -> None:
        record = self.record()
        record.update(state=state, updated=_now(), **extra)
        atomic.write_json(self.record_file, record)

    def finish(self, metrics: dict[str, Any]) -> None:
        atomic.write_json(self.metrics_file, metrics)
        self._mark("finished")

    def fail(self, error: BaseException) -> None:
        message = str(error).splitlines()[0] if str(error) else type(error).__name__
        if isinstance(error, Interrupted):
            self.interrupt(error.signal_name)
        elif isinstance(error, KeyboardInterrupt):
            self.interrupt("SIGINT")
        else:
            self._mark("failed", error=f"{type(error).__name__}: {message}")

    def resume_point(self) -> tuple[Path, int] | None:
        """The checkpoint ``--resume`` would start from and its epoch (``None``: none yet).

        ``last.ckpt`` of the stage trained last (approach 3's classifier after its segmentation
        stage), else the newest checkpoint; the epoch is read without loading the weights.
        """
        import torch  # heavy: RunFolder also serves `study --status`, which loads no weights

        checkpoints = self.checkpoints()
        if not checkpoints:
            return None
        lasts = [p for p in checkpoints if p.name == "last.ckpt"] or checkpoints
        newest = max(lasts, key=lambda p: p.stat().st_mtime_ns)
        try:
            state = torch.load(newest, map_location="cpu", weights_only=True, mmap=True)
            return newest, int(state["epoch"])
        except Exception:  # an unreadable one: --resume says which and falls back
            return newest, -1

    def interrupt(self, signal_name: str) -> str:
        """Mark the run interrupted (by ``signal_name``); returns what was kept, in words."""
        point = self.resume_point()
        if point is None:
            self._mark("interrupted", signal=signal_name, resume_from=None)
            return (
                f"{self.path} was stopped before its first checkpoint: nothing to resume; run "
                "the same command again to start it over"
            )
        path, epoch = point
        self._mark("interrupted", signal=signal_name, resume_from=str(path))
        at = f" (end of epoch {epoch})" if epoch >= 0 else ""
        return (
            f"{self.path} keeps {path.relative_to(self.path)}{at}; continue with: walkintent "
            f"fit --resume --out {self.path}"
        )


def _now() -> str:
    return time.strftime("%Y-%m-%dT%H:%M:%S%z")
