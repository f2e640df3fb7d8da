"""Batched trial replays: every window of a trial classified in batches, the same decisions as
the streaming decoder at a fraction of its cost.

:func:`walkintent.replay.streaming.stream_trial` pushes a trial's frames one at a time into the
:class:`~walkintent.online.StreamingDecoder`, as the walker would: one network call per window,
batch 1. A replay of recorded trials needs none of that: every window is known in advance. Here,
per trial,

1. the windows are built once: the window ends of the trial's
   :class:`~walkintent.data.datasets.TrialWindowDataset` (the same that the streaming loop
   produces: a window restarts after a format-1.1 timestamp gap), their frames gathered
   ``batch_size`` windows at a time and turned into network inputs by
   :func:`~walkintent.data.inputs.make_inputs`, the batched form of the decoder's own
   :func:`~walkintent.data.inputs.make_input` (byte-identical inputs, a test checks it);
2. the network classifies them in batches (:class:`BatchedReplay`):

   * a window network (approaches 1-3, any exported window file: TorchScript, ``torch.export``,
     ONNX, int8 ONNX) takes ``[batch, 3, S, S]`` at once; a file that refuses a batch (a
     specialised batch size, a callable that answers one window) is called one window at a time
     instead, which :attr:`BatchedReplay.network` says;
   * an eager approach-4 network (:class:`~walkintent.models.temporal.TemporalDecoder`) encodes
     the windows in batches and runs its causal head once over the whole sequence of the
     trial's windows from the start-of-stream state: the clip forward, which computes what the
     step-by-step stream computes, warm-up included; across a gap the stream keeps the head's
     state (only the frame buffer restarts), and so does the clip, which simply has no window
     across the gap;
   * an exported approach-4 file is a *per-step* model, ``(window, state) → (logits, state)``
     with batch 1 (:mod:`walkintent.export.step`), whose encoder cannot be called alone: it is
     stepped window by window over the batch-prepared inputs (only the preprocessing is
     batched);

3. the decision rule runs over the probability sequence (:func:`~walkintent.replay.streaming.
   apply_rule`), exactly as the decoder calls it window by window.

The result is the streaming decoder's: the same decisions, probabilities within float rounding
(a batch and a batch of one sum in different orders, ~1e-7), every figure computed from them the
same. What it cannot give is a per-decision latency: ``latency_ms`` is NaN for every decision
(``--stream`` measures it).

Nothing here is random: the same model and trials give the same numbers, whatever the batch
size and the number of worker processes (:func:`replay_trials`), up to that rounding.
"""

from __future__ import annotations

import multiprocessing
import time
from collections.abc import Callable, Iterable, Iterator, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import torch
from torch import Tensor

from walkintent.data.datasets import TrialWindowDataset
from walkintent.data.inputs import make_inputs
from walkintent.errors import WalkIntentError
from walkintent.models.temporal import StatefulModel, TemporalDecoder, TemporalStep
from walkintent.online.decoder import StreamingDecoder
from walkintent.replay.streaming import TrialResult, check_frames, trial_result

__all__ = [
    "DEFAULT_BATCH",
    "BatchedReplay",
    "InputCache",
    "ReplayTiming",
    "recording_seconds",
    "replay_trial",
    "replay_trials",
    "steps_only",
    "window_inputs",
]

#: Windows per network call (a ResNet-18 at 64 px: ~2.8 ms a window at 64, ~24 ms alone, on one
#: thread of the shared 2-core machine).
DEFAULT_BATCH = 64

#: Bytes of camera frames gathered at once while building inputs.
GATHER_BYTES = 64 << 20

Progress = Callable[[Sequence[TrialWindowDataset]], Iterable[TrialWindowDataset]]


def window_inputs(
    decoder: StreamingDecoder, stream: TrialWindowDataset, start: int = 0, stop: int | None = None
) -> np.ndarray:
    """The network inputs ``float32 [n, 3, S, S]`` of windows ``start:stop`` of ``stream``,
    prepared as ``decoder`` prepares each window (its contract's form, size and crop)."""
    c = decoder.contract
    ends = stream.ends[start:stop]
    offsets = np.arange(1 - c.window, 1, dtype=np.int64)
    frames = stream.cached.frames()
    roi = c.crop_roi if c.crop else None
    out = np.empty((len(ends), 3, c.image_size, c.image_size), dtype=np.float32)
    # gather at most ~64 MB of frames at once (640x480 camera frames: 54 windows of 4)
    step = max(1, GATHER_BYTES // max(1, c.window * int(np.prod(frames.shape[1:]))))
    for i in range(0, len(ends), step):
        windows = frames[ends[i : i + step, None] + offsets]  # uint8 [n, k, H, W, 3]
        images = make_inputs(windows, c.input_form, c.image_size, roi)
        out[i : i + step] = images.transpose(0, 3, 1, 2)
    return out


@dataclass
class InputCache:
    """Prepared network inputs kept between replays of the same trials (the study replays
    several cells whose contracts prepare windows alike), up to ``max_bytes``; a trial that
    does not fit is prepared again next time."""

    max_bytes: int = 1 << 30
    _arrays: dict[tuple[Any, ...], np.ndarray] | None = None

    def __post_init__(self) -> None:
        self._arrays = {}

    @property
    def nbytes(self) -> int:
        return sum(a.nbytes for a in (self._arrays or {}).values())

    @staticmethod
    def key(decoder: StreamingDecoder, stream: TrialWindowDataset) -> tuple[Any, ...]:
        c = decoder.contract
        roi = tuple(c.crop_roi) if c.crop and c.crop_roi else None
        return (str(stream.cached.frames_path), stream.trial_id, c.input_form, c.image_size,
                roi, c.window, stream.ends.tobytes())  # fmt: skip

    def get(self, key: tuple[Any, ...]) -> np.ndarray | None:
        return (self._arrays or {}).get(key)

    def put(self, key: tuple[Any, ...], inputs: np.ndarray) -> None:
        if self._arrays is not None and self.nbytes + inputs.nbytes <= self.max_bytes:
            inputs.setflags(write=False)
            self._arrays[key] = inputs


def steps_only(decoder: StreamingDecoder) -> bool:
    """Whether ``decoder``'s network is an exported per-step file (approach 4), which a batched
    replay can only step window by window (an eager one runs its clip forward)."""
    model = decoder.model
    return isinstance(model, StatefulModel) and not isinstance(model.step, TemporalStep)


def _check_logits(logits: Any, n: int, classes: int) -> Tensor:
    """The streaming decoder's check of the network's answer, for ``n`` windows."""
    logits = torch.as_tensor(logits)
    if logits.shape != (n, classes):
        raise WalkIntentError(
            f"the model returns shape {tuple(logits.shape)}; the contract expects "
            f"({n}, {classes}) for its classes"
        )
    return logits


class BatchedReplay:
    """Replays whole trials through ``decoder``'s network in batches (see the module doc).

    ``decoder`` supplies the network, the contract and the decision rule, as for the streaming
    replay; ``inputs``: an :class:`InputCache` shared between replays.
    """

    def __init__(
        self,
        decoder: StreamingDecoder,
        batch_size: int = DEFAULT_BATCH,
        inputs: InputCache | None = None,
    ) -> None:
        if batch_size < 1:
            raise WalkIntentError(f"batch_size must be >= 1, got {batch_size}")
        self.decoder = decoder
        self.batch_size = int(batch_size)
        self.inputs = inputs
        self._one_at_a_time: str | None = None  # why a window network is called per window
        model = decoder.model
        self._clip: TemporalDecoder | None = None
        self._stepped = False
        if isinstance(model, StatefulModel):
            if isinstance(model.step, TemporalStep):
                self._clip = model.step.decoder
            else:
                self._stepped = True

    @property
    def network(self) -> str:
        """How the network is called, in words (for ``summary.json``)."""
        if self._clip is not None:
            return "clip forward: encoder in batches, causal head over the whole trial"
        if self._stepped:
            return (
                "per step: an exported approach-4 file takes one window and its state, so it is "
                "stepped window by window (preprocessing batched)"
            )
        if self._one_at_a_time is not None:
            return f"one window at a time ({self._one_at_a_time})"
        return f"windows in batches of {self.batch_size}"

    # -- inputs ------------------------------------------------------------------------------

    def _chunks(self, stream: TrialWindowDataset) -> Iterator[Tensor]:
        """The trial's inputs, ``batch_size`` windows at a time, on the decoder's device."""
        key = InputCache.key(self.decoder, stream) if self.inputs is not None else None
        cached = self.inputs.get(key) if self.inputs is not None and key is not None else None
        n = len(stream)
        if cached is not None:
            for start in range(0, n, self.batch_size):
                yield torch.from_numpy(cached[start : start + self.batch_size].copy())
            return
        parts: list[np.ndarray] = []
        for start in range(0, n, self.batch_size):
            x = window_inputs(self.decoder, stream, start, start + self.batch_size)
            if self.inputs is not None:
                parts.append(x)
            yield torch.from_numpy(x)
        if self.inputs is not None and key is not None and parts:
            self.inputs.put(key, np.concatenate(parts))

    # -- the network ---------------------------------------------------------------------------

    def probabilities(self, stream: TrialWindowDataset) -> np.ndarray:
        """Softmax of the network for every window of ``stream``, ``float32 [N, classes]``."""
        check_frames(stream, self.decoder)
        k = len(self.decoder.classes)
        if len(stream) == 0:
            return np.zeros((0, k), dtype=np.float32)
        with torch.inference_mode():
            if self._clip is not None:
                logits = self._clip_logits(stream)
            elif self._stepped:
                logits = self._step_logits(stream, k)
            else:
                logits = torch.cat([self._window_logits(x, k) for x in self._chunks(stream)])
            return torch.softmax(logits.float(), dim=1).cpu().numpy()

    def _window_logits(self, x: Tensor, k: int) -> Tensor:
        model, device = self.decoder.model, self.decoder.device
        if self._one_at_a_time is None and x.shape[0] > 1:
            try:
                logits = torch.as_tensor(model(x.to(device)))
                if logits.shape == (x.shape[0], k):
                    return logits
                self._one_at_a_time = f"a batch of {x.shape[0]} gave {tuple(logits.shape)}"
            except Exception as exc:  # noqa: BLE001 - e.g. a file specialised to batch 1
                first = str(exc).strip().splitlines()[0][:160] if str(exc) else ""
                self._one_at_a_time = f"a batch was refused: {type(exc).__name__} {first}"
        return torch.cat([_check_logits(model(x[i : i + 1].to(device)), 1, k)
                          for i in range(x.shape[0])])  # fmt: skip

    def _clip_logits(self, stream: TrialWindowDataset) -> Tensor:
        net, device = self._clip, self.decoder.device
        assert net is not None
        codes = torch.cat([net.encode(x.to(device)) for x in self._chunks(stream)])
        model = self.decoder.model
        assert isinstance(model, StatefulModel)
        state = model.initial_state.to(device=device, dtype=codes.dtype)
        logits, _ = net.head(codes[None], state)
        return logits[0]

    def _step_logits(self, stream: TrialWindowDataset, k: int) -> Tensor:
        model, device = self.decoder.model, self.decoder.device
        assert isinstance(model, StatefulModel)
        model.reset()
        out = [_check_logits(model(x[i : i + 1].to(device)), 1, k)
               for x in self._chunks(stream) for i in range(x.shape[0])]  # fmt: skip
        model.reset()
        return torch.cat(out)

    # -- a whole trial -------------------------------------------------------------------------

    def replay(self, stream: TrialWindowDataset) -> TrialResult:
        """One trial's :class:`~walkintent.replay.streaming.TrialResult`, as the streaming
        replay makes it (``latency_ms`` NaN: no decision was timed alone)."""
        probabilities = self.probabilities(stream)
        return trial_result(stream, probabilities, self.decoder.rule, self.decoder.classes)


def replay_trial(
    decoder: StreamingDecoder, stream: TrialWindowDataset, batch_size: int = DEFAULT_BATCH
) -> TrialResult:
    """:meth:`BatchedReplay.replay` of one trial."""
    return BatchedReplay(decoder, batch_size).replay(stream)


# -- several trials, optionally in worker processes ------------------------------------------

#: A worker process's replay, built from its factory on the first trial (an error then reaches
#: the caller through the pool; one raised in a pool initializer would respawn workers forever).
_WORKER: dict[str, Any] = {}


def _worker_init(factory: Callable[[], StreamingDecoder], batch_size: int, threads: int) -> None:
    torch.set_num_threads(threads)
    _WORKER.update(factory=factory, batch_size=batch_size, replay=None)


def _worker_replay(stream: TrialWindowDataset) -> tuple[TrialResult, str]:
    if _WORKER["replay"] is None:
        _WORKER["replay"] = BatchedReplay(_WORKER["factory"](), _WORKER["batch_size"])
    return _WORKER["replay"].replay(stream), _WORKER["replay"].network


def replay_trials(
    decoder: StreamingDecoder,
    streams: Iterable[TrialWindowDataset],
    progress: Progress | None = None,
    *,
    batch_size: int = DEFAULT_BATCH,
    workers: int = 0,
    factory: Callable[[], StreamingDecoder] | None = None,
    threads: int | None = None,
    inputs: InputCache | None = None,
) -> tuple[list[TrialResult], str]:
    """Every stream replayed in batches, in order; returns the results and how the network was
    called (:attr:`BatchedReplay.network`).

    ``workers`` > 1 replays the trials in that many worker processes (spawned, so torch and
    ONNX Runtime start clean), each building its own decoder with ``factory`` (picklable,
    e.g. ``functools.partial(walkintent.run.source.streaming_decoder, path, rule)``) and running
    ``threads`` torch threads (default 1); the trials are independent (decoder reset per trial),
    so the results do not depend on the number of workers. ``progress`` wraps the list of streams.
    """
    streams = list(streams)
    replay = BatchedReplay(decoder, batch_size, inputs)
    shown = progress(streams) if progress else streams
    if workers <= 1 or len(streams) < 2:
        return [replay.replay(s) for s in shown], replay.network
    if factory is None:
        raise WalkIntentError("replaying in worker processes needs a decoder factory")
    context = multiprocessing.get_context("spawn")
    count = min(workers, len(streams))
    init = (factory, batch_size, threads or 1)
    with context.Pool(count, initializer=_worker_init, initargs=init) as pool:
        done = [r for _, r in zip(shown, pool.imap(_worker_replay, streams), strict=True)]
    return [r for r, _ in done], done[-1][1]


# -- timing ------------------------------------------------------------------------------------


def recording_seconds(streams: Iterable[TrialWindowDataset]) -> float:
    """The recordings' duration: every trial's camera frames over its frame rate."""
    return float(sum(s.meta.n_frames / s.fps for s in streams))


@dataclass
class ReplayTiming:
    """Wall time of a replay against the duration of what it replayed."""

    wall_s: float
    recording_s: float

    @property
    def seconds_per_minute(self) -> float:
        """Seconds of replay per minute of recording."""
        return self.wall_s / (self.recording_s / 60.0) if self.recording_s > 0 else float("nan")

    @property
    def real_time_factor(self) -> float:
        """Recording seconds replayed per wall-clock second (> 1: faster than real time)."""
        return self.recording_s / self.wall_s if self.wall_s > 0 else float("inf")

    def to_dict(self) -> dict[str, float]:
        return {
            "wall_s": self.wall_s,
            "recording_s": self.recording_s,
            "seconds_per_minute": self.seconds_per_minute,
            "real_time_factor": self.real_time_factor,
        }


class Stopwatch:
    """``with Stopwatch() as w: ...`` then ``w.seconds``."""

    def __enter__(self) -> Stopwatch:
        self._start = time.perf_counter()
        self.seconds = 0.0
        return self

    def __exit__(self, *_: object) -> None:
        self.seconds = time.perf_counter() - self._start
