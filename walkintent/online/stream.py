"""The loop behind ``walkintent stream``: source → rate adapter → decoder → one record each.

Kept out of the CLI so that a test (or another program) can run it with any frame source and
any sink for the records.
"""

from __future__ import annotations

import signal
import time
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from walkintent.config import online_config
from walkintent.interrupt import Interrupted
from walkintent.online.decoder import Decision, StreamingDecoder
from walkintent.online.postprocess import PostProcessor
from walkintent.online.rules import DecisionRule, decision_rule, resolve_rule
from walkintent.online.sources import Frame, FrameSource, downsample

__all__ = [
    "StreamSummary",
    "configured_rule",
    "decision_record",
    "postprocessor_for",
    "rule_for",
    "run_stream",
    "stream_decisions",
]


def postprocessor_for(min_duration_s: float) -> PostProcessor:
    """The paper's rule with another minimum duration; ``0`` turns post-processing off entirely
    (the no turn-right ↔ turn-left rule too), so the decisions are the raw ones."""
    if min_duration_s == 0:
        return PostProcessor(min_duration_s=0.0, forbidden=())
    return PostProcessor(min_duration_s=min_duration_s)


def rule_for(rule: str, min_duration_s: float = 2.0, **params: Any) -> DecisionRule:
    """The decision rule called ``rule`` (``paper``, ``filter``, ``none``) for a stream: the
    paper's rule takes ``min_duration_s`` (see :func:`postprocessor_for`), the others their
    keyword ``params``."""
    if rule == "paper":
        if not params:
            return postprocessor_for(min_duration_s)
        return decision_rule(rule, min_duration_s=min_duration_s, **params)
    return decision_rule(rule, **params)


def configured_rule(
    rule: str | None,
    online: dict[str, Any] | None,
    overrides: dict[str, Any] | None = None,
    min_duration_s: float | None = None,
    settings: Iterable[str] = (),
) -> DecisionRule:
    """The stream's rule: ``rule`` or else the config's ``online.rule``, with the ``online``
    section's parameters (None: the schema's) after ``settings`` (``--set online.…=…``), then
    ``min_duration_s`` and ``overrides`` (:func:`~walkintent.online.rules.resolve_rule`), built
    by :func:`rule_for` (so a paper minimum duration of 0 turns post-processing off, as
    ``--min-duration 0`` always did)."""
    name, params = resolve_rule(rule, online_config(online, settings), overrides, min_duration_s)
    return rule_for(name, **params)


def stream_decisions(
    decoder: StreamingDecoder,
    frames: Iterable[Frame],
    source_fps: float,
    max_decisions: int | None = None,
) -> Iterator[Decision]:
    """Decisions for camera-rate ``frames``, down-sampled to the contract's rate first."""
    adapted = downsample(frames, source_fps, decoder.contract.fps)
    for count, decision in enumerate(decoder.decode(adapted), start=1):
        yield decision
        if max_decisions is not None and count >= max_decisions:
            return


def decision_record(decision: Decision, classes: list[str]) -> dict[str, Any]:
    """One JSON-ready line: classes by name, as the probabilities are keyed."""
    return {
        "time_s": round(decision.time_s, 4),
        "class": decision.label_name,
        "raw_class": classes[decision.raw_class],
        "probabilities": {
            name: round(p, 6) for name, p in zip(classes, decision.probabilities, strict=True)
        },
        "latency_ms": round(decision.latency_ms, 3),
    }


@dataclass
class StreamSummary:
    """What a stream did, for the one line printed when it stops."""

    source: str
    decisions: int = 0
    stopped: str = "running"
    wall_s: float = 0.0
    latencies_ms: list[float] = field(default_factory=list, repr=False)

    def add(self, decision: Decision) -> None:
        self.decisions += 1
        self.latencies_ms.append(decision.latency_ms)

    def line(self) -> str:
        text = f"stream: {self.decisions} decisions from {self.source} in {self.wall_s:.1f} s"
        text += f" ({self.stopped})"
        if self.latencies_ms:
            lat = np.asarray(self.latencies_ms)
            text += f"; latency median {np.median(lat):.2f} ms, max {lat.max():.2f} ms"
        return text


def run_stream(
    decoder: StreamingDecoder,
    source: FrameSource,
    emit: Callable[[dict[str, Any]], None],
    max_decisions: int | None = None,
) -> StreamSummary:
    """Decode ``source`` until it ends, ``max_decisions`` are out, or Ctrl-C; always release it.

    Ctrl-C is the normal way to stop a camera, so ``KeyboardInterrupt`` (or the CLI's
    :class:`~walkintent.interrupt.Interrupted` of a SIGINT) ends the stream cleanly
    (``stopped == "interrupted"``) instead of propagating.
    """
    summary = StreamSummary(source.name)
    start = time.perf_counter()
    try:
        with source:
            for decision in stream_decisions(decoder, source, source.fps, max_decisions):
                emit(decision_record(decision, decoder.classes))
                summary.add(decision)
        summary.stopped = "max decisions" if summary.decisions == max_decisions else "end of stream"
    except (KeyboardInterrupt, Interrupted) as stop:
        if isinstance(stop, Interrupted) and stop.signum != signal.SIGINT:
            raise  # SIGTERM ends the command with 143, not as a finished stream
        summary.stopped = "interrupted"
    summary.wall_s = time.perf_counter() - start
    return summary
