"""``fit`` and ``test``: one run of an approach, from a resolved config to a run folder.

A run folder holds everything a person needs afterwards::

    runs/<name>/
      config.yaml              the resolved config (preset and overrides applied)
      checkpoints/             best (by the monitored metric) and last Lightning checkpoints
      logs/metrics.csv         CSV log; logs/tensorboard/ the TensorBoard events
      curves.png               accuracy and loss, train vs validation, per epoch
      confusion.png            test confusion matrix
      metrics.json             val/test figures of the best checkpoint and the training time
      model.ts, model.pt2      the exported best network (see walkintent.export)
      segmentation/            approach 3 only: stage 1 (the UNET), laid out the same way

Every checkpoint is read with ``weights_only=True``.
"""

from __future__ import annotations

import csv
import io
import warnings
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import lightning as L
import torch
import yaml

from walkintent import atomic
from walkintent.data.datamodule import WalkIntentDataModule
from walkintent.data.schema import CLASSES
from walkintent.data.splits import Split
from walkintent.errors import ConfigError, OutputExistsError, WalkIntentError

CLASSIFICATION_APPROACHES = (1, 2)
SEGMENTATION_STAGE = "segmentation"


@dataclass
class RunResult:
    run_dir: Path
    metrics: dict[str, Any]


# --------------------------------------------------------------------------- building blocks


def run_directory(config: dict[str, Any], out: str | Path | None) -> Path:
    return Path(out) if out is not None else Path("runs") / str(config["name"])


def resolve_data(config: dict[str, Any], data_dir: str | Path | None) -> tuple[Path, Split]:
    """The dataset folder (the synthetic default when None) and the split the config asks for.

    ``split.val``/``split.test`` given without ``split.train`` means "train on everyone else".
    """
    from walkintent.data.api import load_recordings, resolve_split

    recordings = load_recordings(data_dir)
    split = config.get("split") or {}
    train, val, test = (split.get(k) for k in ("train", "val", "test"))
    if train is None:
        as_text = [None if v is None else ",".join(map(str, _as_list(v))) for v in (val, test)]
        return recordings.root, resolve_split(recordings, val=as_text[0], test=as_text[1])
    chosen = Split.from_dict({"train": train, "val": val, "test": test, "name": "config"})
    chosen.check(recordings.participant_ids())
    return recordings.root, chosen


def _as_list(value: Any) -> list[Any]:
    return list(value) if isinstance(value, (list, tuple)) else [value]


def build_datamodule(
    config: dict[str, Any],
    data_dir: str | Path | None,
    *,
    masks: str | None = None,
    batch_size: int | None = None,
) -> WalkIntentDataModule:
    """The DataModule a config asks for (``masks`` for approach 3's segmentation stage)."""
    root, split = resolve_data(config, data_dir)
    data = dict(config["data"])
    kwargs: dict[str, Any] = dict(
        data_dir=str(root),
        input_form=data["input_form"],
        crop=bool(data["crop"]),
        image_size=int(data["image_size"]),
        batch_size=int(batch_size or data["batch_size"]),
        num_workers=int(data["num_workers"]),
        split=split,
        seed=int(config["seed"]),
        augment=bool(data["augment"]),
        cache_dir=None if data.get("cache_dir") is None else str(data["cache_dir"]),
    )
    if masks is not None:
        kwargs["masks"] = masks
    return WalkIntentDataModule(**kwargs)


def preprocessing_contract(config: dict[str, Any], dm: WalkIntentDataModule) -> dict[str, Any]:
    """What an exported model expects as input, so the walker can rebuild it exactly."""
    from walkintent import __version__

    camera = dm.recordings.info.camera
    data = config["data"]
    return {
        "input_form": data["input_form"],
        "crop": bool(data["crop"]),
        "crop_roi": list(dm.recordings.info.crop_roi),
        "frame_size": [camera.width, camera.height],
        "image_size": int(data["image_size"]),
        "window": dm.params.window,
        "fps": dm.params.target_fps,
        "camera_fps": camera.fps,
        "normalisation": "dif: (last - first + 255) / 510; add: sum / 1020; RGB, CHW, [0, 1]",
        "classes": list(CLASSES),
        "model": config["model"]["name"],
        "approach": int(config["approach"]),
        "walkintent_version": __version__,
    }


def model_spec(config: dict[str, Any], name: str | None = None) -> dict[str, Any]:
    model = config["model"]
    return {
        "name": name or model["name"],
        "weights": model.get("weights", "none"),
        **(model.get("options") or {}),
    }


def build_net(spec: dict[str, Any]) -> torch.nn.Module:
    from walkintent.models import get_model

    options = dict(spec)
    return get_model(options.pop("name"), **options)


def _trainer(
    config: dict[str, Any],
    stage_dir: Path,
    *,
    monitor: str,
    mode: str,
    max_epochs: int,
    progress: bool,
    export: dict[str, Any] | None = None,
    extra_callbacks: Sequence[L.Callback] = (),
) -> L.Trainer:
    from lightning.pytorch.callbacks import (
        LearningRateMonitor,
        ModelCheckpoint,
        RichProgressBar,
        Timer,
    )
    from lightning.pytorch.loggers import CSVLogger, TensorBoardLogger

    callbacks: list[L.Callback] = [
        ModelCheckpoint(
            dirpath=stage_dir / "checkpoints",
            filename="best-{epoch:03d}",
            monitor=monitor,
            mode=mode,
            auto_insert_metric_name=False,
        ),
        # Lightning 2.6's save_last only refreshes last.ckpt when a best checkpoint is saved;
        # a monitor-less checkpoint keeps the latest epoch, which --resume needs.
        ModelCheckpoint(
            dirpath=stage_dir / "checkpoints",
            filename="last",
            monitor=None,
            save_top_k=1,
            enable_version_counter=False,
        ),
        LearningRateMonitor(logging_interval="epoch"),
        # The training time: its elapsed time is saved in every checkpoint and restored on
        # resume, so an interrupted run reports the time of all the epochs it kept.
        Timer(duration=None, verbose=False),
    ]
    precise_bn = int((config.get("callbacks") or {}).get("precise_bn_batches", 0))
    if precise_bn > 0:
        from walkintent.callbacks.precise_bn import PreciseBatchNorm

        callbacks.append(PreciseBatchNorm(precise_bn))
    if progress:
        callbacks.append(RichProgressBar())
    if export is not None:
        from walkintent.callbacks.export import ExportCallback

        callbacks.append(ExportCallback(stage_dir, formats=export["formats"]))
    callbacks.extend(extra_callbacks)
    trainer_cfg = dict(config["trainer"])
    trainer_cfg.pop("max_epochs", None)
    return L.Trainer(
        default_root_dir=stage_dir,
        max_epochs=max_epochs,
        callbacks=callbacks,
        logger=[
            CSVLogger(save_dir=stage_dir, name="logs", version=""),
            TensorBoardLogger(save_dir=stage_dir / "logs", name="tensorboard", version=""),
        ],
        enable_progress_bar=progress,
        enable_model_summary=progress,
        **trainer_cfg,
    )


TRAINING_ONLY_KEYS = ("max_epochs", "limit_train_batches", "log_every_n_steps")


def _evaluator(config: dict[str, Any], progress: bool) -> L.Trainer:
    """A Trainer on the same hardware as training, without loggers or checkpoints."""
    options = {k: v for k, v in config["trainer"].items() if k not in TRAINING_ONLY_KEYS}
    return L.Trainer(
        logger=False,
        enable_checkpointing=False,
        enable_progress_bar=progress,
        enable_model_summary=False,
        **options,
    )


@dataclass
class StageResult:
    best_checkpoint: Path
    train_time_s: float
    val: dict[str, Any]
    test: dict[str, Any]


def _train_stage(
    config: dict[str, Any],
    module: L.LightningModule,
    dm: WalkIntentDataModule,
    stage_dir: Path,
    *,
    monitor: str,
    mode: str,
    max_epochs: int,
    resume: bool,
    progress: bool,
    export: dict[str, Any] | None = None,
    extra_callbacks: Sequence[L.Callback] = (),
) -> StageResult:
    """Fit (or resume), then evaluate the best checkpoint on validation and test."""
    stage_dir.mkdir(parents=True, exist_ok=True)
    last = stage_dir / "checkpoints" / "last.ckpt"
    ckpt_path = str(last) if resume and last.is_file() else None
    timing_file = stage_dir / "timing.json"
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
    log_csv = stage_dir / "logs" / "metrics.csv"
    history = stage_dir / "logs" / LOG_HISTORY
    if not ckpt_path:
        history.unlink(missing_ok=True)  # a fresh start keeps nothing of an earlier run's log
    elif trainer.is_global_zero:
        resumed_step = int(torch.load(last, map_location="cpu", weights_only=True)["global_step"])
        _save_log_history(log_csv, history, before_step=resumed_step)
    trainer.fit(module, datamodule=dm, ckpt_path=ckpt_path, weights_only=True)
    train_time = _timer(trainer).time_elapsed("train")
    if trainer.is_global_zero:
        _restore_log_history(log_csv, history)
        atomic.write_json(timing_file, {"train_time_s": train_time})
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
    from lightning.pytorch.callbacks import Timer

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


def _plots(stage_dir: Path, pairs: tuple[tuple[str, str], ...], confusion: Any | None) -> None:
    from walkintent.plots import plot_confusion, plot_training_curves

    csv = stage_dir / "logs" / "metrics.csv"
    if csv.is_file():
        plot_training_curves(csv, stage_dir / "curves.png", pairs=pairs)
    if confusion is not None:
        plot_confusion(confusion, list(CLASSES), stage_dir / "confusion.png")


def _classification_summary(stage: StageResult) -> dict[str, Any]:
    keys = ("acc", "precision", "recall", "f1", "macro_f1", "wrong_pct", "confusion")
    return {
        "val": {k: stage.val[k] for k in keys if k in stage.val},
        "test": {k: stage.test[k] for k in keys if k in stage.test},
        "train_time_s": stage.train_time_s,
        "best_checkpoint": str(stage.best_checkpoint),
    }


# --------------------------------------------------------------------------- fit


def _prepare_run_dir(run_dir: Path, config: dict[str, Any], resume: bool, force: bool) -> None:
    saved = run_dir / "config.yaml"
    if resume:
        if not saved.is_file():
            raise ConfigError(f"{run_dir}: nothing to resume (no config.yaml there)")
        return
    if run_dir.exists() and any(run_dir.iterdir()):
        if not force:
            raise OutputExistsError(
                f"{run_dir} already holds a run (use --resume to continue it, --force to replace "
                "it, or --out for another folder)"
            )
        import shutil

        shutil.rmtree(run_dir)
    run_dir.mkdir(parents=True, exist_ok=True)
    atomic.write_text(saved, yaml.safe_dump(config, sort_keys=False))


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
    """Train the approach a resolved config describes; returns the run folder and metrics.

    ``callbacks`` are added to every training stage's Trainer (e.g. for custom logging).
    """
    run_dir = run_directory(config, out)
    if resume and (run_dir / "config.yaml").is_file():
        config = yaml.safe_load((run_dir / "config.yaml").read_text())
    _prepare_run_dir(run_dir, config, resume, force)
    L.seed_everything(int(config["seed"]), workers=True, verbose=False)
    approach = int(config["approach"])
    if approach in CLASSIFICATION_APPROACHES:
        metrics = _fit_classifier(config, data_dir, run_dir, resume, progress, callbacks)
    elif approach == 3:
        metrics = _fit_segmentation_then_classifier(
            config, data_dir, run_dir, resume, progress, callbacks
        )
    else:
        raise ConfigError(f"approach must be 1, 2 or 3, got {approach}")
    metrics = {"approach": approach, "model": config["model"]["name"], **metrics}
    atomic.write_json(run_dir / "metrics.json", metrics)
    return RunResult(run_dir, metrics)


def _train_classifier_stage(
    config: dict[str, Any],
    module: L.LightningModule,
    dm: WalkIntentDataModule,
    run_dir: Path,
    resume: bool,
    progress: bool,
    callbacks: Sequence[L.Callback],
    data_dir: str | Path | None,
) -> dict[str, Any]:
    """Train a classifier (best by val F1), export it, plot it; returns the metrics summary.

    The focus callback (``focus.every_n_epochs``) is added here, for every classifier stage.
    """
    callbacks = [*callbacks, *focus_callbacks(config, data_dir)]
    stage = _train_stage(
        config,
        module,
        dm,
        run_dir,
        monitor="val/f1",
        mode="max",
        max_epochs=int(config["trainer"]["max_epochs"]),
        resume=resume,
        progress=progress,
        export=config.get("export"),
        extra_callbacks=callbacks,
    )
    _plots(
        run_dir, (("train/acc", "val/acc"), ("train/loss", "val/loss")), stage.test.get("confusion")
    )
    return _classification_summary(stage)


def focus_callbacks(config: dict[str, Any], data_dir: str | Path | None) -> list[L.Callback]:
    """A :class:`~walkintent.callbacks.focus.FocusCallback` on the validation windows with
    masks when ``focus.every_n_epochs`` > 0 (the classifier's own batches carry no masks)."""
    focus = config.get("focus") or {}
    every = int(focus.get("every_n_epochs") or 0)
    if every <= 0:
        return []
    from walkintent.callbacks.focus import FocusCallback

    masked = build_datamodule(config, data_dir, masks=focus.get("masks", "depth"))
    max_batches = focus.get("max_batches")
    return [
        FocusCallback(
            every,
            dataloader=masked.val_dataloader(),
            threshold=float(focus.get("threshold", 0.5)),
            max_batches=None if max_batches is None else int(max_batches),
        )
    ]


def _classifier_module(
    config: dict[str, Any], net: torch.nn.Module, contract: dict[str, Any], spec: dict[str, Any]
):  # type: ignore[no-untyped-def]
    from walkintent.tasks import IntentClassifier

    return IntentClassifier(net, contract=contract, model_spec=spec, **config["optim"])


def _fit_classifier(
    config: dict[str, Any],
    data_dir: str | Path | None,
    run_dir: Path,
    resume: bool,
    progress: bool,
    callbacks: Sequence[L.Callback],
) -> dict[str, Any]:
    dm = build_datamodule(config, data_dir)
    spec = model_spec(config)
    module = _classifier_module(config, build_net(spec), preprocessing_contract(config, dm), spec)
    return _train_classifier_stage(
        config, module, dm, run_dir, resume, progress, callbacks, data_dir
    )


def _fit_segmentation_then_classifier(
    config: dict[str, Any],
    data_dir: str | Path | None,
    run_dir: Path,
    resume: bool,
    progress: bool,
    callbacks: Sequence[L.Callback],
) -> dict[str, Any]:
    from walkintent.tasks import EncoderClassifier, LegSegmenter

    seg_cfg = config["segmentation"]
    seg_dir = run_dir / SEGMENTATION_STAGE
    seg_metrics_file = seg_dir / "metrics.json"
    if resume and seg_metrics_file.is_file():  # stage 1 finished before the interruption
        seg_summary = yaml.safe_load(seg_metrics_file.read_text())
    else:
        seg_dm = build_datamodule(
            config, data_dir, masks=seg_cfg["masks"], batch_size=seg_cfg["batch_size"]
        )
        unet_spec = {"name": "unet", **(seg_cfg.get("options") or {})}
        segmenter = LegSegmenter(
            build_net(unet_spec),
            lr=float(seg_cfg["lr"]),
            model_spec=unet_spec,
            contract=preprocessing_contract(config, seg_dm),
        )
        seg = _train_stage(
            config,
            segmenter,
            seg_dm,
            seg_dir,
            monitor="val/loss",
            mode="min",
            max_epochs=int(seg_cfg["max_epochs"]),
            resume=resume,
            progress=progress,
            extra_callbacks=callbacks,
        )
        _plots(seg_dir, (("train/dice", "val/dice"), ("train/loss", "val/loss")), None)
        seg_summary = {
            "val": seg.val,
            "test": seg.test,
            "train_time_s": seg.train_time_s,
            "best_checkpoint": str(seg.best_checkpoint),
            "masks": seg_cfg["masks"],
        }
        atomic.write_json(seg_metrics_file, seg_summary)

    dm = build_datamodule(config, data_dir)
    options = dict(config["model"].get("options") or {})
    module = EncoderClassifier.from_segmenter(
        seg_summary["best_checkpoint"],
        model_options=options,
        contract=preprocessing_contract(config, dm),
        **config["optim"],
    )
    summary = _train_classifier_stage(
        config, module, dm, run_dir, resume, progress, callbacks, data_dir
    )
    return {**summary, "segmentation": seg_summary}


# --------------------------------------------------------------------------- test


def load_run_config(run_dir: str | Path) -> dict[str, Any]:
    path = Path(run_dir) / "config.yaml"
    if not path.is_file():
        raise ConfigError(f"{run_dir}: not a run folder (no config.yaml)")
    return yaml.safe_load(path.read_text())


def load_classifier(run_dir: str | Path):  # type: ignore[no-untyped-def]
    """The best classifier of a run, rebuilt from its config and checkpoint (weights_only)."""
    from walkintent.tasks import IntentClassifier

    run_dir = Path(run_dir)
    metrics_file = run_dir / "metrics.json"
    if not metrics_file.is_file():
        raise ConfigError(f"{run_dir}: the run has not finished (no metrics.json)")
    metrics = yaml.safe_load(metrics_file.read_text())
    best = Path(metrics["best_checkpoint"])
    if not best.is_file():
        raise ConfigError(f"{best}: best checkpoint is missing")
    checkpoint = torch.load(best, map_location="cpu", weights_only=True)
    hparams = dict(checkpoint["hyper_parameters"])
    spec = dict(hparams["model_spec"])
    spec.pop("unet_weights", None)
    spec["weights"] = "none"  # the checkpoint holds every weight
    module = IntentClassifier(build_net(spec), **hparams)
    module.load_state_dict(checkpoint["state_dict"])
    return module.eval()


def evaluate_run(
    run_dir: str | Path, *, data_dir: str | Path | None = None, progress: bool = True
) -> dict[str, Any]:
    """Re-evaluate a run's best checkpoint on the test split; returns the test figures."""
    config = load_run_config(run_dir)
    module = load_classifier(run_dir)
    dm = build_datamodule(config, data_dir)
    trainer = L.Trainer(
        accelerator=config["trainer"].get("accelerator", "auto"),
        devices=1,
        logger=False,
        enable_progress_bar=progress,
        enable_model_summary=False,
    )
    trainer.test(module, datamodule=dm, verbose=False)
    result = dict(module.last_results["test"])
    return result


# --------------------------------------------------------------------------- export


def export_run(
    run_dir: str | Path, *, formats: Sequence[str] = ("torchscript", "export", "onnx")
) -> dict[str, Any]:
    """Export a finished run's best network (what the ExportCallback does at the end of fit)."""
    from walkintent.export import export_model

    run_dir = Path(run_dir)
    module = load_classifier(run_dir)
    contract = dict(module.hparams.get("contract") or {})
    size = int(contract.get("image_size", 224))
    example = torch.rand(2, 3, size, size, generator=torch.Generator().manual_seed(0))
    return export_model(module.net, example, run_dir, contract, formats=tuple(formats))
