"""The preprocessing contract: what the walker must do to camera frames before calling a model.

It travels *inside* every model file — the extra file ``walkintent.json`` of ``model.ts`` and
``model.pt2``, the metadata entry ``walkintent.json`` of the ONNX files (``metadata_props``) —
so a model file separated from its folder still says how to prepare its input;
``contract.json`` beside the files repeats it for humans, with each format's verification.
"""

from __future__ import annotations

import copy
import importlib.util
import json
import warnings
import zipfile
from collections.abc import Mapping
from dataclasses import asdict, dataclass, field, fields
from pathlib import Path
from typing import Any

from walkintent import __version__
from walkintent.data.schema import CLASSES
from walkintent.errors import ConfigError, WalkIntentError
from walkintent.export.runtimes import ort_session
from walkintent.image_size import DEFAULT_IMAGE_SIZE, check_image_size
from walkintent.vocab import INPUT_FORMS

__all__ = [
    "CONTRACT_ENTRY",
    "CONTRACT_FILE",
    "NORMALISATION",
    "PreprocessingContract",
    "embed_onnx_contract",
    "is_kinematic_contract",
    "read_contract",
]

#: Name of the extra file holding the contract inside ``model.ts`` / ``model.pt2``.
CONTRACT_ENTRY = "walkintent.json"
CONTRACT_FILE = "contract.json"
#: The network input's value mapping and geometry, in words (:mod:`walkintent.data.inputs`).
NORMALISATION = (
    "float32 RGB in [0, 1], CHW, no mean/std: dif = (last - first + 255) / 510, "
    "add = sum / (255 * window); resize larger side to image_size, pad centred to a square "
    "(0.5 for dif, 0 for add)"
)


@dataclass
class PreprocessingContract:
    """What the on-board computer must do to camera frames before calling the model.

    Defaults are those of :class:`walkintent.data.datamodule.WalkIntentDataModule`, so a
    contract built from partial information still describes the standard pipeline.
    """

    #: ``"dif"`` (last − first frame) or ``"add"`` (sum of the frames): how a window of frames
    #: becomes one image (see :mod:`walkintent.data.inputs`).
    input_form: str = "dif"
    #: Whether frames are cropped to ``crop_roi`` before resizing.
    crop: bool = False
    #: The crop, ``[x, y, w, h]`` in source-image pixels (``None`` when not cropping; a warning
    #: when ``crop`` is true without it).
    crop_roi: list[int] | None = None
    #: Side of the square network input, pixels (``[B, in_channels, image_size, image_size]``).
    image_size: int = DEFAULT_IMAGE_SIZE
    #: Value range, scaling, resizing and padding of the input, in words.
    normalisation: str = NORMALISATION
    #: Consecutive frames summarised in one input image.
    window: int = 4
    #: Frame rate, Hz, at which the ``window`` frames are sampled (camera frames are dropped to
    #: reach it).
    fps: float = 15.0
    #: Class names in logit order (``argmax`` index → name).
    classes: list[str] = field(default_factory=lambda: list(CLASSES))
    #: Registry name of the network (``walkintent.models.get_model``), for the record.
    model: str = ""
    #: Input channels (3 for RGB).
    in_channels: int = 3
    #: walkintent version that produced the export.
    walkintent_version: str = __version__
    #: The run's split, participant ids per part (``{"train": [...], "val": [...], "test":
    #: [...]}``), so ``simulate-trials`` on the file alone replays its test participants.
    split: dict[str, list[int]] | None = None
    #: The dataset the run was trained on: ``{"name": ..., "fingerprint": ...}``
    #: (:meth:`walkintent.data.format.Recordings.fingerprint`), to notice another dataset.
    dataset: dict[str, str] | None = None
    #: Any other key the caller supplied, kept verbatim (written at the top level of the JSON).
    extra: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if self.input_form not in INPUT_FORMS:
            known = " or ".join(INPUT_FORMS)
            raise ConfigError(f"contract input_form must be {known}, got {self.input_form!r}")
        if self.crop_roi is not None:
            roi = [int(v) for v in self.crop_roi]
            if len(roi) != 4 or roi[2] <= 0 or roi[3] <= 0:
                raise ConfigError(f"contract crop_roi must be [x, y, w, h], got {self.crop_roi!r}")
            self.crop_roi = roi
        if self.crop and self.crop_roi is None:
            # not fatal: an export at the end of a long training run must not be lost over it
            warnings.warn(
                "preprocessing contract: crop is true but crop_roi is missing", stacklevel=3
            )
        self.image_size = check_image_size(self.image_size, "contract image_size")
        if int(self.window) < 1 or not float(self.fps) > 0:
            raise ConfigError("contract window must be >= 1 and fps > 0")
        self.window = int(self.window)
        self.fps = float(self.fps)
        self.classes = [str(c) for c in self.classes]
        self.crop = bool(self.crop)
        if self.split is not None:
            self.split = {str(k): [int(i) for i in v] for k, v in dict(self.split).items()}
        if self.dataset is not None:
            self.dataset = {str(k): str(v) for k, v in dict(self.dataset).items()}

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> PreprocessingContract:
        """Known keys become fields; every other key is kept in :attr:`extra`."""
        if isinstance(data, PreprocessingContract):
            return copy.deepcopy(data)
        known = {f.name for f in fields(cls)} - {"extra"}
        kwargs = {k: v for k, v in data.items() if k in known}
        extra = dict(data.get("extra", {}) or {})
        extra.update({k: v for k, v in data.items() if k not in known and k != "extra"})
        return cls(**kwargs, extra=extra)

    def to_dict(self) -> dict[str, Any]:
        out = asdict(self)
        extra = out.pop("extra")
        out.update({k: v for k, v in extra.items() if k not in out})
        return out

    def to_json(self) -> str:
        return json.dumps(self.to_dict(), indent=2)

    @classmethod
    def from_json(cls, text: str | bytes) -> PreprocessingContract:
        try:
            data = json.loads(text)
        except json.JSONDecodeError as exc:
            raise WalkIntentError(f"the preprocessing contract is not valid JSON: {exc}") from None
        if not isinstance(data, dict):
            raise WalkIntentError("the preprocessing contract must be a JSON object")
        return cls.from_dict(data)


def _read_zip_entry(path: Path, name: str) -> bytes | None:
    """``model.ts`` and ``model.pt2`` are zip archives keeping extra files at ``*/extra/<name>``."""
    try:
        with zipfile.ZipFile(path) as archive:
            for entry in archive.namelist():
                if entry.endswith(f"/extra/{name}"):
                    return archive.read(entry)
    except zipfile.BadZipFile:
        return None
    return None


def embed_onnx_contract(path: Path, contract_json: str) -> None:
    """Store the contract in an ONNX file's ``metadata_props`` (key ``walkintent.json``),
    rewriting the file in place (callers pass a temporary file, renamed after verification)."""
    import onnx

    model = onnx.load(str(path))
    kept = [(p.key, p.value) for p in model.metadata_props if p.key != CONTRACT_ENTRY]
    del model.metadata_props[:]
    for key, value in [*kept, (CONTRACT_ENTRY, contract_json)]:
        entry = model.metadata_props.add()
        entry.key, entry.value = key, value
    onnx.save(model, str(path))


def _read_onnx_entry(path: Path) -> str | None:
    """The contract in an ONNX file's metadata (through ``onnx``, else ONNX Runtime)."""
    if importlib.util.find_spec("onnx") is not None:
        import onnx
        from google.protobuf.message import DecodeError

        try:
            model = onnx.load(str(path), load_external_data=False)
        except (DecodeError, OSError, ValueError) as exc:
            raise WalkIntentError(f"{path}: not a readable ONNX file ({exc})") from None
        found = [p.value for p in model.metadata_props if p.key == CONTRACT_ENTRY]
        return found[0] if found else None
    if importlib.util.find_spec("onnxruntime") is not None:
        meta = ort_session(path).get_modelmeta().custom_metadata_map
        return meta.get(CONTRACT_ENTRY)
    return None


def is_kinematic_contract(contract: PreprocessingContract) -> bool:
    """Whether a model's contract says it decodes a kinematic stream (one row of leg
    kinematics per tick, :mod:`walkintent.kinematics`) rather than image windows."""
    return contract.extra.get("input_stream") == "kinematics"


def read_contract(model_path: Path | str) -> PreprocessingContract:
    """The contract stored in the model file itself (``model.ts`` / ``model.pt2``: the archive's
    extra file; ONNX: its metadata), else in a ``contract.json`` beside it.

    Reads the archive's extra file directly, without loading (or deserialising) the model.
    """
    path = Path(model_path)
    if not path.is_file():
        raise WalkIntentError(f"{path}: no such model file")
    if path.suffix == ".json":
        data = json.loads(path.read_text(encoding="utf-8"))
        return PreprocessingContract.from_dict(data.get("contract", data))
    if path.suffix == ".onnx":
        raw: str | bytes | None = _read_onnx_entry(path)
    else:
        raw = _read_zip_entry(path, CONTRACT_ENTRY)
    if raw is not None:
        return PreprocessingContract.from_json(raw)
    beside = path.parent / CONTRACT_FILE
    if beside.is_file():
        return read_contract(beside)
    raise WalkIntentError(f"{path}: holds no {CONTRACT_ENTRY} and has no {CONTRACT_FILE} beside it")
