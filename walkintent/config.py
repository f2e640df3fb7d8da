"""The experiment config: one typed schema, YAML files, presets and dotted overrides.

Each section is a dataclass with its defaults, types and ranges (OmegaConf structured configs,
the habit of the Lightning/Hydra ecosystem). A config is built in one place, :func:`resolve`:
the schema, then the YAML file and the ``extends:`` chain it names, then the chosen preset,
then the ``--set key=value`` overrides, so the command line always wins. Every value is
checked against its field as it is merged, so a wrong type, an unknown key or a value out of
range is one :class:`~walkintent.errors.ConfigError` naming the dotted key.

Values of ``--set`` are YAML scalars read with OmegaConf's loader, which (unlike PyYAML's YAML
1.1) reads ``1e-3`` as the float 0.001; ``none``/``null`` is None. The result is a plain nested
``dict`` of correctly typed values (what the run folder saves as ``config.yaml``); its sections
map straight onto constructor arguments (``WalkIntentDataModule(**config["data"])``,
``IntentClassifier(net, **config["optim"])``, ``lightning.Trainer(**config["trainer"])``).

The shipped configs live inside the package (``walkintent/configs``, read with
:mod:`importlib.resources`); a user's own YAML file can ``extends:`` any of them by name.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml
from omegaconf import DictConfig, OmegaConf
from omegaconf.errors import OmegaConfBaseException

from walkintent.errors import ConfigError
from walkintent.ids import parse_ids
from walkintent.image_size import DEFAULT_IMAGE_SIZE, check_image_size
from walkintent.resources import config_dir, config_names
from walkintent.timing import (
    BASE_TARGET_FPS,
    DEFAULT_BRIDGE_TICKS,
    check_bridge_ticks,
    check_tolerance,
)
from walkintent.vocab import (
    ANTICIPATION_FORGIVE,
    EXPORT_FORMATS,
    INPUT_FORMS,
    INT8_FORMAT,
    KINEMATIC_SOURCES,
    LABEL_SOURCES,
    MASK_REJECTION_RULES,
    MASK_SOURCES,
    RULES,
    TEMPORAL_HEADS,
    TEMPORAL_INPUTS,
    TEMPORAL_LOSSES,
)
from walkintent.yaml_errors import yaml_problem

# --------------------------------------------------------------------------- the schema


@dataclass
class SplitConfig:
    """Participant ids; all None = the paper's split. val/test without train: train on the rest."""

    train: list[int] | None = None
    val: list[int] | None = None
    test: list[int] | None = None


@dataclass
class DataConfig:
    """The windows the network sees (``WalkIntentDataModule``'s arguments)."""

    input_form: str = "dif"  # dif (last - first of 4 frames) or add (sum of the 4)
    crop: bool = False  # crop to the dataset's ROI before resizing
    # model resolution (resize preserving aspect, centred padding), >= MIN_IMAGE_SIZE (16)
    image_size: int = DEFAULT_IMAGE_SIZE
    batch_size: int = 64
    num_workers: int = 2
    augment: bool = True  # brightness/contrast, shift, zoom, Gaussian blur
    cache_dir: str | None = None  # prepared-frame cache; None = $WALKINTENT_HOME/prepared
    # format-1.1 trials (per-frame timestamps): how far from a 1/15 s tick a frame may be and
    # still be taken for it; None = one camera frame period (docs/data-format.md)
    timestamp_tolerance_s: float | None = None
    # format-1.1 trials: gaps of at most this many 15 Hz ticks are bridged (filled with the
    # nearest frames) by sequences and windows; longer ones split them
    bridge_ticks: int = DEFAULT_BRIDGE_TICKS
    # a split in which a class has no sequence is an error unless this is true
    allow_missing_classes: bool = False
    # segmentation set (masks): a rejected mask frame removes its whole sequence (the paper's
    # counts) or only the windows that contain it
    mask_rejection: str = "sequence"

    def __post_init__(self) -> None:
        _choice("data.input_form", self.input_form, INPUT_FORMS)
        _choice("data.mask_rejection", self.mask_rejection, MASK_REJECTION_RULES)
        if self.timestamp_tolerance_s is not None:
            try:
                check_tolerance(self.timestamp_tolerance_s, BASE_TARGET_FPS)
            except ConfigError as exc:
                raise ConfigError(f"data.timestamp_tolerance_s: {exc}") from None
        try:
            check_bridge_ticks(self.bridge_ticks)
        except ConfigError as exc:
            raise ConfigError(f"data.bridge_ticks: {exc}") from None
        check_image_size(self.image_size, "data.image_size")
        _at_least("data.batch_size", self.batch_size, 1)
        _at_least("data.num_workers", self.num_workers, 0)


@dataclass
class ModelConfig:
    """A registered network (``walkintent.models.get_model(name, weights=…, **options)``)."""

    name: str = "resnet50_ca"
    weights: str | None = "none"  # none, imagenet (torchvision's cache) or a local file
    options: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if not self.name:
            raise ConfigError("model.name must name a registered model")
        if self.weights is None:
            self.weights = "none"


@dataclass
class OptimConfig:
    """SGD with Nesterov momentum; the LR halves on a plateau of the training loss."""

    lr: float = 1.0e-3
    momentum: float = 0.9
    nesterov: bool = True
    weight_decay: float = 0.0
    lr_factor: float = 0.5
    lr_patience: int = 4  # epochs without improvement, in Keras' meaning (cut on the 4th)
    min_lr: float = 1.0e-4

    def __post_init__(self) -> None:
        _positive("optim.lr", self.lr)
        _between("optim.momentum", self.momentum, 0.0, 1.0, high_open=True)
        _at_least("optim.weight_decay", self.weight_decay, 0.0)
        _between("optim.lr_factor", self.lr_factor, 0.0, 1.0, low_open=True, high_open=True)
        _at_least("optim.lr_patience", self.lr_patience, 0)
        _at_least("optim.min_lr", self.min_lr, 0.0)


@dataclass
class TrainerConfig:
    """``lightning.Trainer`` arguments (DDP, multi-node: ``strategy``, ``num_nodes``)."""

    max_epochs: int = 100
    accelerator: str = "auto"
    devices: Any = "auto"  # "auto", a count, or a list of device ids
    num_nodes: int = 1
    strategy: str = "auto"
    precision: str = "32-true"
    deterministic: bool = True
    log_every_n_steps: int = 10
    limit_train_batches: float | None = None  # None = all; < 1 a fraction, >= 1 a count
    limit_val_batches: float | None = None
    gradient_clip_val: float | None = None
    accumulate_grad_batches: int = 1

    def __post_init__(self) -> None:
        _at_least("trainer.max_epochs", self.max_epochs, 1)
        _at_least("trainer.num_nodes", self.num_nodes, 1)
        _at_least("trainer.log_every_n_steps", self.log_every_n_steps, 1)
        _at_least("trainer.accumulate_grad_batches", self.accumulate_grad_batches, 1)
        for key in ("limit_train_batches", "limit_val_batches"):
            setattr(self, key, _batch_limit(f"trainer.{key}", getattr(self, key)))
        if self.gradient_clip_val is not None:
            _at_least("trainer.gradient_clip_val", self.gradient_clip_val, 0.0)
        self.devices = _devices(self.devices)


@dataclass
class CallbacksConfig:
    precise_bn_batches: int = 20  # BatchNorm statistics re-estimated before validation (0 = off)

    def __post_init__(self) -> None:
        _at_least("callbacks.precise_bn_batches", self.precise_bn_batches, 0)


@dataclass
class FocusConfig:
    """Grad-CAM focus against the person's masks (``walkintent focus``, and during fit)."""

    masks: str = "depth"  # depth (any recording) or silhouette (synthetic data only)
    threshold: float = 0.5  # heatmap binarisation threshold, of its per-image maximum
    every_n_epochs: int = 0  # > 0: log val/focus_dice and val/focus_iou every N epochs
    max_batches: int | None = 10  # validation batches per evaluation during fit (None = all)

    def __post_init__(self) -> None:
        _choice("focus.masks", self.masks, MASK_SOURCES)
        _between("focus.threshold", self.threshold, 0.0, 1.0)
        _at_least("focus.every_n_epochs", self.every_n_epochs, 0)
        if self.max_batches is not None:
            _at_least("focus.max_batches", self.max_batches, 1)


@dataclass
class ExportConfig:
    formats: list[str] = field(default_factory=lambda: list(EXPORT_FORMATS))  # or onnx-int8
    int8_calibration: int = 256  # class-balanced training windows calibrating onnx-int8
    int8_tolerance: float = 0.5  # largest test accuracy / F1 drop of onnx-int8, points

    def __post_init__(self) -> None:
        for name in self.formats:
            _choice("export.formats", name, (*EXPORT_FORMATS, INT8_FORMAT))
        _at_least("export.int8_calibration", self.int8_calibration, 1)
        _at_least("export.int8_tolerance", self.int8_tolerance, 0.0)


@dataclass
class SegmentationConfig:
    """Approach 3, stage 1: the UNET that learns the legs (Adam, BCE, best by val loss)."""

    masks: str = "depth"
    lr: float = 1.0e-4
    batch_size: int = 16
    max_epochs: int = 30
    options: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        _choice("segmentation.masks", self.masks, MASK_SOURCES)
        _positive("segmentation.lr", self.lr)
        _at_least("segmentation.batch_size", self.batch_size, 1)
        _at_least("segmentation.max_epochs", self.max_epochs, 1)


@dataclass
class FilterConfig:
    """The probabilistic online filter's parameters, declared and checked here only: the filter
    (:mod:`walkintent.online.filter`, whose ``FilterParams`` is this class) reads them, and
    ``--set online.filter.<name>=…`` sets them. The equations are in that module's doc."""

    dwell_s: float = 2.0  # expected time in one action, s: the duration prior
    rate_hz: float = 15.0  # decision rate, Hz (the contract's 15 Hz)
    emission_floor: float = 0.1  # uniform weight ε mixed into each window's likelihood
    class_prior: list[float] | None = None  # the training set's class prior (None: uniform)
    switch_threshold: float = 0.0  # hysteresis: posterior a new class needs (0 = argmax)
    # impossible direct changes (previous class, next class); None: turn right <-> turn left
    forbidden: list[list[int]] | None = None
    num_classes: int = 4

    def __post_init__(self) -> None:
        _finite_positive("online.filter.dwell_s", self.dwell_s)
        _finite_positive("online.filter.rate_hz", self.rate_hz)
        if self.dwell_s * self.rate_hz <= 1:
            raise ConfigError(
                "online.filter.dwell_s must last more than one window (1 / rate_hz = "
                f"{1 / self.rate_hz:g} s), got {self.dwell_s!r}"
            )
        _between("online.filter.emission_floor", self.emission_floor, 0.0, 1.0, low_open=True)
        _between("online.filter.switch_threshold", self.switch_threshold, 0.0, 1.0, high_open=True)
        if isinstance(self.num_classes, bool) or not isinstance(self.num_classes, int):
            raise ConfigError(
                f"online.filter.num_classes must be an integer, got {self.num_classes!r}"
            )
        _at_least("online.filter.num_classes", self.num_classes, 2)
        k = self.num_classes
        if self.class_prior is not None:
            try:
                prior = [float(v) for v in self.class_prior]
            except (TypeError, ValueError):
                prior = []
            if len(prior) != k or not all(math.isfinite(v) and v > 0 for v in prior):
                raise ConfigError(
                    f"online.filter.class_prior must be {k} positive numbers, got "
                    f"{self.class_prior!r}"
                )
            self.class_prior = prior
        if self.forbidden is not None:
            self.forbidden = _pairs("online.filter.forbidden", self.forbidden, k)


@dataclass
class OnlineConfig:
    """The decision rules of ``simulate-trials`` and ``stream`` (their ``--rule`` picks one, and
    ``--set online.…=…`` sets these): the rule, the paper rule's parameters, the filter's."""

    rule: str = "paper"  # a registered rule: paper, filter, none (walkintent.vocab.RULES)
    min_duration_s: float = 2.0  # the paper rule's lock after an accepted change
    # the paper rule's impossible direct changes (accepted, proposed); None: turn right <->
    # turn left, or none at all where a stream's --min-duration 0 turns the rule off
    forbidden: list[list[int]] | None = None
    filter: FilterConfig = field(default_factory=FilterConfig)

    def __post_init__(self) -> None:
        _choice("online.rule", self.rule, RULES)
        _at_least("online.min_duration_s", self.min_duration_s, 0.0)
        if self.forbidden is not None:
            self.forbidden = _pairs("online.forbidden", self.forbidden)


@dataclass
class TemporalConfig:
    """Approach 4: a per-window encoder (``model.name``) and a causal head over whole-trial clips.

    Clips are ``clip_len`` consecutive 15 Hz windows of a whole train/val trial, started every
    ``clip_stride`` windows; the first ``warmup`` windows of a clip that does not start at the
    trial's beginning give the head its context and carry no loss (None: the TCN's receptive
    field minus one, or 8 windows for the GRU).
    """

    head: str = "tcn"  # tcn (causal dilated convolution) or gru (carries its state)
    hidden: int = 128
    layers: int = 3  # tcn: dilations 1, 2, 4 ...; gru: stacked layers
    kernel: int = 3  # tcn only
    dropout: float = 0.1
    clip_len: int = 24
    clip_stride: int = 8
    eval_clip_len: int = 96  # val/test clips cover each trial once
    warmup: int | None = None
    tbptt_steps: int = 8  # gru: back-propagate through at most this many steps
    label_source: str = "joy_snapped"  # joy_snapped, vel, later (of JOY and VEL), onsets
    anticipation_s: float = 0.0  # label each window with the class this many seconds ahead
    balanced: bool = True  # class-balanced clip sampling (stop dominates whole trials)
    loss: str = "ce"  # ce, or anticipation (a wrong class costs more as the action goes on)
    anticipation_ramp_s: float = 0.64  # anticipation loss: full weight this long after a change
    forgive: str = "all"  # anticipation loss: the ramp forgives all wrong classes or the previous
    swap_weight: float = 0.0  # extra cost of the opposite turn on a turn's windows (0: none)
    init_from: str | None = None  # an approach 1/2 run folder or checkpoint for the encoder
    inputs: str = (
        "frames"  # frames (window encoder + head) or kinematics (no CNN: docs/training.md)
    )
    kinematics: str = "depth"  # inputs kinematics: depth (measured) or truth (synthetic only)
    odometry: bool = False  # inputs kinematics: add the walker's wheel speed and yaw rate
    pelvis: bool = False  # kinematics truth only: add the pelvis (the kinematic ceiling's input)
    # inputs kinematics: a tick with less than this share of its features valid answers "no
    # measurement" (uniform), so a rule keeps its decision through a depth outage (0: never)
    min_valid: float = 0.0
    # inputs kinematics: the share of training clips given as their left/right mirror (turn
    # right <-> turn left; walkintent.kinematics.mirror), 0 = none
    mirror: float = 0.0

    def __post_init__(self) -> None:
        _choice("temporal.inputs", self.inputs, TEMPORAL_INPUTS)
        _choice("temporal.kinematics", self.kinematics, KINEMATIC_SOURCES)
        if self.pelvis and self.kinematics != "truth":
            raise ConfigError(
                "temporal.pelvis: the pelvis exists only in the generator's truth "
                "(temporal.kinematics: truth)"
            )
        if self.inputs == "kinematics" and self.init_from:
            raise ConfigError(
                "temporal.init_from initialises the window encoder; a "
                "kinematics-only decoder (temporal.inputs: kinematics) has none "
                "(for the window encoder: --preset quick-frames, or --set "
                "temporal.inputs=frames)"
            )
        _choice("temporal.head", self.head, TEMPORAL_HEADS)
        _choice("temporal.label_source", self.label_source, LABEL_SOURCES)
        _choice("temporal.loss", self.loss, TEMPORAL_LOSSES)
        _choice("temporal.forgive", self.forgive, ANTICIPATION_FORGIVE)
        _at_least("temporal.hidden", self.hidden, 1)
        _at_least("temporal.layers", self.layers, 1)
        _at_least("temporal.kernel", self.kernel, 2)
        _between("temporal.dropout", self.dropout, 0.0, 1.0, high_open=True)
        _at_least("temporal.clip_len", self.clip_len, 2)
        _at_least("temporal.clip_stride", self.clip_stride, 1)
        _at_least("temporal.eval_clip_len", self.eval_clip_len, 2)
        _at_least("temporal.tbptt_steps", self.tbptt_steps, 1)
        _at_least("temporal.anticipation_s", self.anticipation_s, 0.0)
        _positive("temporal.anticipation_ramp_s", self.anticipation_ramp_s)
        _at_least("temporal.swap_weight", self.swap_weight, 0.0)
        _between("temporal.min_valid", self.min_valid, 0.0, 1.0)
        _between("temporal.mirror", self.mirror, 0.0, 1.0)
        if self.mirror > 0 and self.inputs != "kinematics":
            raise ConfigError(
                "temporal.mirror mirrors kinematic features; the window encoder's images have "
                "no mirror (temporal.inputs: frames): set temporal.mirror=0"
            )
        if self.warmup is not None:
            _at_least("temporal.warmup", self.warmup, 0)
            for key in ("clip_len", "eval_clip_len"):
                if self.warmup >= getattr(self, key):
                    raise ConfigError(
                        f"temporal.warmup ({self.warmup}) must be below "
                        f"temporal.{key} ({getattr(self, key)})"
                    )


@dataclass
class ExperimentConfig:
    """One run of one approach: every section, typed."""

    approach: int = 2
    name: str = "run"
    seed: int = 0
    preset: str | None = None
    split: SplitConfig = field(default_factory=SplitConfig)
    data: DataConfig = field(default_factory=DataConfig)
    model: ModelConfig = field(default_factory=ModelConfig)
    optim: OptimConfig = field(default_factory=OptimConfig)
    trainer: TrainerConfig = field(default_factory=TrainerConfig)
    callbacks: CallbacksConfig = field(default_factory=CallbacksConfig)
    focus: FocusConfig = field(default_factory=FocusConfig)
    export: ExportConfig = field(default_factory=ExportConfig)
    online: OnlineConfig = field(default_factory=OnlineConfig)
    segmentation: SegmentationConfig | None = None  # approach 3 only
    temporal: TemporalConfig | None = None  # approach 4 only

    def __post_init__(self) -> None:
        _choice("approach", self.approach, (1, 2, 3, 4))
        if not self.name or "/" in self.name:
            raise ConfigError(f"name must be a non-empty folder name, got {self.name!r}")
        if self.approach == 3 and self.segmentation is None:
            self.segmentation = SegmentationConfig()
        if self.approach != 3 and self.segmentation is not None:
            raise ConfigError(
                f"segmentation.* is approach 3's first stage; this is approach {self.approach}"
            )
        if self.approach == 4 and self.temporal is None:
            self.temporal = TemporalConfig()
        if self.approach != 4 and self.temporal is not None:
            raise ConfigError(f"temporal.* is approach 4's; this is approach {self.approach}")


# --------------------------------------------------------------------------- range checks


def _choice(key: str, value: Any, allowed: Iterable[Any]) -> None:
    allowed = tuple(allowed)
    if value not in allowed:
        raise ConfigError(f"{key} must be one of {', '.join(map(str, allowed))}; got {value!r}")


def _at_least(key: str, value: float, low: float) -> None:
    if value < low:
        raise ConfigError(f"{key} must be >= {low:g}, got {value!r}")


def _positive(key: str, value: float) -> None:
    if not value > 0:
        raise ConfigError(f"{key} must be > 0, got {value!r}")


def _between(
    key: str, value: float, low: float, high: float, *, low_open: bool = False,
    high_open: bool = False,
) -> None:  # fmt: skip
    above = value > low if low_open else value >= low
    below = value < high if high_open else value <= high
    if not (above and below):
        lo, hi = "(" if low_open else "[", ")" if high_open else "]"
        raise ConfigError(f"{key} must be in {lo}{low:g}, {high:g}{hi}, got {value!r}")


def _finite_positive(key: str, value: float) -> None:
    if not (math.isfinite(value) and value > 0):
        raise ConfigError(f"{key} must be > 0, got {value!r}")


def _pairs(key: str, value: Any, num_classes: int | None = None) -> list[list[int]]:
    """Class pairs ``[[a, b], ...]`` (two different class indices below ``num_classes``)."""
    try:
        pairs = [[int(a), int(b)] for a, b in value]
    except (TypeError, ValueError):
        raise ConfigError(f"{key} must be pairs of class indices, got {value!r}") from None
    top = num_classes if num_classes is not None else math.inf
    if any(not (0 <= a < top and 0 <= b < top) or a == b for a, b in pairs):
        span = f" in 0..{num_classes - 1}" if num_classes is not None else ""
        raise ConfigError(f"{key} must pair two different classes{span}, got {value!r}")
    return pairs


def _batch_limit(key: str, value: float | None) -> int | float | None:
    """Lightning's convention: a float below 1 is a fraction of the batches, else a count."""
    if value is None:
        return None
    if value <= 0:
        raise ConfigError(f"{key} must be > 0 (a fraction < 1 or a batch count), got {value!r}")
    if value >= 1:
        if value != int(value):
            raise ConfigError(f"{key}: a batch count must be a whole number, got {value!r}")
        return int(value)
    return float(value)


def _devices(value: Any) -> Any:
    if isinstance(value, str):
        if value.isdigit():
            return int(value)
        if value != "auto" and "," not in value:
            raise ConfigError(f"trainer.devices must be auto, a count or ids, got {value!r}")
        return value
    if isinstance(value, bool) or not isinstance(value, (int, list, tuple)):
        raise ConfigError(f"trainer.devices must be auto, a count or ids, got {value!r}")
    if isinstance(value, int) and value < 1 and value != -1:
        raise ConfigError(f"trainer.devices must be >= 1 (or -1 for all), got {value}")
    return list(value) if isinstance(value, tuple) else value


# --------------------------------------------------------------------------- files


def _shipped(name: str) -> Any:
    return config_dir() / f"{name}.yaml"


def shipped_config_names() -> list[str]:
    return config_names()


def _read_yaml_text(name: str | Path) -> tuple[str, str]:
    """The text of a config (a ``.yaml`` path, or a shipped config's name) and its label."""
    path = Path(name)
    if path.suffix in (".yaml", ".yml"):
        if not path.is_file():
            raise ConfigError(f"{path}: config file does not exist")
        try:
            return path.read_text(encoding="utf-8-sig"), str(path)
        except (OSError, UnicodeDecodeError) as exc:
            raise ConfigError(f"{path}: cannot read ({exc})") from None
    resource = _shipped(str(name))
    if not resource.is_file():
        known = ", ".join(shipped_config_names())
        raise ConfigError(f"unknown config {name!r}; known: {known}")
    return resource.read_text(encoding="utf-8"), f"walkintent/configs/{name}.yaml"


def _load_yaml(name: str | Path) -> tuple[dict[str, Any], str]:
    text, label = _read_yaml_text(name)
    try:
        # OmegaConf's YAML loader: the same as PyYAML's, but 1e-3 is a float.
        node = OmegaConf.create(text)
    except (yaml.YAMLError, OmegaConfBaseException) as exc:
        raise ConfigError(f"{label}: not valid YAML: {yaml_problem(exc)}") from None
    if not isinstance(node, DictConfig):
        raise ConfigError(f"{label}: must hold a mapping at the top level")
    return OmegaConf.to_container(node), label  # type: ignore[return-value]


def _with_parents(name: str | Path, seen: tuple[str, ...] = ()) -> list[tuple[dict, str]]:
    """A config file and the ``extends:`` chain above it, base first."""
    raw, label = _load_yaml(name)
    if label in seen:
        raise ConfigError(f"{label}: 'extends' forms a cycle")
    parent = raw.pop("extends", None)
    chain = [] if parent is None else _with_parents(str(parent), (*seen, label))
    return [*chain, (raw, label)]


# --------------------------------------------------------------------------- overrides


def parse_override(text: str) -> tuple[str, Any]:
    """``"trainer.max_epochs=30"`` → ``("trainer.max_epochs", 30)``; ``1e-3`` is a float."""
    key, sep, raw = text.partition("=")
    key = key.strip()
    if not sep or not key or any(not part.strip() for part in key.split(".")):
        raise ConfigError(f"override {text!r} must look like section.key=value")
    if not raw.strip() or raw.strip().lower() == "none":
        return key, None
    try:
        # OmegaConf parses the value with its YAML loader (1e-3 is a float there).
        value = OmegaConf.to_container(OmegaConf.from_dotlist([f"value={raw}"]))["value"]
    except (yaml.YAMLError, OmegaConfBaseException) as exc:
        what = yaml_problem(exc, position=False)  # one line: a position would add nothing
        raise ConfigError(f"override {text!r}: value is not valid YAML: {what}") from None
    return key, value


def _dotted_to_nested(key: str, value: Any) -> dict[str, Any]:
    node: Any = value
    for part in reversed(key.split(".")):
        node = {part: node}
    return node


def _override_items(overrides: Mapping[str, Any] | Iterable[str]) -> list[tuple[str, Any]]:
    if isinstance(overrides, Mapping):
        return list(overrides.items())
    return [parse_override(text) for text in overrides]


# --------------------------------------------------------------------------- resolving


def _error(exc: OmegaConfBaseException, where: str) -> ConfigError:
    key = getattr(exc, "full_key", None) or ""
    message = str(getattr(exc, "msg", None) or exc).splitlines()[0]
    message = message.replace("\n", " ")
    if "not in" in message and key:
        message = f"unknown config key {key!r}"
        key = ""
    if key:  # the dotted key says where; the layer it came from adds nothing
        return ConfigError(f"{key}: {message}")
    return ConfigError(f"{where}: {message}" if where else message)


def _merge(config: DictConfig, layer: Mapping[str, Any], where: str) -> DictConfig:
    try:
        return OmegaConf.merge(config, layer)  # type: ignore[return-value]
    except OmegaConfBaseException as exc:
        raise _error(exc, where) from None


def _typed(config: DictConfig) -> ExperimentConfig:
    try:
        return OmegaConf.to_object(config)  # type: ignore[return-value]
    except OmegaConfBaseException as exc:
        cause = exc.__cause__ or exc.__context__
        if isinstance(cause, ConfigError):
            raise cause from None
        raise _error(exc, "") from None


def _schema(approach: int | None) -> DictConfig:
    schema = OmegaConf.structured(ExperimentConfig)
    if approach == 3:
        schema.segmentation = SegmentationConfig()
    if approach == 4:
        schema.temporal = TemporalConfig()
    return schema


def resolve(
    layers: Iterable[tuple[Mapping[str, Any], str]],
    overrides: Mapping[str, Any] | Iterable[str] = (),
) -> dict[str, Any]:
    """Merge ``layers`` (mapping, where it came from) onto the schema, then ``overrides``;
    validate every value and return the config as a plain dict."""
    return to_dict(_resolved(layers, _override_items(overrides)))


def _resolved(
    layers: Iterable[tuple[Mapping[str, Any], str]], overrides: Iterable[tuple[str, Any]]
) -> ExperimentConfig:
    layers = list(layers)
    approach = next((int(m["approach"]) for m, _ in reversed(layers) if "approach" in m), None)
    config = _schema(approach)
    for layer, where in layers:
        config = _merge(config, _normalise(layer), where)
    for key, value in overrides:
        config = _merge(config, _normalise(_dotted_to_nested(key, value)), f"override {key!r}")
    return _typed(config)


def online_config(
    section: Mapping[str, Any] | OnlineConfig | None = None,
    overrides: Mapping[str, Any] | Iterable[str] = (),
) -> OnlineConfig:
    """A run's ``online`` section (None: the schema's defaults) with dotted ``online.*``
    overrides (``--set online.filter.dwell_s=1.5``), validated and typed: what the decision
    rules of ``simulate-trials`` and ``stream`` are built from."""
    items = _override_items(overrides)
    for key, _ in items:
        if key.split(".")[0] != "online":
            raise ConfigError(f"override {key!r}: only online.* keys set the decision rule")
    if isinstance(section, OnlineConfig):
        section = dataclasses.asdict(section)
    return _resolved([({"online": dict(section or {})}, "online")], items).online


def _normalise(layer: Mapping[str, Any]) -> dict[str, Any]:
    """Accept ``split.val: 5`` and ``"8,11,15"`` (the command line's forms) as id lists."""
    layer = dict(layer)
    split = layer.get("split")
    if isinstance(split, Mapping):
        layer["split"] = {k: _ids(v) for k, v in split.items()}
    return layer


def _ids(value: Any) -> Any:
    if isinstance(value, bool) or value is None:
        return value
    if isinstance(value, int):
        return [value]
    if isinstance(value, str):
        return list(parse_ids(value))
    return value


def to_dict(config: ExperimentConfig) -> dict[str, Any]:
    """The config as plain data; only approach 3 has a ``segmentation`` key, only approach 4 a
    ``temporal`` one."""
    data = dataclasses.asdict(config)
    for key in ("segmentation", "temporal"):
        if data[key] is None:
            del data[key]
    return data


def experiment_config(config: Mapping[str, Any], where: str = "config") -> ExperimentConfig:
    """A config (e.g. a run's, from :meth:`RunFolder.config`) validated into its typed sections,
    so that a consumer reads ``typed.focus.masks`` rather than ``config["focus"]["masks"]``."""
    return _resolved([(config, where)], [])


def validate(config: Mapping[str, Any], where: str = "config") -> dict[str, Any]:
    """Check a whole config (e.g. a run's ``config.yaml``) against the schema."""
    return resolve([(config, where)])


def with_overrides(
    config: Mapping[str, Any], overrides: Mapping[str, Any] | Iterable[str]
) -> dict[str, Any]:
    """A validated copy of ``config`` with dotted overrides (a mapping or ``key=value`` texts)."""
    return resolve([(config, "config")], overrides)


def load_config(
    name: str | Path, *, preset: str | None = None, overrides: Iterable[str] = ()
) -> dict[str, Any]:
    """Load a shipped config by name (``approach2``) or a YAML file, with its ``extends:``
    chain, then ``preset`` and ``overrides``; the result is validated and has no presets."""
    chain = _with_parents(name)
    presets: dict[str, Any] = {}
    for raw, _ in chain:
        presets.update(raw.pop("presets", None) or {})
    layers: list[tuple[Mapping[str, Any], str]] = list(chain)
    if preset is not None:
        if preset not in presets:
            known = ", ".join(sorted(presets)) or "none"
            raise ConfigError(f"{chain[-1][1]}: unknown preset {preset!r} (known: {known})")
        layers.append(({"preset": preset}, f"preset {preset!r}"))
        for key, value in (presets[preset] or {}).items():
            layers.append((_dotted_to_nested(key, value), f"preset {preset!r}"))
    return resolve(layers, list(overrides))


def dump(config: Mapping[str, Any]) -> str:
    """The YAML text of a config (floats stay floats when read back)."""
    return OmegaConf.to_yaml(OmegaConf.create(dict(config)))


def read_config_file(path: Path) -> dict[str, Any]:
    """A saved config (``config.yaml`` of a run), validated."""
    return to_dict(read_experiment_file(path))


def read_experiment_file(path: Path) -> ExperimentConfig:
    """A saved config (``config.yaml`` of a run), validated into its typed sections."""
    raw, label = _load_yaml(path)
    return experiment_config(raw, label)


def get_dotted(config: Mapping[str, Any], key: str) -> Any:
    node: Any = config
    for part in key.split("."):
        if not isinstance(node, Mapping) or part not in node:
            raise ConfigError(f"config has no key {key!r}")
        node = node[part]
    return node


__all__ = [
    "CallbacksConfig",
    "DataConfig",
    "ExperimentConfig",
    "ExportConfig",
    "FilterConfig",
    "FocusConfig",
    "ModelConfig",
    "OnlineConfig",
    "OptimConfig",
    "SegmentationConfig",
    "SplitConfig",
    "TemporalConfig",
    "TrainerConfig",
    "dump",
    "experiment_config",
    "get_dotted",
    "load_config",
    "online_config",
    "parse_override",
    "read_config_file",
    "read_experiment_file",
    "resolve",
    "validate",
    "with_overrides",
]
