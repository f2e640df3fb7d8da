"""``fit`` and its stages, and ``test``: one run of an approach into a run folder.

The config is validated once into its typed :class:`~walkintent.config.ExperimentConfig`, and
each stage reads the sections it needs. The objects come from :mod:`walkintent.run.recipe`; the
folder's layout and state from
:class:`walkintent.run.folder.RunFolder`; the run-level export is :mod:`walkintent.run.export`.
Every checkpoint is read with ``weights_only=True``.
"""

from __future__ import annotations

import csv
import dataclasses
import io
import shutil
import warnings
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import lightning as L
import torch
from lightning.pytorch.callbacks import Timer
from lightning.pytorch.loggers import CSVLogger, TensorBoardLogger

from walkintent import atomic
from walkintent.callbacks.checkpoint_io import (
    AtomicCheckpointIO,
    FlushLoggersOnCheckpoint,
    RestoreRngState,
    resumable_checkpoint,
)
from walkintent.config import ExperimentConfig, ExportConfig, experiment_config
from walkintent.data.datamodule import WalkIntentDataModule
from walkintent.data.format import Recordings
from walkintent.data.schema import CLASSES
from walkintent.errors import ConfigError, OutputExistsError, WalkIntentError
from walkintent.interrupt import Interrupted, signals_raise
from walkintent.plots import plot_confusion, plot_training_curves
from walkintent.run.folder import SEGMENTATION_STAGE, RunFolder
from walkintent.run.recipe import (
    build_datamodule,
    classifier_module,
    clip_warmup,
    config_split,
    encoder_module,
    focus_callbacks,
    load_classifier,
    open_recordings,
    preprocessing_contract,
    segmenter_module,
    stage_callbacks,
    temporal_module,
    trainer_options,
)
from walkintent.run_lock import hold_run_lock

CLASSIFICATION_APPROACHES = (1, 2)
TEMPORAL_APPROACH = 4


@dataclass
class RunResult:
    run_dir: Path
    metrics: dict[str, Any]


# --------------------------------------------------------------------------- trainers


#: The best classifier checkpoint: the validation F1 of Keras' thresholded precision and recall,
#: the F1 the paper's tables print (docs/fidelity.md, §2 and "Best checkpoint"); until issue 23
#: the macro ``val/f1``.
CLASSIFIER_MONITOR = "val/f1_keras"


def _trainer(
    config: ExperimentConfig,
    stage_dir: Path,
    *,
    monitor: str,
    mode: str,
    max_epochs: int,
    progress: bool,
    export: ExportConfig | None = None,
    extra_callbacks: Sequence[L.Callback] = (),
) -> L.Trainer:
    callbacks = stage_callbacks(
        config.callbacks, stage_dir, monitor=monitor, mode=mode, progress=progress, export=export
    )
    logs = RunFolder(stage_dir).logs_dir
    return L.Trainer(
        default_root_dir=stage_dir,
        max_epochs=max_epochs,
        # checkpoints: temp file beside the final name, fsync, rename; the log rows they cover
        # are on disk before they are
        plugins=[AtomicCheckpointIO()],
        callbacks=[*callbacks, FlushLoggersOnCheckpoint(), RestoreRngState(), *extra_callbacks],
        logger=[
            CSVLogger(save_dir=stage_dir, name=logs.name, version=""),
            TensorBoardLogger(save_dir=logs, name="tensorboard", version=""),
        ],
        enable_progress_bar=progress,
        enable_model_summary=progress,
        **trainer_options(config.trainer, training=True),
    )


def _evaluator(config: ExperimentConfig, progress: bool) -> L.Trainer:
    """A Trainer on the same hardware as training, without loggers or checkpoints."""
    return L.Trainer(
        logger=False,
        enable_checkpointing=False,
        enable_progress_bar=progress,
        enable_model_summary=False,
        **trainer_options(config.trainer, training=False),
    )


@dataclass
class StageResult:
    best_checkpoint: Path
    train_time_s: float
    val: dict[str, Any]
    test: dict[str, Any]


def _train_stage(
    config: ExperimentConfig,
    module: L.LightningModule,
    dm: WalkIntentDataModule,
    stage_dir: Path,
    *,
    monitor: str,
    mode: str,
    max_epochs: int,
    resume: bool,
    progress: bool,
    export: ExportConfig | None = None,
    extra_callbacks: Sequence[L.Callback] = (),
) -> StageResult:
    """Fit (or resume), then evaluate the best checkpoint on validation and test."""
    stage_dir.mkdir(parents=True, exist_ok=True)
    atomic.remove_stale_temps(stage_dir)  # what a killed run left half-written
    stage_run = RunFolder(stage_dir)
    # last.ckpt, or the newest checkpoint that loads when it does not (a warning says so)
    resumed = resumable_checkpoint(stage_run.checkpoints_dir) if resume else None
    ckpt_path = None if resumed is None else str(resumed)
    trainer = _trainer(
        config,
        stage_dir,
        monitor=monitor,
        mode=mode,
        max_epochs=max_epochs,
        progress=progress,
        export=export,
        extra_callbacks=extra_callbacks,
    )
    log_csv = stage_run.log_csv
    history = stage_run.logs_dir / LOG_HISTORY
    if not ckpt_path:
        history.unlink(missing_ok=True)  # a fresh start keeps nothing of an earlier run's log
    elif trainer.is_global_zero:
        resumed_step = int(
            torch.load(resumed, map_location="cpu", weights_only=True)["global_step"]
        )
        _save_log_history(log_csv, history, before_step=resumed_step)
    trainer.fit(module, datamodule=dm, ckpt_path=ckpt_path, weights_only=True)
    train_time = _timer(trainer).time_elapsed("train")
    if trainer.is_global_zero:
        _restore_log_history(log_csv, history)
        atomic.write_json(stage_run.timing_file, {"train_time_s": train_time})
    best = trainer.checkpoint_callback.best_model_path  # type: ignore[union-attr]
    if not best:
        raise WalkIntentError(f"{stage_dir}: training produced no checkpoint")
    # A separate, log-less Trainer: the re-evaluation of the best checkpoint must not appear in
    # the training log as one more epoch of validation.
    evaluator = _evaluator(config, progress)
    with warnings.catch_warnings():
        # It has none of the training callbacks (no checkpoints, no timer) on purpose; Lightning
        # would warn, at every fit, that their state in the restored checkpoint goes unused.
        warnings.filterwarnings("ignore", message=_UNUSED_CALLBACK_STATE)
        evaluator.validate(module, datamodule=dm, ckpt_path=best, weights_only=True, verbose=False)
        val = dict(module.last_results.get("val", {}))
        evaluator.test(module, datamodule=dm, ckpt_path=best, weights_only=True, verbose=False)
        test = dict(module.last_results.get("test", {}))
    return StageResult(Path(best), train_time, val, test)


_UNUSED_CALLBACK_STATE = "Be aware that when using `ckpt_path`, callbacks used to create"

#: The epochs logged before an interruption, kept while the resumed run logs (``logs/``).
LOG_HISTORY = "metrics-before-resume.csv"


def _timer(trainer: L.Trainer) -> Any:
    return next(c for c in trainer.callbacks if isinstance(c, Timer))  # type: ignore[attr-defined]


def _read_log_rows(path: Path) -> list[dict[str, str]]:
    if not path.is_file():
        return []
    with path.open(newline="") as handle:
        return list(csv.DictReader(handle))


def _write_log_rows(path: Path, rows: list[dict[str, str]]) -> None:
    columns = list(dict.fromkeys(k for row in rows for k in row))
    buffer = io.StringIO()
    writer = csv.DictWriter(buffer, fieldnames=columns, lineterminator="\n")
    writer.writeheader()
    writer.writerows(rows)
    atomic.write_text(path, buffer.getvalue())


def _save_log_history(log_csv: Path, history: Path, before_step: int) -> None:
    """Before a resume: keep the rows logged before the checkpoint's step in ``history``.

    Lightning's CSVLogger starts a fresh ``metrics.csv`` on resume, so without this the training
    curves of a resumed run would begin at the epoch it resumed from. The rows come from the
    history of an earlier resume (if that one was interrupted too) and the current log; rows at
    or after the checkpoint's step are dropped, since the resumed run logs those epochs again.
    """
    rows = _read_log_rows(history) + _read_log_rows(log_csv)
    kept = [r for r in rows if r.get("step", "").isdigit() and int(r["step"]) < before_step]
    _write_log_rows(history, kept)


def _restore_log_history(log_csv: Path, history: Path) -> None:
    """After a resumed fit: put the saved rows back in front of the new log."""
    if not history.is_file():
        return
    _write_log_rows(log_csv, _read_log_rows(history) + _read_log_rows(log_csv))
    history.unlink()


def _plots(stage: RunFolder, pairs: tuple[tuple[str, str], ...], confusion: Any | None) -> None:
    if stage.log_csv.is_file():
        plot_training_curves(stage.log_csv, stage.curves_png, pairs=pairs)
    if confusion is not None:
        plot_confusion(confusion, list(CLASSES), stage.confusion_png)


def _classification_summary(stage: StageResult) -> dict[str, Any]:
    keys = ("acc", "precision", "recall", "f1", "macro_f1", "precision_keras", "recall_keras",
            "f1_keras", "wrong_pct", "confusion")  # fmt: skip
    return {
        "val": {k: stage.val[k] for k in keys if k in stage.val},
        "test": {k: stage.test[k] for k in keys if k in stage.test},
        "train_time_s": stage.train_time_s,
        "best_checkpoint": str(stage.best_checkpoint),
    }


# --------------------------------------------------------------------------- fit


def run_directory(name: str, out: str | Path | None) -> Path:
    """``out``, else ``runs/<name>`` (the config's ``name``)."""
    return Path(out) if out is not None else Path("runs") / str(name)


def _check_out(run: RunFolder, resume: bool) -> None:
    """What can be refused before the folder is locked (or created)."""
    if run.path.exists() and not run.path.is_dir():
        raise ConfigError(f"{run.path}: the run folder (--out) is a file, not a folder")
    if resume and not run.config_file.is_file():
        raise ConfigError(f"{run.path}: nothing to resume (no config.yaml there)")


def _open_run(run: RunFolder, resume: bool, force: bool) -> None:
    """Refuse to overwrite a run worth keeping; clear one that holds nothing worth keeping.

    Called with the folder's lock held, so no other fit is inside it.
    """
    if resume:  # the lock, not run.json's pid (a pid can be reused), says no one else runs
        if not run.checkpoints():
            raise ConfigError(
                f"{run.path}: nothing to resume: the run has no checkpoint (it was stopped "
                "before its first epoch ended); run it again without --resume"
            )
        return
    contents = run.contents()
    if contents:
        if not (force or run.replaceable()):
            raise OutputExistsError(
                f"{run.path} already holds a run (use --resume to continue it, --force to "
                "replace it, or --out for another folder)"
            )
        for path in contents:  # everything but the lock this fit holds
            if path.is_dir() and not path.is_symlink():
                shutil.rmtree(path)
            else:
                path.unlink()


def fit(
    config: dict[str, Any],
    *,
    data_dir: str | Path | None = None,
    out: str | Path | None = None,
    resume: bool = False,
    force: bool = False,
    progress: bool = True,
    callbacks: Sequence[L.Callback] = (),
) -> RunResult:
    """Train the approach a config describes; returns the run folder and metrics.

    The dataset and the split are checked before the run folder is touched, so a bad
    ``--data`` or split leaves nothing behind. The folder is locked for the whole fit
    (:mod:`walkintent.run_lock`): a second fit into it is refused. SIGTERM and SIGINT end the
    fit with :class:`~walkintent.interrupt.Interrupted`, the run marked interrupted and its
    last checkpoint kept (the exception's ``detail`` says which, and how to resume).
    ``callbacks`` are added to every training stage's Trainer (e.g. for custom logging).
    """
    with signals_raise():
        # the caller's config, not yet validated, names the folder; on resume the folder's own
        # config.yaml is the one trained on
        run = RunFolder(run_directory(config["name"], out))
        _check_out(run, resume)
        if resume:
            experiment = run.experiment()
            data_dir = run.dataset(data_dir)
        else:
            experiment = experiment_config(config)
        recordings = open_recordings(data_dir)
        split = config_split(experiment.split, recordings)
        with hold_run_lock(run.path):
            _open_run(run, resume, force)
            run.begin(experiment, recordings=recordings, split=split, resume=resume)
            try:
                metrics = _fit_run(
                    _FitJob(experiment, recordings, run, resume, progress, tuple(callbacks))
                )
            except Interrupted as interrupted:
                try:
                    interrupted.detail = run.interrupt(interrupted.signal_name)
                except OSError:
                    pass
                raise
            except BaseException as error:
                try:
                    run.fail(error)
                except OSError:  # e.g. the same full disk: the original error is the one to say
                    pass
                raise
            metrics = {"approach": experiment.approach, "model": experiment.model.name, **metrics}
            run.finish(metrics)
    return RunResult(run.path, metrics)


@dataclasses.dataclass(frozen=True)
class _FitJob:
    """What every stage of one fit shares: the validated config, the dataset, the run folder,
    and how to train (resuming or not, with a progress bar or not, the caller's callbacks)."""

    config: ExperimentConfig
    recordings: Recordings
    run: RunFolder
    resume: bool
    progress: bool
    callbacks: Sequence[L.Callback]

    def datamodule(
        self, *, masks: str | None = None, batch_size: int | None = None
    ) -> WalkIntentDataModule:
        return build_datamodule(
            self.config, None, masks=masks, batch_size=batch_size, recordings=self.recordings
        )


def _fit_run(job: _FitJob) -> dict[str, Any]:
    L.seed_everything(job.config.seed, workers=True, verbose=False)
    if job.config.approach in CLASSIFICATION_APPROACHES:
        return _fit_classifier(job)
    if job.config.approach == TEMPORAL_APPROACH:
        return _fit_temporal(job)
    return _fit_segmentation_then_classifier(job)


def _train_classifier_stage(
    job: _FitJob, module: L.LightningModule, dm: WalkIntentDataModule
) -> dict[str, Any]:
    """Train a classifier (best by :data:`CLASSIFIER_MONITOR`), export it, plot it; returns the
    metrics summary.

    The focus callback (``focus.every_n_epochs``) is added here, for every classifier stage.
    """
    config = job.config
    callbacks = [*job.callbacks, *focus_callbacks(config, dm.data_dir, dm.recordings)]
    stage = _train_stage(
        config,
        module,
        dm,
        job.run.path,
        monitor=CLASSIFIER_MONITOR,
        mode="max",
        max_epochs=config.trainer.max_epochs,
        resume=job.resume,
        progress=job.progress,
        export=config.export,
        extra_callbacks=callbacks,
    )
    pairs = (("train/acc", "val/acc"), ("train/loss", "val/loss"))
    _plots(job.run, pairs, stage.test.get("confusion"))
    return _classification_summary(stage)


def _fit_classifier(job: _FitJob) -> dict[str, Any]:
    dm = job.datamodule()
    module = classifier_module(job.config, preprocessing_contract(job.config, dm))
    return _train_classifier_stage(job, module, dm)


def _fit_temporal(job: _FitJob) -> dict[str, Any]:
    """Approach 4: whole-trial clips, a loss at every window, window-level val/test metrics."""
    config = job.config
    temporal_section = config.temporal
    if temporal_section is None:
        raise ConfigError("approach 4 needs the config's temporal section")
    if config.focus.every_n_epochs > 0:
        raise ConfigError(
            "focus.every_n_epochs: the Grad-CAM focus is not computed for "
            "approach 4 (clips); set it to 0"
        )
    dm = job.datamodule()
    module = temporal_module(config, preprocessing_contract(config, dm), dm)
    summary = _train_classifier_stage(job, module, dm)
    temporal = dataclasses.asdict(temporal_section)
    temporal["warmup"] = clip_warmup(temporal_section)
    temporal["receptive_field"] = module.net.receptive_field
    return {**summary, "temporal": temporal, "evaluated_on": "every window of the val/test trials"}


def _fit_segmentation_then_classifier(job: _FitJob) -> dict[str, Any]:
    config = job.config
    seg_cfg = config.segmentation
    if seg_cfg is None:
        raise ConfigError("approach 3 needs the config's segmentation section")
    seg_run = job.run.stage(SEGMENTATION_STAGE)
    dm = job.datamodule()
    contract = preprocessing_contract(config, dm)
    if job.resume and seg_run.metrics_file.is_file():  # stage 1 finished before the interruption
        seg_summary = seg_run.metrics()
    else:
        seg_dm = job.datamodule(masks=seg_cfg.masks, batch_size=seg_cfg.batch_size)
        seg = _train_stage(
            config,
            segmenter_module(seg_cfg, contract),
            seg_dm,
            seg_run.path,
            monitor="val/loss",
            mode="min",
            max_epochs=seg_cfg.max_epochs,
            resume=job.resume,
            progress=job.progress,
            extra_callbacks=job.callbacks,
        )
        _plots(seg_run, (("train/dice", "val/dice"), ("train/loss", "val/loss")), None)
        seg_summary = {
            "val": seg.val,
            "test": seg.test,
            "train_time_s": seg.train_time_s,
            "best_checkpoint": str(seg.best_checkpoint),
            "masks": seg_cfg.masks,
        }
        atomic.write_json(seg_run.metrics_file, seg_summary)

    module = encoder_module(config, contract, seg_summary["best_checkpoint"])
    summary = _train_classifier_stage(job, module, dm)
    return {**summary, "segmentation": seg_summary}


# --------------------------------------------------------------------------- test


def evaluate_run(
    run_dir: str | Path, *, data_dir: str | Path | None = None, progress: bool = True
) -> dict[str, Any]:
    """Re-evaluate a run's best checkpoint on the test split (of the run's dataset unless
    ``data_dir`` is given); returns the test figures."""
    run = RunFolder(run_dir)
    config = run.experiment()
    module = load_classifier(run)
    dm = build_datamodule(config, run.dataset(data_dir))
    trainer = L.Trainer(
        accelerator=config.trainer.accelerator,
        devices=1,
        logger=False,
        enable_progress_bar=progress,
        enable_model_summary=False,
    )
    trainer.test(module, datamodule=dm, verbose=False)
    return dict(module.last_results["test"])
