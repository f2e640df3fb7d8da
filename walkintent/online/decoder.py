"""Decode a stream of frames one at a time, exactly as training prepared its windows.

:class:`StreamingDecoder` is the one online loop shared by the trial simulation, a video file
and a live camera: frames arrive at the contract's rate (15 Hz), the last ``window`` (4) are
kept, and each new frame gives a window → :func:`~walkintent.data.inputs.make_input` (the
training preprocessing, byte for byte) → network → softmax → the decision rule
(:mod:`walkintent.online.rules`: the paper's post-processing by default, the raw argmax, or
the probabilistic filter), which receives the whole probability vector.  The first
``window - 1`` frames give no decision: there is no window yet.

The network may be an eager ``nn.Module``, a TorchScript module, a ``torch.export`` module, an
:class:`~walkintent.export.ExportedModel` or any callable mapping a float batch
``[1, 3, S, S]`` to logits ``[1, classes]``.  An approach-4 network (eager
:class:`~walkintent.models.temporal.TemporalDecoder`, or its per-step export) decodes with a
state: it is wrapped in a :class:`~walkintent.models.temporal.StatefulModel`, which encodes the
new window once, updates the head's state and keeps it until :meth:`StreamingDecoder.reset`.
A run folder (its export or its checkpoint) is opened by
:func:`walkintent.run.source.streaming_decoder`: this module knows no runs.
"""

from __future__ import annotations

import time
from collections import deque
from collections.abc import Callable, Iterable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import Tensor, nn

from walkintent.data.inputs import make_input
from walkintent.errors import WalkIntentError
from walkintent.export import (
    ExportedModel,
    PreprocessingContract,
    is_kinematic_contract,
    load_exported,
)
from walkintent.models.stateful import is_stateful
from walkintent.models.temporal import StatefulModel, stateful_model
from walkintent.online.postprocess import PostProcessor
from walkintent.online.rules import DecisionRule, rule_decide

__all__ = ["Decision", "FrameError", "StreamingDecoder", "torch_threads"]

Model = Callable[[Tensor], Any]


@contextmanager
def torch_threads(threads: int | None) -> Iterator[None]:
    """``torch.set_num_threads(threads)`` inside the block, restored after (None: unchanged).

    Online decoding runs batches of one: more threads than free cores make it slower and
    jittery (measured on a busy 2-core machine: p95 of hundreds of ms with 2 threads, ~15 ms
    with 1).
    """
    if threads is None:
        yield
        return
    if threads < 1:
        raise WalkIntentError(f"threads must be >= 1, got {threads}")
    before = torch.get_num_threads()
    torch.set_num_threads(threads)
    try:
        yield
    finally:
        torch.set_num_threads(before)


class FrameError(WalkIntentError, ValueError):
    """A frame that is not ``uint8 [H, W, 3]`` or changes size mid-stream.

    A ``WalkIntentError`` so that the CLI prints one line for a bad video, a ``ValueError`` for
    library callers who passed the wrong array.
    """


@dataclass(frozen=True)
class Decision:
    """The decoder's answer for the window ending at ``time_s``."""

    #: Time of the window's last frame, seconds (the stream's own clock).
    time_s: float
    #: argmax of the network's output.
    raw_class: int
    #: The accepted class after the decision rule (post-processing).
    label: int
    #: ``contract.classes[label]``.
    label_name: str
    #: Softmax of the network's output, in the contract's class order.
    probabilities: tuple[float, ...]
    #: Window build + preprocessing + network + decision rule, milliseconds.
    latency_ms: float


def _prepare(model: Model, device: torch.device) -> Model:
    """Move an ``nn.Module`` to ``device`` in eval mode; other callables are used as they are."""
    if isinstance(model, ExportedModel):
        model = model.model
    if isinstance(model, StatefulModel):
        return model.to(device).eval()
    if is_stateful(model):  # an eager approach-4 network: stream it step by step
        model = stateful_model(model)
        return model.to(device).eval()
    if isinstance(model, nn.Module):
        model = model.to(device)
        try:
            model.eval()
        except NotImplementedError:
            pass  # torch.export modules refuse eval(): their mode was fixed at export time
    return model


class StreamingDecoder:
    """Frames in (at the contract's rate), one :class:`Decision` out per full window.

    ``rule`` is the decision rule (:func:`~walkintent.online.rules.decision_rule`; default the
    paper's :class:`~walkintent.online.PostProcessor`).  Any object with ``decide(probabilities,
    time_s)`` and ``reset()`` works, and so does an older one with only ``step(raw_class,
    time_s)`` and ``reset()``; ``postprocessor=`` is the former keyword for the same argument.
    """

    def __init__(
        self,
        model: Model,
        contract: PreprocessingContract,
        rule: DecisionRule | PostProcessor | None = None,
        device: str | torch.device = "cpu",
        *,
        postprocessor: DecisionRule | PostProcessor | None = None,
    ) -> None:
        if rule is not None and postprocessor is not None:
            raise TypeError("pass the decision rule as rule= or postprocessor=, not both")
        rule = rule if rule is not None else postprocessor
        if is_kinematic_contract(contract):
            # Its input is one row of leg kinematics per tick, measured from depth frames: RGB
            # windows would be fed to it as if they were that row.
            raise WalkIntentError(
                "this model decodes leg kinematics measured from depth frames "
                "(temporal.inputs: kinematics), not RGB video: replay recorded trials with "
                "`walkintent simulate-trials`, or measure the rows online with "
                "walkintent.kinematics.depth.LegKinematics (docs/kinematics.md)"
            )
        self.contract = contract
        self.device = torch.device(device)
        self.model = _prepare(model, self.device)
        self.rule = rule if rule is not None else PostProcessor()
        self._roi = contract.crop_roi if contract.crop else None
        self._frames: deque[np.ndarray] = deque(maxlen=contract.window)

    @classmethod
    def from_exported(
        cls,
        exported: ExportedModel | Path | str,
        rule: DecisionRule | PostProcessor | None = None,
        device: str | torch.device = "cpu",
    ) -> StreamingDecoder:
        """From ``model.ts`` / ``model.pt2`` / ``model.onnx``, an export folder or a loaded one."""
        if not isinstance(exported, ExportedModel):
            exported = load_exported(exported)
        return cls(exported.model, exported.contract, rule, device)

    @property
    def postprocessor(self) -> DecisionRule | PostProcessor:
        """The decision rule (its former name)."""
        return self.rule

    @property
    def classes(self) -> list[str]:
        return self.contract.classes

    def reset(self) -> None:
        """Forget the frames, the model's state (approach 4) and the decision rule's state: a new
        stream starts."""
        self._frames.clear()
        self.rule.reset()
        reset_model = getattr(self.model, "reset", None)
        if callable(reset_model):
            reset_model()

    def restart_window(self) -> None:
        """Forget the buffered frames only (a gap in the stream: no window may span it); the
        model's and the decision rule's state go on."""
        self._frames.clear()

    def push(self, frame: np.ndarray, time_s: float) -> Decision | None:
        """Add one RGB frame taken at ``time_s``; a decision once ``window`` frames are in."""
        start = time.perf_counter()
        self._check(frame)
        self._frames.append(frame.copy())  # a camera may reuse its buffer for the next frame
        if len(self._frames) < self.contract.window:
            return None
        probabilities = self._probabilities(np.stack(self._frames))
        raw = int(np.argmax(probabilities))
        label = rule_decide(self.rule, probabilities, time_s)
        return Decision(
            time_s=float(time_s),
            raw_class=raw,
            label=label,
            label_name=self.contract.classes[label],
            probabilities=tuple(float(p) for p in probabilities),
            latency_ms=(time.perf_counter() - start) * 1e3,
        )

    def decode(self, frames: Iterable[tuple[np.ndarray, float]]) -> Iterator[Decision]:
        """Push every ``(frame, time_s)`` and yield the decisions (the stream continues)."""
        for frame, time_s in frames:
            decision = self.push(frame, time_s)
            if decision is not None:
                yield decision

    def _check(self, frame: np.ndarray) -> None:
        if not isinstance(frame, np.ndarray) or frame.dtype != np.uint8:
            kind = getattr(frame, "dtype", type(frame).__name__)
            raise FrameError(f"frames must be uint8 RGB numpy arrays, got {kind}")
        if frame.ndim != 3 or frame.shape[2] != 3:
            raise FrameError(f"frames must be [H, W, 3] RGB, got shape {frame.shape}")
        if self._frames and frame.shape != self._frames[-1].shape:
            raise FrameError(
                f"frame size changed mid-stream: {frame.shape} after {self._frames[-1].shape}"
            )

    def _probabilities(self, window: np.ndarray) -> np.ndarray:
        """Softmax of the network's output for one window ``uint8 [k, H, W, 3]``."""
        c = self.contract
        image = make_input(window, c.input_form, c.image_size, self._roi)
        batch = torch.from_numpy(np.ascontiguousarray(image.transpose(2, 0, 1)))[None]
        with torch.inference_mode():
            logits = self.model(batch.to(self.device))
            if logits.shape != (1, len(c.classes)):
                raise WalkIntentError(
                    f"the model returns shape {tuple(logits.shape)}; the contract expects "
                    f"(1, {len(c.classes)}) for its classes {c.classes}"
                )
            return torch.softmax(logits.float(), dim=1)[0].cpu().numpy()
