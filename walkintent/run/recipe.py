"""From a validated config to the objects of a run: data, network, LightningModule, callbacks.

One place builds them, so ``fit``, ``test``, ``focus``, ``simulate-trials`` and the study build the
same things from the same config. Each builder receives the typed
:class:`~walkintent.config.ExperimentConfig`, or only the section it reads, and each section maps
straight onto its constructor: the ``data`` section is ``WalkIntentDataModule``'s arguments,
``optim`` the classifier's, ``trainer`` Lightning's. The preprocessing contract that
checkpoints and exports carry is built here once per dataset and passed on. The way back is here
too: a run's classifier from its best checkpoint (:func:`load_classifier`), and approach 4's
``temporal.init_from`` (:func:`init_from_checkpoint`).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import lightning as L
import torch
from lightning.pytorch.callbacks import (
    LearningRateMonitor,
    ModelCheckpoint,
    RichProgressBar,
    Timer,
)

from walkintent import __version__
from walkintent.callbacks.export import ExportCallback
from walkintent.callbacks.focus import FocusCallback
from walkintent.callbacks.precise_bn import PreciseBatchNorm
from walkintent.config import (
    CallbacksConfig,
    ExperimentConfig,
    ExportConfig,
    SegmentationConfig,
    SplitConfig,
    TemporalConfig,
    TrainerConfig,
)
from walkintent.data.api import load_recordings, resolve_split
from walkintent.data.clip_datamodule import ClipDataModule
from walkintent.data.datamodule import WalkIntentDataModule
from walkintent.data.format import Recordings
from walkintent.data.schema import CLASSES
from walkintent.data.splits import Split
from walkintent.errors import ConfigError
from walkintent.export.contract import NORMALISATION
from walkintent.kinematics.clips import KinematicClipDataModule, stream_info
from walkintent.models import get_model
from walkintent.models.temporal import load_encoder
from walkintent.run.folder import RunFolder
from walkintent.synthetic import generate_default_dataset
from walkintent.tasks import (
    EncoderClassifier,
    IntentClassifier,
    LegSegmenter,
    TemporalClassifier,
)

# --------------------------------------------------------------------------- data


def open_recordings(data_dir: str | Path | None, *, progress: bool = True) -> Recordings:
    """The dataset at ``data_dir``, or the synthetic default (generated on first use)."""
    return load_recordings(data_dir, progress=progress, generate=generate_default_dataset)


def config_split(split: SplitConfig, recordings: Recordings) -> Split:
    """The split the ``split`` section asks for, checked against the dataset's participants.

    All None is the paper's split; ``split.val``/``split.test`` without ``split.train`` means
    "train on everyone else".
    """
    train, val, test = split.train, split.val, split.test
    if train is None:
        as_text = [None if v is None else ",".join(map(str, v)) for v in (val, test)]
        return resolve_split(recordings, val=as_text[0], test=as_text[1])
    chosen = Split.from_dict({"train": train, "val": val, "test": test, "name": "config"})
    chosen.check(recordings.participant_ids())
    return chosen


def resolve_data(split: SplitConfig, data_dir: str | Path | None) -> tuple[Path, Split]:
    """The dataset folder (the synthetic default when None) and the ``split`` section's split."""
    recordings = open_recordings(data_dir)
    return recordings.root, config_split(split, recordings)


def build_datamodule(
    config: ExperimentConfig,
    data_dir: str | Path | None,
    *,
    masks: str | None = None,
    batch_size: int | None = None,
    recordings: Recordings | None = None,
) -> WalkIntentDataModule:
    """The DataModule a config asks for (``masks`` for approach 3's segmentation stage; the
    whole-trial clips of :class:`~walkintent.data.clip_datamodule.ClipDataModule` for approach
    4)."""
    recordings = recordings or open_recordings(data_dir)
    data = dataclasses.asdict(config.data)
    if batch_size is not None:
        data["batch_size"] = batch_size
    extra: dict[str, Any] = {} if masks is None else {"masks": masks}
    module_class: type[WalkIntentDataModule] = WalkIntentDataModule
    temporal = config.temporal
    if config.approach == 4 and temporal is not None and masks is None:
        module_class = ClipDataModule
        extra.update(clip_options(temporal))
        if kinematic_inputs(config):
            module_class = KinematicClipDataModule
            extra.update(
                kinematics=temporal.kinematics,
                odometry=temporal.odometry,
                pelvis=temporal.pelvis,
                mirror=temporal.mirror,
            )
            data["augment"] = False  # features are measurements: no image augmentation
    return module_class(
        data_dir=str(recordings.root),
        split=config_split(config.split, recordings),
        seed=int(config.seed),
        **data,
        **extra,
    )


def kinematic_inputs(config: ExperimentConfig) -> bool:
    """Whether the config is approach 4 decoding a kinematic stream (no window encoder)."""
    return (
        config.approach == 4
        and config.temporal is not None
        and config.temporal.inputs == "kinematics"
    )


def clip_warmup(temporal: TemporalConfig) -> int:
    """Approach 4's warm-up windows per clip: ``temporal.warmup``, else the TCN's receptive field
    minus one, or 8 for the GRU (its state needs some history; it sees all of it)."""
    if temporal.warmup is not None:
        return int(temporal.warmup)
    if temporal.head == "tcn":
        return (temporal.kernel - 1) * (2**temporal.layers - 1)
    return 8


def clip_options(temporal: TemporalConfig) -> dict[str, Any]:
    """The ``temporal`` keys that describe approach 4's clips, as ClipDataModule arguments."""
    warmup = clip_warmup(temporal)
    if warmup >= temporal.clip_len or warmup >= temporal.eval_clip_len:
        raise ConfigError(
            f"temporal.clip_len ({temporal.clip_len}) and temporal.eval_clip_len "
            f"({temporal.eval_clip_len}) must exceed the warm-up ({warmup} windows: the "
            "head's receptive field - 1); lengthen them or set temporal.warmup"
        )
    return {
        "clip_len": temporal.clip_len,
        "clip_stride": temporal.clip_stride,
        "eval_clip_len": temporal.eval_clip_len,
        "label_source": temporal.label_source,
        "anticipation_s": temporal.anticipation_s,
        "balanced": temporal.balanced,
        "warmup": warmup,
    }


def preprocessing_contract(config: ExperimentConfig, dm: WalkIntentDataModule) -> dict[str, Any]:
    """What an exported model expects as input, so the walker can rebuild it exactly."""
    info = dm.recordings.info
    data = config.data
    return {
        "input_form": data.input_form,
        "crop": data.crop,
        "crop_roi": list(info.crop_roi),
        "frame_size": [info.camera.width, info.camera.height],
        "image_size": data.image_size,
        "window": dm.params.window,
        "fps": dm.params.target_fps,
        "camera_fps": info.camera.fps,
        "normalisation": NORMALISATION,
        "classes": list(CLASSES),
        "model": config.model.name,
        "approach": config.approach,
        **_temporal_contract(config),
        **_kinematic_contract(config, dm),
        "walkintent_version": __version__,
        # the run's split and dataset travel with the model (simulate-trials needs no --test)
        "split": {part: list(dm.split.ids(part)) for part in ("train", "val", "test")},
        "dataset": {"name": info.name, "fingerprint": dm.recordings.fingerprint()},
    }


def _kinematic_contract(config: ExperimentConfig, dm: WalkIntentDataModule) -> dict[str, Any]:
    """What a kinematic decoder's input is: the stream's source and its feature names."""
    temporal = config.temporal
    if not kinematic_inputs(config) or temporal is None:
        return {}
    dm.num_features()  # type: ignore[attr-defined]  # reads a trial: the names are known
    return dict(stream_info(dm.feature_names, temporal.kinematics, temporal.odometry,
                            temporal.pelvis))  # fmt: skip


def _temporal_contract(config: ExperimentConfig) -> dict[str, Any]:
    """What approach 4's decisions mean: the label source and the anticipation horizon."""
    temporal = config.temporal
    if config.approach != 4 or temporal is None:
        return {}
    return {
        "temporal_head": temporal.head,
        "label_source": temporal.label_source,
        "anticipation_s": temporal.anticipation_s,
    }


# --------------------------------------------------------------------------- networks


def model_spec(config: ExperimentConfig, num_features: int | None = None) -> dict[str, Any]:
    """The registry call that builds the config's network (kept in checkpoints); approach 4's
    is the ``temporal_decoder`` around the config's backbone, or the ``kinematic_decoder`` over
    ``num_features`` features per tick (``temporal.inputs: kinematics``)."""
    model, temporal = config.model, config.temporal
    if config.approach == 4 and temporal is not None:
        head = {
            "head": temporal.head,
            "hidden": temporal.hidden,
            "layers": temporal.layers,
            "kernel": temporal.kernel,
            "dropout": temporal.dropout,
            "tbptt_steps": temporal.tbptt_steps,
        }
        if kinematic_inputs(config):
            return {
                "name": "kinematic_decoder",
                "num_features": num_features,
                "min_valid": temporal.min_valid,
                **head,
            }
        return {
            "name": "temporal_decoder",
            "backbone": model.name,
            "weights": model.weights,
            "backbone_options": dict(model.options),
            **head,
        }
    return {"name": model.name, "weights": model.weights, **model.options}


def build_net(spec: dict[str, Any]) -> torch.nn.Module:
    options = dict(spec)
    return get_model(options.pop("name"), **options)


# --------------------------------------------------------------------------- LightningModules


def classifier_module(config: ExperimentConfig, contract: dict[str, Any]) -> IntentClassifier:
    """Approaches 1 and 2: the config's network in the paper's classification recipe."""
    spec = model_spec(config)
    optim = dataclasses.asdict(config.optim)
    return IntentClassifier(build_net(spec), contract=contract, model_spec=spec, **optim)


def temporal_module(
    config: ExperimentConfig, contract: dict[str, Any], dm: WalkIntentDataModule | None = None
) -> TemporalClassifier:
    """Approach 4: the temporal decoder in the paper's optimiser recipe, its encoder initialised
    from ``temporal.init_from`` (an approach-1/2 run) when given; a kinematic decoder takes its
    feature count and standardisation from ``dm``'s training split."""
    temporal = config.temporal
    if temporal is None:
        raise ConfigError("approach 4's temporal decoder needs the config's temporal section")
    if kinematic_inputs(config):
        if dm is None:
            raise ConfigError("a kinematic decoder needs its DataModule (feature statistics)")
        spec = model_spec(config, dm.num_features())  # type: ignore[attr-defined]
        net = build_net(spec)
        net.set_normalisation(*dm.feature_stats())  # type: ignore[attr-defined,operator]
    else:
        spec = model_spec(config)
        net = build_net(spec)
    if temporal.init_from:
        source = init_from_checkpoint(temporal.init_from)
        spec["encoder_from"] = str(load_encoder(net, source))
    return TemporalClassifier(
        net,
        loss=temporal.loss,
        anticipation_ramp_s=temporal.anticipation_ramp_s,
        forgive=temporal.forgive,
        swap_weight=temporal.swap_weight,
        contract=contract,
        model_spec=spec,
        **dataclasses.asdict(config.optim),
    )


def unet_spec(segmentation: SegmentationConfig) -> dict[str, Any]:
    return {"name": "unet", **segmentation.options}


def segmenter_module(segmentation: SegmentationConfig, contract: dict[str, Any]) -> LegSegmenter:
    """Approach 3, stage 1: the UNET that learns the legs."""
    spec = unet_spec(segmentation)
    return LegSegmenter(build_net(spec), lr=segmentation.lr, model_spec=spec, contract=contract)


def encoder_module(
    config: ExperimentConfig, contract: dict[str, Any], segmenter_checkpoint: str | Path
) -> EncoderClassifier:
    """Approach 3, stage 2: the trained UNET's encoder classifies."""
    return EncoderClassifier.from_segmenter(
        segmenter_checkpoint,
        model_options=dict(config.model.options),
        contract=contract,
        **dataclasses.asdict(config.optim),
    )


# --------------------------------------------------------------------------- a run's network


def init_from_checkpoint(source: str | Path) -> Path:
    """``temporal.init_from``: a checkpoint file, or the best checkpoint of a run folder."""
    path = Path(source)
    if path.is_dir():
        return RunFolder(path).best_checkpoint()
    if not path.is_file():
        raise ConfigError(f"{path}: temporal.init_from is not a run folder or a checkpoint file")
    return path


def load_classifier(run: RunFolder) -> IntentClassifier:
    """A run's best classifier, rebuilt from its checkpoint (``weights_only=True``)."""
    checkpoint = torch.load(run.best_checkpoint(), map_location="cpu", weights_only=True)
    hparams = dict(checkpoint["hyper_parameters"])
    spec = dict(hparams["model_spec"])
    spec.pop("unet_weights", None)
    spec.pop("encoder_from", None)  # a record of where approach 4's encoder started
    spec["weights"] = "none"  # the checkpoint holds every weight
    temporal = spec["name"] in ("temporal_decoder", "kinematic_decoder")
    task = TemporalClassifier if temporal else IntentClassifier
    module = task(build_net(spec), **hparams)
    module.load_state_dict(checkpoint["state_dict"])
    return module.eval()


# --------------------------------------------------------------------------- callbacks


def stage_callbacks(
    section: CallbacksConfig,
    stage_dir: Path,
    *,
    monitor: str,
    mode: str,
    progress: bool,
    export: ExportConfig | None = None,
) -> list[L.Callback]:
    """The callbacks of one training stage: best and last checkpoints, LR monitor, timer,
    precise BN, the progress bar and, for classifiers, the export."""
    callbacks: list[L.Callback] = [
        ModelCheckpoint(
            dirpath=RunFolder(stage_dir).checkpoints_dir,
            filename="best-{epoch:03d}",
            monitor=monitor,
            mode=mode,
            auto_insert_metric_name=False,
        ),
        # Lightning 2.6's save_last only refreshes last.ckpt when a best checkpoint is saved;
        # a monitor-less checkpoint keeps the latest epoch, which --resume needs.
        ModelCheckpoint(
            dirpath=RunFolder(stage_dir).checkpoints_dir,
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
    precise_bn = section.precise_bn_batches
    if precise_bn > 0:
        callbacks.append(PreciseBatchNorm(precise_bn))
    if progress:
        callbacks.append(RichProgressBar())
    if export is not None:
        callbacks.append(
            ExportCallback(
                stage_dir,
                formats=list(export.formats),
                int8_calibration=export.int8_calibration,
                int8_tolerance=export.int8_tolerance,
            )
        )
    return callbacks


def focus_callbacks(
    config: ExperimentConfig, data_dir: str | Path | None, recordings: Recordings | None = None
) -> list[L.Callback]:
    """A :class:`~walkintent.callbacks.focus.FocusCallback` on the validation windows with
    masks when ``focus.every_n_epochs`` > 0 (the classifier's own batches carry no masks)."""
    focus = config.focus
    if focus.every_n_epochs <= 0:
        return []
    masked = build_datamodule(config, data_dir, masks=focus.masks, recordings=recordings)
    return [
        FocusCallback(
            focus.every_n_epochs,
            dataloader=masked.val_dataloader(),
            threshold=focus.threshold,
            max_batches=focus.max_batches,
        )
    ]


#: Trainer arguments that only make sense while training.
TRAINING_ONLY_KEYS = ("max_epochs", "limit_train_batches", "log_every_n_steps")


def trainer_options(trainer: TrainerConfig, *, training: bool) -> dict[str, Any]:
    """The ``trainer`` section as ``lightning.Trainer`` arguments (no max_epochs: each stage
    has its own)."""
    options = dataclasses.asdict(trainer)
    options.pop("max_epochs")
    if not training:
        for key in TRAINING_ONLY_KEYS:
            options.pop(key, None)
    return options


__all__: Sequence[str] = [
    "build_datamodule",
    "build_net",
    "init_from_checkpoint",
    "load_classifier",
    "classifier_module",
    "clip_options",
    "clip_warmup",
    "config_split",
    "encoder_module",
    "focus_callbacks",
    "model_spec",
    "open_recordings",
    "preprocessing_contract",
    "resolve_data",
    "segmenter_module",
    "stage_callbacks",
    "temporal_module",
    "kinematic_inputs",
    "trainer_options",
    "unet_spec",
]
