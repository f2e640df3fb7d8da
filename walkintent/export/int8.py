"""int8 exports: ONNX Runtime static post-training quantisation of ``model.onnx``, verified.

One job: from an export folder's verified fp32 ``model.onnx`` to ``model.int8.onnx`` —

1. **calibration windows**: ``count`` windows of the DataModule's *training* split (no
   augmentation), class-balanced (round robin over the classes, random within each) — the
   run's own DataModule: the fit's (:class:`~walkintent.callbacks.export.ExportCallback`) or
   one rebuilt from the run (:mod:`walkintent.run.export`); for an
   approach-4 per-step file, the ``(window, state)`` pairs met while the fp32 file streams
   training clips from the zero state;
2. **quantisation**: ``quant_pre_process`` (shape inference and graph clean-up; skipped, with
   the reason recorded, when it fails), then ``quantize_static`` in the QDQ format with
   per-channel int8 weights and uint8 activations (MinMax calibration) — the U8S8 form ONNX
   Runtime's CPU kernels run as integer arithmetic and that OpenVINO's CPU plugin compiles (it
   refuses int8 *activations* from ONNX QDQ: "No suitable implementations");
3. **verification**: the fp32 and the int8 file classify the test split (windows; approach 4:
   test clips streamed step by step, each file carrying its own state), and the int8 file is
   kept only if neither accuracy nor the paper's F1 drops by more than ``tolerance_points``
   percentage points (0.5 by default; an int8 model that scores *higher* is kept). The
   agreement of the two files' decisions is reported beside.

The file is written under a temporary name and renamed only after it passed; a refusal leaves
the fp32 files as they were and says by how much it failed. The contract (with a
``quantization`` entry) is stored in the file's metadata, and the verification in
``contract.json``'s ``exports["onnx-int8"]``.
"""

from __future__ import annotations

import json
import shutil
import tempfile
from collections.abc import Callable, Iterable, Sequence
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import torch
from torch import Tensor

from walkintent.atomic import write_json
from walkintent.errors import ConfigError, WalkIntentError
from walkintent.export.contract import (
    CONTRACT_FILE,
    PreprocessingContract,
    embed_onnx_contract,
    read_contract,
)
from walkintent.export.formats import FILE_NAMES, INT8_FILE, INT8_FORMAT
from walkintent.export.runtimes import ort_session
from walkintent.export.staging import staged
from walkintent.metrics import IntentMetrics

if TYPE_CHECKING:
    from walkintent.data.datamodule import WalkIntentDataModule

__all__ = [
    "DEFAULT_CALIBRATION",
    "DEFAULT_TOLERANCE_POINTS",
    "Int8Check",
    "Int8Refused",
    "balanced_indices",
    "compare_decisions",
    "export_int8",
    "int8_summary",
    "quantize_onnx",
]

#: Calibration windows taken from the training split by default.
DEFAULT_CALIBRATION = 256
#: Largest accepted drop of test accuracy or F1, percentage points.
DEFAULT_TOLERANCE_POINTS = 0.5
#: Windows per calibration batch (a window model's batch dimension is dynamic).
CALIBRATION_BATCH = 16

Feeds = list[dict[str, np.ndarray]]


class Int8Refused(WalkIntentError):
    """The int8 file scored too far below fp32 on the test split; it was not kept."""

    def __init__(self, message: str, check: Int8Check) -> None:
        super().__init__(message)
        self.check = check


@dataclass(frozen=True)
class Int8Check:
    """fp32 against int8 on the same test windows (fractions; deltas in points, int8 − fp32)."""

    windows: int
    acc_fp32: float
    acc_int8: float
    f1_fp32: float
    f1_int8: float
    delta_acc_points: float
    delta_f1_points: float
    #: Fraction of windows where both files choose the same class.
    agreement: float
    tolerance_points: float
    passed: bool

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    def failure(self) -> str:
        """One line: which figure dropped by how much (empty when it passed)."""
        if self.passed:
            return ""
        drops = [
            f"{name} {fp32 * 100:.2f} -> {int8 * 100:.2f} ({delta:+.2f} points)"
            for name, fp32, int8, delta in (
                ("accuracy", self.acc_fp32, self.acc_int8, self.delta_acc_points),
                ("F1", self.f1_fp32, self.f1_int8, self.delta_f1_points),
            )
            if -delta > self.tolerance_points
        ]
        return (
            f"int8 test {' and '.join(drops)} on {self.windows} windows, beyond the "
            f"{self.tolerance_points:g}-point tolerance (decision agreement "
            f"{self.agreement * 100:.1f}%)"
        )


# --------------------------------------------------------------------------------------------
# Calibration windows
# --------------------------------------------------------------------------------------------


def balanced_indices(labels: np.ndarray, count: int, seed: int = 0) -> np.ndarray:
    """Up to ``count`` indices of ``labels``, as equal per class as the classes allow.

    Classes take turns (a rare class runs out first, the others go on); within a class the
    order is a seeded permutation. Sorted, so that reading them follows the cache's order.
    """
    if count < 1:
        raise ConfigError(f"calibration needs at least 1 window, got {count}")
    labels = np.asarray(labels).reshape(-1)
    rng = np.random.default_rng(seed)
    pools = [rng.permutation(np.flatnonzero(labels == c)) for c in np.unique(labels)]
    picked: list[int] = []
    depth = 0
    while len(picked) < count and any(depth < len(p) for p in pools):
        for pool in pools:
            if depth < len(pool) and len(picked) < count:
                picked.append(int(pool[depth]))
        depth += 1
    return np.sort(np.asarray(picked, dtype=np.int64))


def _window_feeds(dataset: Any, count: int, seed: int, input_name: str) -> Feeds:
    """Class-balanced windows of a :class:`~walkintent.data.datasets.WindowDataset`."""
    indices = balanced_indices(dataset.labels, count, seed)
    images = [dataset[int(i)][0] for i in indices]
    return [
        {input_name: torch.stack(images[k : k + CALIBRATION_BATCH]).numpy()}
        for k in range(0, len(images), CALIBRATION_BATCH)
    ]


StepRunner = Callable[[np.ndarray, np.ndarray], tuple[np.ndarray, np.ndarray]]


def _step_runner(session: Any) -> StepRunner:
    names = [i.name for i in session.get_inputs()]

    def run(window: np.ndarray, state: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        logits, new_state = session.run(None, {names[0]: window, names[1]: state})
        return logits, new_state

    return run


def _stream(
    run: StepRunner, clip: Tensor, state_shape: Sequence[int]
) -> Iterable[tuple[np.ndarray, np.ndarray, np.ndarray]]:
    """``(window, state before, logits)`` per window of ``clip [L, C, S, S]``, from zero."""
    state = np.zeros(state_shape, dtype=np.float32)
    for t in range(clip.shape[0]):
        window = np.ascontiguousarray(clip[t : t + 1].numpy())
        logits, new_state = run(window, state)
        yield window, state, logits
        state = new_state


def _clip_order(dataset: Any, seed: int) -> np.ndarray:
    return np.random.default_rng(seed).permutation(len(dataset))


def _step_feeds(
    dataset: Any, fp32: Any, state_shape: Sequence[int], count: int, seed: int
) -> Feeds:
    """``(window, state)`` pairs of training clips streamed by the fp32 file, class-balanced
    over the windows' labels; at most ``4 × count`` windows are streamed."""
    names = [i.name for i in fp32.get_inputs()]
    run = _step_runner(fp32)
    pairs: list[tuple[np.ndarray, np.ndarray]] = []
    labels: list[int] = []
    for index in _clip_order(dataset, seed):
        clip, clip_labels = dataset[int(index)][:2]
        for (window, state, _), label in zip(
            _stream(run, clip, state_shape), clip_labels.tolist(), strict=True
        ):
            pairs.append((window, state))
            labels.append(int(label))
        if len(pairs) >= 4 * count:
            break
    chosen = balanced_indices(np.asarray(labels), count, seed)
    return [{names[0]: pairs[i][0], names[1]: pairs[i][1]} for i in chosen]


# --------------------------------------------------------------------------------------------
# Quantisation
# --------------------------------------------------------------------------------------------


def _reader(feeds: Feeds) -> Any:
    from onnxruntime.quantization import CalibrationDataReader

    class _Reader(CalibrationDataReader):
        def __init__(self) -> None:
            self._iter = iter(feeds)

        def get_next(self) -> dict[str, np.ndarray] | None:
            return next(self._iter, None)

        def rewind(self) -> None:
            self._iter = iter(feeds)

    return _Reader()


def quantize_onnx(
    fp32: Path | str,
    out: Path | str,
    feeds: Feeds,
    contract: PreprocessingContract | None = None,
    *,
    calibration_note: str = "",
) -> dict[str, Any]:
    """Static QDQ quantisation of ``fp32`` into ``out`` (int8 weights per channel, uint8
    activations, MinMax over ``feeds``), the contract (plus ``quantization``) in its metadata.

    Returns how it was done (the ``quantization`` entry). Not verified: see :func:`export_int8`.
    """
    from onnxruntime.quantization import CalibrationMethod, QuantFormat, QuantType, quantize_static
    from onnxruntime.quantization.shape_inference import quant_pre_process

    if not feeds:
        raise ConfigError(f"{fp32}: no calibration windows to quantise with")
    fp32, out = Path(fp32), Path(out)
    spec = contract or read_contract(fp32)
    info: dict[str, Any] = {
        "tool": "onnxruntime.quantization.quantize_static",
        "format": "QDQ",
        "weights": "int8, per channel",
        "activations": "uint8, per tensor",
        "calibration": "MinMax",
        "calibration_windows": int(sum(next(iter(f.values())).shape[0] for f in feeds)),
        "from": fp32.name,
    }
    if calibration_note:
        info["calibration_source"] = calibration_note
    with tempfile.TemporaryDirectory(prefix="walkintent-int8-") as work:
        source = Path(work) / "pre.onnx"
        try:
            quant_pre_process(str(fp32), str(source))
            info["pre_process"] = True
        except Exception as exc:  # noqa: BLE001  (shape inference fails on some graphs)
            shutil.copyfile(fp32, source)
            first = str(exc).strip().splitlines()[0] if str(exc) else type(exc).__name__
            info["pre_process"] = f"skipped: {type(exc).__name__}: {first[:200]}"
        quantize_static(
            str(source),
            str(out),
            _reader(feeds),
            quant_format=QuantFormat.QDQ,
            per_channel=True,
            activation_type=QuantType.QUInt8,
            weight_type=QuantType.QInt8,
            calibrate_method=CalibrationMethod.MinMax,
        )
    data = spec.to_dict()
    data["quantization"] = info
    embed_onnx_contract(out, PreprocessingContract.from_dict(data).to_json())
    return info


# --------------------------------------------------------------------------------------------
# Verification
# --------------------------------------------------------------------------------------------


def compare_decisions(
    fp32: np.ndarray,
    int8: np.ndarray,
    labels: np.ndarray,
    num_classes: int,
    tolerance_points: float = DEFAULT_TOLERANCE_POINTS,
) -> Int8Check:
    """Accuracy and the paper's F1 of both prediction vectors against ``labels``."""
    if tolerance_points < 0:
        raise ConfigError(f"the int8 tolerance must be >= 0 points, got {tolerance_points}")
    fp32, int8, labels = (np.asarray(a, dtype=np.int64).reshape(-1) for a in (fp32, int8, labels))
    if not fp32.size or fp32.shape != int8.shape or fp32.shape != labels.shape:
        raise WalkIntentError(
            f"int8 verification needs as many predictions as labels, got {fp32.size}, "
            f"{int8.size} and {labels.size}"
        )
    scores = []
    for preds in (fp32, int8):
        metric = IntentMetrics(num_classes=num_classes)
        metric.update(torch.from_numpy(preds), torch.from_numpy(labels))
        result = metric.compute()
        scores.append((float(result["acc"]), float(result["f1"])))
    (acc32, f132), (acc8, f18) = scores
    delta_acc, delta_f1 = (acc8 - acc32) * 100, (f18 - f132) * 100
    slack = 1e-9  # equal scores must pass at tolerance 0
    return Int8Check(
        windows=int(labels.size),
        acc_fp32=acc32,
        acc_int8=acc8,
        f1_fp32=f132,
        f1_int8=f18,
        delta_acc_points=delta_acc,
        delta_f1_points=delta_f1,
        agreement=float(np.mean(fp32 == int8)),
        tolerance_points=float(tolerance_points),
        passed=-delta_acc <= tolerance_points + slack and -delta_f1 <= tolerance_points + slack,
    )


def _window_predictions(
    loader: Iterable[Any], sessions: Sequence[Any]
) -> tuple[list[np.ndarray], np.ndarray]:
    preds: list[list[np.ndarray]] = [[] for _ in sessions]
    labels: list[np.ndarray] = []
    names = [s.get_inputs()[0].name for s in sessions]
    for batch in loader:
        images, target = batch[0], batch[1]
        x = images.float().numpy()
        for k, session in enumerate(sessions):
            preds[k].append(session.run(None, {names[k]: x})[0].argmax(axis=1))
        labels.append(target.numpy())
    return [np.concatenate(p) for p in preds], np.concatenate(labels)


def _step_predictions(
    dataset: Any, sessions: Sequence[Any], state_shape: Sequence[int]
) -> tuple[list[np.ndarray], np.ndarray]:
    """Every test clip streamed from the zero state by each file; the windows the evaluation
    scores (its loss mask: warm-up excluded)."""
    preds: list[list[int]] = [[] for _ in sessions]
    labels: list[int] = []
    runners = [_step_runner(s) for s in sessions]
    for index in range(len(dataset)):
        clip, clip_labels, mask = dataset[index][:3]
        keep = mask.numpy().astype(bool)
        for k, run in enumerate(runners):
            logits = [lg for _, _, lg in _stream(run, clip, state_shape)]
            chosen = np.concatenate(logits).argmax(axis=1)
            preds[k].extend(chosen[keep].tolist())
        labels.extend(clip_labels.numpy()[keep].tolist())
    return [np.asarray(p) for p in preds], np.asarray(labels)


# --------------------------------------------------------------------------------------------
# Into an export folder
# --------------------------------------------------------------------------------------------


def int8_summary(record: dict[str, Any]) -> str:
    """One line of an int8 record: test accuracy and F1 deltas, decision agreement."""
    return (
        f"test acc {record['acc_int8'] * 100:.2f}% ({record['delta_acc_points']:+.2f} points vs "
        f"fp32), F1 {record['f1_int8'] * 100:.2f}% ({record['delta_f1_points']:+.2f}), decisions "
        f"agree on {record['agreement'] * 100:.1f}% of {record['windows']} windows"
    )


def update_int8_record(folder: Path, record: dict[str, Any]) -> None:
    """``contract.json``'s ``exports["onnx-int8"]`` (the other formats' records kept)."""
    path = folder / CONTRACT_FILE
    data: dict[str, Any] = {}
    if path.is_file():
        try:
            data = json.loads(path.read_text(encoding="utf-8"))
        except json.JSONDecodeError:
            data = {}
    exports = dict(data.get("exports") or {})
    exports[INT8_FORMAT] = record
    data["exports"] = exports
    write_json(path, data)


def export_int8(
    folder: Path | str,
    datamodule: WalkIntentDataModule,
    *,
    calibration: int = DEFAULT_CALIBRATION,
    tolerance_points: float = DEFAULT_TOLERANCE_POINTS,
    seed: int = 0,
) -> dict[str, Any]:
    """Quantise ``folder``'s ``model.onnx`` into ``model.int8.onnx`` (see the module docstring),
    calibrated on ``datamodule``'s training split and verified on its test split, both read
    without augmentation (:meth:`~walkintent.data.datamodule.WalkIntentDataModule.unaugmented`).

    Returns the record written to ``contract.json`` (``path``, ``quantization``, the
    :class:`Int8Check` figures). Raises :class:`Int8Refused` (the file not kept, the record
    saying ``refused``) when the int8 file fails the check.
    """
    folder = Path(folder)
    fp32_path = folder / FILE_NAMES["onnx"]
    if not fp32_path.is_file():
        raise WalkIntentError(
            f"{fp32_path}: no fp32 ONNX export to quantise (export the onnx format first)"
        )
    contract = read_contract(fp32_path)
    if calibration < 1:
        raise ConfigError(f"calibration needs at least 1 window, got {calibration}")
    stateful = bool(contract.extra.get("stateful"))
    dm = datamodule.unaugmented()  # calibration sees the windows as the walker will
    fp32 = ort_session(fp32_path)
    state_shape = contract.extra.get("state_shape") or []
    if stateful:
        feeds = _step_feeds(dm.dataset("train"), fp32, state_shape, calibration, seed)
        note = f"{len(feeds)} (window, state) pairs of streamed training clips, class-balanced"
    else:
        name = fp32.get_inputs()[0].name
        feeds = _window_feeds(dm.dataset("train"), calibration, seed, name)
        note = "training windows, class-balanced, no augmentation"
    with staged(folder) as staging:
        tmp = staging.temp_for(INT8_FILE)
        info = quantize_onnx(fp32_path, tmp, feeds, contract, calibration_note=note)
        int8 = ort_session(tmp)
        if stateful:
            (p32, p8), labels = _step_predictions(dm.dataset("test"), (fp32, int8), state_shape)
        else:
            (p32, p8), labels = _window_predictions(dm.test_dataloader(), (fp32, int8))
        check = compare_decisions(p32, p8, labels, len(contract.classes), tolerance_points)
        record = {"quantization": info, **check.to_dict()}
        if not check.passed:
            message = f"{INT8_FILE} not kept: {check.failure()}; the fp32 files are unchanged"
            update_int8_record(folder, {"refused": message, **record})
            raise Int8Refused(f"{folder}: {message}", check)
    final = folder / INT8_FILE
    record = {"path": final.name, "verified": True, "per_step": stateful, **record}
    update_int8_record(folder, record)
    return {**record, "path": str(final)}
