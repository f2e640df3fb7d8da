"""Export a trained network for the walker's on-board computer, which has no walkintent installed.

:func:`export_model` writes, into one folder:

* ``model.ts`` — TorchScript (``torch.jit.trace`` of the eval-mode network, ``torch.jit.script``
  as the fall-back), loadable with ``torch.jit.load`` alone;
* ``model.pt2`` — ``torch.export`` with a dynamic batch dimension, loadable with
  ``torch.export.load(path).module()``;
* ``model.onnx`` — only when ``onnx`` and ``onnxscript`` are importable (dynamo exporter,
  ``dynamic_shapes``), verified with ``onnxruntime`` when that is importable too;
* ``contract.json`` — the :class:`PreprocessingContract` plus each format's verification (for
  humans: every loader reads the contract from the model file itself).

``model.int8.onnx`` (format ``onnx-int8``) needs calibration windows from the run's data and is
made by :mod:`walkintent.quantize` from ``model.onnx``.

The contract travels *inside* every model file: the extra file ``walkintent.json`` of
``model.ts`` and ``model.pt2``, the metadata entry ``walkintent.json`` of the ONNX files
(``metadata_props``), so a model file separated from its folder still says how to prepare its
input.  On the walker::

    import json, torch
    files = {"walkintent.json": ""}
    model = torch.jit.load("model.ts", _extra_files=files)
    contract = json.loads(files["walkintent.json"])
    logits = model(batch)          # batch: float32 [B, 3, S, S], prepared as the contract says

    import onnxruntime as ort      # the same from an ONNX file
    session = ort.InferenceSession("model.int8.onnx")
    contract = json.loads(session.get_modelmeta().custom_metadata_map["walkintent.json"])

Every file is first written under a temporary name in the output folder, reloaded and compared
with the eager network on the example batch and on a random batch of another batch size; only
when all requested formats agree within ``atol`` are they renamed to their final names, so a
failed export leaves no model file behind (and never a half-written one).

Why ``trace`` first: it works for any network built from standard layers (no TorchScript typing
rules to follow, no ``__jit_unused_properties__`` bookkeeping) and gives the same graph that
``torch.export`` sees.  Its known weakness — Python control flow and shapes frozen at the
example's values — is caught by the second batch of another size; in that case (or when tracing
raises) the exporter tries ``torch.jit.script``, which keeps control flow, and records which
method it used.

TorchScript is deprecated from torch 2.11 on; its ``FutureWarning`` (``torch.jit.X is
deprecated``) is silenced here, and only that one, because the on-board runtime still needs it.
"""

from __future__ import annotations

import copy
import importlib.util
import json
import math
import os
import warnings
import zipfile
from collections.abc import Callable, Iterator, Mapping, Sequence
from contextlib import contextmanager
from dataclasses import asdict, dataclass, field, fields
from pathlib import Path
from typing import Any

import torch
from torch import Tensor, nn

from walkintent import __version__, atomic
from walkintent.atomic import write_json
from walkintent.errors import ConfigError, WalkIntentError
from walkintent.image_size import DEFAULT_IMAGE_SIZE, check_image_size
from walkintent.vocab import EXPORT_FORMATS, INPUT_FORMS, INT8_FORMAT

__all__ = [
    "CONTRACT_ENTRY",
    "DEFAULT_FORMATS",
    "FILE_NAMES",
    "ExportedModel",
    "INT8_FORMAT",
    "ORT_CPU",
    "PreprocessingContract",
    "embed_onnx_contract",
    "export_model",
    "load_exported",
    "ort_session",
    "read_contract",
    "silence_torchscript_deprecation",
]

#: Name of the extra file holding the contract inside ``model.ts`` / ``model.pt2``.
CONTRACT_ENTRY = "walkintent.json"
DEFAULT_FORMATS: tuple[str, ...] = EXPORT_FORMATS
FILE_NAMES: dict[str, str] = {
    "torchscript": "model.ts",
    "export": "model.pt2",
    "onnx": "model.onnx",
}
CONTRACT_FILE = "contract.json"
INT8_FILE = "model.int8.onnx"
#: Every file an export folder may hold, by format (``FILE_NAMES`` plus the int8 one).
ALL_FILE_NAMES: dict[str, str] = {**FILE_NAMES, INT8_FORMAT: INT8_FILE}
ORT_CPU = "CPUExecutionProvider"
#: Upper bound of the dynamic batch dimension in ``model.pt2`` (any smaller batch works).
MAX_BATCH = 4096

DEFAULT_CLASSES: tuple[str, ...] = ("stop", "walk", "turn_right", "turn_left")
DEFAULT_NORMALISATION = (
    "float32 RGB in [0, 1], CHW, no mean/std: dif = (last - first + 255) / 510, "
    "add = sum / (255 * window); resize larger side to image_size, pad centred to a square "
    "(0.5 for dif, 0 for add)"
)

# The FutureWarning of every torch.jit entry point reads "`torch.jit.<name>` is deprecated. ..."
_TS_DEPRECATION = r"`torch\.jit\.[\w.]+` is deprecated"


@contextmanager
def silence_torchscript_deprecation() -> Iterator[None]:
    """Hide torch ≥ 2.11's TorchScript deprecation ``FutureWarning`` — and no other warning."""
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message=_TS_DEPRECATION, category=FutureWarning)
        yield


# --------------------------------------------------------------------------------------------
# The preprocessing contract
# --------------------------------------------------------------------------------------------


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
    normalisation: str = DEFAULT_NORMALISATION
    #: Consecutive frames summarised in one input image.
    window: int = 4
    #: Frame rate, Hz, at which the ``window`` frames are sampled (camera frames are dropped to
    #: reach it).
    fps: float = 15.0
    #: Class names in logit order (``argmax`` index → name).
    classes: list[str] = field(default_factory=lambda: list(DEFAULT_CLASSES))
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


# --------------------------------------------------------------------------------------------
# Export
# --------------------------------------------------------------------------------------------


def _temp_beside(final: Path) -> Path:
    # keep the real suffix last: torch.export.save/load warn about names not ending in .pt2
    return atomic.temp_beside(final, keep_suffix=True)


def _max_abs_diff(got: Any, want: Tensor) -> float:
    if isinstance(got, list | tuple) and len(got) == 1:
        got = got[0]
    if not isinstance(got, Tensor) or got.shape != want.shape:
        shape = tuple(got.shape) if isinstance(got, Tensor) else type(got).__name__
        raise WalkIntentError(f"exported model returns {shape}, the eager one {tuple(want.shape)}")
    diff = (got.detach().float() - want.float()).abs().max().item()
    return diff if math.isfinite(diff) else math.inf


def _torchscript(net: nn.Module, example: Tensor, method: str, path: Path, extra: str) -> None:
    with silence_torchscript_deprecation(), torch.no_grad():
        if method == "trace":
            # check_trace re-runs the network; our own check below covers more (a 2nd batch size)
            module = torch.jit.trace(net, example, check_trace=False)
        else:
            module = torch.jit.script(net)
        torch.jit.save(module, str(path), _extra_files={CONTRACT_ENTRY: extra})


def _load_torchscript(path: Path) -> Callable[[Tensor], Any]:
    with silence_torchscript_deprecation():
        return torch.jit.load(str(path), map_location="cpu")


def _load_program(path: Path) -> Callable[[Tensor], Any]:
    return torch.export.load(str(path)).module()


def _export_program(net: nn.Module, example: Tensor) -> tuple[torch.export.ExportedProgram, str]:
    """``torch.export`` with a dynamic batch; static shapes (and the reason) when that fails."""
    batch = torch.export.Dim("batch", min=1, max=MAX_BATCH)
    try:
        return torch.export.export(net, (example,), dynamic_shapes=({0: batch},)), ""
    except Exception as exc:  # noqa: BLE001  (any tracing failure: retry static, record why)
        reason = f"{type(exc).__name__}: {str(exc).strip().splitlines()[0] if str(exc) else ''}"
        return torch.export.export(net, (example,)), reason


def _run(model: Callable[[Tensor], Any], x: Tensor) -> Any:
    with torch.no_grad():
        return model(x)


def _onnx_missing() -> str:
    missing = [m for m in ("onnx", "onnxscript") if importlib.util.find_spec(m) is None]
    return f"{' and '.join(missing)} not installed" if missing else ""


def export_model(
    net: nn.Module,
    example: Tensor,
    out_dir: Path | str,
    contract: Mapping[str, Any] | PreprocessingContract,
    formats: Sequence[str] = DEFAULT_FORMATS,
    atol: float = 1e-4,
) -> dict[str, dict[str, Any]]:
    """Export ``net`` (a copy of it, in eval mode, on the CPU) in ``formats`` to ``out_dir``.

    ``example`` is a float batch ``[B, C, S, S]`` as the contract prepares it (a batch of 1 is
    repeated to 2: ``torch.export`` specialises a dynamic dimension seen at size 1).

    Returns ``{format: {"path", "max_abs_diff", ...}}``; a format that cannot be produced here
    (ONNX without ``onnx``) gets ``{"skipped": reason}`` instead.  Raises
    :class:`~walkintent.errors.WalkIntentError` — with nothing written — when a reloaded export
    differs from the eager network by more than ``atol``.
    """
    check_formats(formats)
    spec = PreprocessingContract.from_dict(contract)
    if example.ndim != 4 or example.shape[1] != spec.in_channels:
        raise ConfigError(
            f"example must be [B, {spec.in_channels}, S, S] (contract in_channels), "
            f"got {list(example.shape)}"
        )
    if tuple(example.shape[-2:]) != (spec.image_size, spec.image_size):
        raise ConfigError(
            f"example is {example.shape[-2]}x{example.shape[-1]} but the contract's image_size "
            f"is {spec.image_size}"
        )
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    # what a killed export left behind (``.model.<random>.tmp.ts`` ...)
    atomic.remove_stale_temps(
        out, recursive=False, finals=[*ALL_FILE_NAMES.values(), CONTRACT_FILE]
    )

    net = copy.deepcopy(net).cpu().eval()
    example = example.detach().cpu()
    if example.shape[0] == 1:
        example = example.repeat(2, 1, 1, 1)
    generator = torch.Generator().manual_seed(0)
    second = torch.rand(
        (example.shape[0] + 1, *example.shape[1:]), generator=generator, dtype=example.dtype
    )
    want = (_run(net, example), _run(net, second))
    extra = spec.to_json()

    results: dict[str, dict[str, Any]] = {}
    staged: list[tuple[Path, Path]] = []  # (temporary, final)

    def check(_fmt: str, model: Callable[[Tensor], Any], inputs: Sequence[Tensor]) -> float:
        return max(_max_abs_diff(_run(model, x), want[k]) for k, x in enumerate(inputs))

    try:
        for fmt in dict.fromkeys(formats):
            final = out / FILE_NAMES[fmt]
            if fmt == "onnx" and (reason := _onnx_missing()):
                results[fmt] = {"skipped": reason}
                continue
            tmp = _temp_beside(final)
            staged.append((tmp, final))
            if fmt == "torchscript":
                info = _stage_torchscript(net, example, second, tmp, extra, check, atol)
            elif fmt == "export":
                info = _stage_program(net, example, second, tmp, extra, check)
            else:
                info = _stage_onnx(net, example, second, tmp, extra, check)
            diff = info["max_abs_diff"]
            if diff is not None and not diff <= atol:
                raise WalkIntentError(
                    f"{fmt} export differs from the eager model by {diff:.3g} (> atol {atol:g}); "
                    f"nothing was written to {out}"
                )
            results[fmt] = {"path": str(final), **info}
    except BaseException:
        for tmp, _ in staged:
            tmp.unlink(missing_ok=True)
        raise
    commit_staged(staged, out)
    write_json(
        out / CONTRACT_FILE,
        {
            "contract": spec.to_dict(),
            "input_shape": ["batch", *example.shape[1:]],
            "atol": atol,
            "exports": export_record(results, out),
        },
    )
    return results


def check_formats(formats: Sequence[str]) -> None:
    """Every format is one :func:`export_model` makes (int8 has its own exporter)."""
    if INT8_FORMAT in formats:
        raise ConfigError(
            f"{INT8_FORMAT} needs calibration windows from the run's data: use "
            "`walkintent export RUN --formats ...,onnx-int8` (walkintent.quantize.export_int8)"
        )
    unknown = [f for f in formats if f not in FILE_NAMES]
    if unknown or not formats:
        raise ConfigError(
            f"unknown export format(s) {unknown}; choose from {', '.join(FILE_NAMES)}"
        )


def commit_staged(staged: Sequence[tuple[Path, Path]], out: Path) -> None:
    """Give every verified temporary file its final name (readable, on disk, then renamed)."""
    for tmp, final in staged:
        os.chmod(tmp, 0o644)
        atomic.fsync_file(tmp)
        os.replace(tmp, final)
    if staged:
        atomic.fsync_dir(out)


def export_record(
    results: Mapping[str, dict[str, Any]], out: Path | None = None
) -> dict[str, dict[str, Any]]:
    """``contract.json``'s ``exports``: each format's verification, its file by name only.

    With ``out``, the records already in ``out``'s contract.json of the formats this export did
    not make are kept while their file is still there (``export --formats torchscript`` must not
    orphan a verified ``model.int8.onnx`` made from the same network).
    """
    record = {
        fmt: ({**r, "path": Path(r["path"]).name} if "path" in r else r)
        for fmt, r in results.items()
    }
    if out is None:
        return record
    try:
        previous = json.loads((out / CONTRACT_FILE).read_text(encoding="utf-8")).get("exports")
    except (OSError, ValueError, AttributeError):
        previous = None
    kept = {
        fmt: r
        for fmt, r in (previous if isinstance(previous, dict) else {}).items()
        if fmt not in record
        and isinstance(r, dict)
        and isinstance(r.get("path"), str)
        and (out / r["path"]).is_file()
    }
    return {**kept, **record}


Check = Callable[[str, Callable[[Tensor], Any], Sequence[Tensor]], float]


def _stage_torchscript(
    net: nn.Module,
    example: Tensor,
    second: Tensor,
    tmp: Path,
    extra: str,
    check: Check,
    atol: float,
) -> dict[str, Any]:
    """Trace; if tracing raises or fails the check (e.g. a frozen shape), script instead."""
    failures: list[str] = []
    info: dict[str, Any] | None = None
    for method in ("trace", "script"):
        try:
            _torchscript(net, example, method, tmp, extra)
        except Exception as exc:  # noqa: BLE001
            failures.append(f"{method}: {type(exc).__name__}: {str(exc).splitlines()[0][:200]}")
            continue
        info = {
            "method": method,
            "max_abs_diff": check("torchscript", _load_torchscript(tmp), (example, second)),
            "batch_sizes": [example.shape[0], second.shape[0]],
        }
        if failures:
            info["fallback_reason"] = "; ".join(failures)
        if info["max_abs_diff"] <= atol:
            return info
        failures.append(f"{method}: max abs diff {info['max_abs_diff']:.3g}")
    if info is None:
        raise WalkIntentError("TorchScript export failed: " + "; ".join(failures))
    return info  # neither matched: the caller reports the difference and removes the file


def _stage_program(
    net: nn.Module, example: Tensor, second: Tensor, tmp: Path, extra: str, check: Check
) -> dict[str, Any]:
    program, static_reason = _export_program(net, example)
    torch.export.save(program, str(tmp), extra_files={CONTRACT_ENTRY: extra})
    model = _load_program(tmp)
    if static_reason:
        return _static_batch_check(net, model, example, second, static_reason)
    return {
        "max_abs_diff": check("export", model, (example, second)),
        "dynamic_batch": True,
        "batch_sizes": [example.shape[0], second.shape[0]],
    }


def _static_batch_check(
    net: nn.Module, model: Callable[[Tensor], Any], example: Tensor, second: Tensor, reason: str
) -> dict[str, Any]:
    """A file whose batch size was specialised accepts only the example's: check it on the
    example and on a second random batch of the same size."""
    same = second[: example.shape[0]]
    if same.shape[0] < example.shape[0]:
        same = torch.rand_like(example)
    diff = max(
        _max_abs_diff(_run(model, example), _run(net, example)),
        _max_abs_diff(_run(model, same), _run(net, same)),
    )
    return {
        "max_abs_diff": diff,
        "dynamic_batch": False,
        "static_reason": reason,
        "batch_sizes": [example.shape[0]],
    }


def _stage_onnx(
    net: nn.Module, example: Tensor, second: Tensor, tmp: Path, extra: str, check: Check
) -> dict[str, Any]:
    """Dynamo ONNX exporter (``dynamic_shapes``, not ``dynamic_axes``); needs the ``onnx`` extra.

    The exporter may specialise the batch dimension silently (batch-dependent control flow);
    the graph's declared input shape says so, and such a file is checked at its own batch size.
    The contract goes into the file's metadata before it is verified.
    """
    batch = torch.export.Dim("batch", min=1, max=MAX_BATCH)
    torch.onnx.export(
        net,
        (example,),
        str(tmp),
        dynamo=True,
        dynamic_shapes=({0: batch},),
        input_names=["input"],
        output_names=["logits"],
        external_data=False,
        verbose=False,  # no [torch.onnx] progress lines
    )
    embed_onnx_contract(tmp, extra)
    if importlib.util.find_spec("onnxruntime") is None:
        return {
            "max_abs_diff": None,
            "verified": False,
            "reason": "onnxruntime not installed: written but not verified",
        }
    session = ort_session(tmp)

    def run(x: Tensor) -> Tensor:
        return torch.from_numpy(session.run(None, {"input": x.numpy()})[0])

    declared_batch = session.get_inputs()[0].shape[0]
    if isinstance(declared_batch, int):
        reason = f"the exporter fixed the batch size at {declared_batch}"
        return {**_static_batch_check(net, run, example, second, reason), "verified": True}
    info = {"max_abs_diff": check("onnx", run, (example, second)), "verified": True}
    return {**info, "dynamic_batch": True, "batch_sizes": [example.shape[0], second.shape[0]]}


# --------------------------------------------------------------------------------------------
# Loading (for walkintent users; the walker itself needs only torch)
# --------------------------------------------------------------------------------------------


@dataclass
class ExportedModel:
    """A loaded export: call it on a prepared batch to get logits."""

    model: Callable[[Tensor], Any]
    contract: PreprocessingContract
    path: Path
    format: str

    def __call__(self, x: Tensor) -> Tensor:
        with torch.no_grad():
            return self.model(x)

    def __iter__(self) -> Iterator[Any]:
        """``model, contract = load_exported(path)``."""
        yield self.model
        yield self.contract


def ort_session(path: Path | str, provider: str = ORT_CPU, threads: int | None = None) -> Any:
    """An ONNX Runtime session on one execution provider, pinned as the walker should run it.

    ``intra_op_num_threads = threads`` (the calling thread is one of them; ``None``: torch's
    current thread count, so that ``--threads`` / ``torch.set_num_threads`` governs both
    runtimes), one inter-op thread, sequential execution, and no spinning after a run: ONNX
    Runtime's default spins its pool on every core, which steals the cores from the camera,
    the preprocessing and the rest of the walker (and from other jobs on a shared machine).
    """
    if importlib.util.find_spec("onnxruntime") is None:
        raise WalkIntentError(f"{path}: running ONNX needs onnxruntime, which is not installed")
    import onnxruntime as ort

    threads = torch.get_num_threads() if threads is None else int(threads)
    if threads < 1:
        raise ConfigError(f"threads must be >= 1, got {threads}")
    options = ort.SessionOptions()
    options.intra_op_num_threads = threads
    options.inter_op_num_threads = 1
    options.execution_mode = ort.ExecutionMode.ORT_SEQUENTIAL
    options.add_session_config_entry("session.intra_op.allow_spinning", "0")
    providers = [provider] if provider == ORT_CPU else [provider, ORT_CPU]
    try:
        return ort.InferenceSession(str(path), sess_options=options, providers=providers)
    except Exception as exc:  # noqa: BLE001  (ORT raises its own Fail/InvalidGraph types)
        first = str(exc).strip().splitlines()[0] if str(exc) else type(exc).__name__
        raise WalkIntentError(f"{path}: ONNX Runtime cannot load it ({first})") from None


def _onnx_runner(
    path: Path, provider: str = ORT_CPU, threads: int | None = None
) -> Callable[[Tensor], Tensor]:
    session = ort_session(path, provider, threads)
    name = session.get_inputs()[0].name

    def run(x: Tensor) -> Tensor:
        return torch.from_numpy(session.run(None, {name: x.cpu().numpy()})[0])

    return run


def load_exported(
    path: Path | str, provider: str = ORT_CPU, threads: int | None = None
) -> ExportedModel:
    """Load ``model.ts`` / ``model.pt2`` / ``model.onnx`` / ``model.int8.onnx`` (any ``.onnx``),
    or the best format in an export folder; the contract comes from the file itself.

    ``provider`` and ``threads`` apply to ONNX files (see :func:`ort_session`).
    ``model, contract = load_exported(p)`` also works (:class:`ExportedModel` unpacks to the
    callable and the contract).
    """
    path = Path(path)
    if path.is_dir():
        for fmt in ("export", "torchscript", "onnx"):
            if (path / FILE_NAMES[fmt]).is_file():
                return load_exported(path / FILE_NAMES[fmt], provider, threads)
        raise WalkIntentError(f"{path}: no exported model ({', '.join(FILE_NAMES.values())})")
    if not path.is_file():
        raise WalkIntentError(f"{path}: no such model file")
    contract = read_contract(path)
    if contract.extra.get("stateful"):
        return _load_stateful(path, contract, provider, threads)
    if path.suffix == ".ts":
        return ExportedModel(_load_torchscript(path), contract, path, "torchscript")
    if path.suffix == ".pt2":
        return ExportedModel(_load_program(path), contract, path, "export")
    if path.suffix == ".onnx":
        fmt = INT8_FORMAT if contract.extra.get("quantization") else "onnx"
        return ExportedModel(_onnx_runner(path, provider, threads), contract, path, fmt)
    raise WalkIntentError(f"{path}: unknown model file type (expected .ts, .pt2 or .onnx)")


def _load_stateful(
    path: Path, contract: PreprocessingContract, provider: str = ORT_CPU, threads: int | None = None
) -> ExportedModel:
    """An approach-4 per-step file (``(window, state) → (logits, state)``), wrapped so that it is
    called like the others (window → logits) and carries its state (``reset()``: a new stream)."""
    from walkintent.export_step import onnx_step, wrap_stateful

    if path.suffix == ".ts":
        step, fmt = _load_torchscript(path), "torchscript"
    elif path.suffix == ".pt2":
        step, fmt = _load_program(path), "export"
    elif path.suffix == ".onnx":
        step = onnx_step(path, provider, threads)
        fmt = INT8_FORMAT if contract.extra.get("quantization") else "onnx"
    else:
        raise WalkIntentError(f"{path}: unknown model file type (expected .ts, .pt2 or .onnx)")
    return ExportedModel(wrap_stateful(step, contract), contract, path, fmt)
