"""Which decisions a Grad-CAM sequence shows around each transition of a simulated trial, as the
paper's figures of trials A and B.

The paper: "the visualisation starts at the first frame of that action (for delayed
predictions) or at the first correct prediction (for early predictions ...) and ends at the
first right prediction or first GT frame, respectively ... not necessarily consecutive frames
... it always includes two immediately preceding frames". So, per ground-truth transition of
the trial (:func:`walkintent.replay.delays.ground_truth_transitions`), with ``g`` the first
decision of the new ground-truth action and ``d`` the decision that detects it (the first
accepted decision of the new class, :func:`walkintent.replay.delays.detection_indices`):

* late (``d >= g``): from ``g`` to ``d``; early (``d < g``): from ``d`` to ``g``;
* missed (no ``d``): from ``g`` on, ``max_frames`` decisions (the figure says "missed");
* always the ``preceding`` (2) decisions before the first one shown;
* a span longer than ``max_frames`` is thinned to ``max_frames`` evenly spaced decisions, its
  first and last kept (the paper's frames are not consecutive either).

The choice needs the simulation's per-decision labels alone (tested by hand-made cases), so it
lives apart from the network and the drawing: :mod:`walkintent.focus.plots` draws the spans and
:mod:`walkintent.focus.sequences` computes their Grad-CAMs.
"""

from __future__ import annotations

import csv
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from walkintent.data.schema import TRANSITIONS
from walkintent.replay.delays import detection_indices, ground_truth_transitions

__all__ = [
    "CamSpan",
    "TrialDecisions",
    "read_trial_decisions",
    "span_labels",
    "transition_spans",
]


@dataclass(frozen=True)
class TrialDecisions:
    """One simulated trial's decisions (``decisions.csv``): times, ground truth, the network's
    argmax and the accepted decision after the rule."""

    trial_id: str
    times_s: np.ndarray
    target: np.ndarray
    raw: np.ndarray
    post: np.ndarray


@dataclass(frozen=True)
class CamSpan:
    """The decisions shown for one transition (indices into the trial's decisions)."""

    name: str
    new_class: int
    ground_truth: int  # the first decision of the new ground-truth action
    detection: int | None  # the first accepted decision of the new class (None: missed)
    indices: tuple[int, ...]  # in time order: the preceding ones, then the span (thinned)

    @property
    def delay_decisions(self) -> int | None:
        """``detection - ground_truth`` in decisions (negative: early)."""
        return None if self.detection is None else self.detection - self.ground_truth


def _thin(start: int, end: int, max_frames: int) -> list[int]:
    span = list(range(start, end + 1))
    if len(span) <= max_frames:
        return span
    picked = np.linspace(start, end, max_frames).round().astype(int).tolist()
    return sorted(set(picked))


def transition_spans(
    decisions: TrialDecisions, *, max_frames: int = 8, preceding: int = 2
) -> list[CamSpan]:
    """The decisions to show around each ground-truth transition (see the module doc)."""
    if max_frames < 2:
        raise ValueError(f"max_frames must be at least 2, got {max_frames}")
    times, n = decisions.times_s, decisions.target.size
    transitions = ground_truth_transitions(decisions.target, times)
    found = detection_indices(decisions.post, times, transitions)
    spans = []
    for name in TRANSITIONS:
        if name not in transitions:
            continue
        t_k, cls = transitions[name]
        g = int(np.argmin(np.abs(times - t_k)))
        d = found.get(name)
        if d is None:
            first, last = g, min(g + max_frames - 1, n - 1)
        else:
            first, last = min(g, d), max(g, d)
        before = list(range(max(first - preceding, 0), first))
        indices = tuple(before + _thin(first, last, max_frames))
        spans.append(CamSpan(name, int(cls), g, d, indices))
    return spans


def read_trial_decisions(decisions_csv: Path, trial_id: str) -> TrialDecisions | None:
    """One trial's rows of a simulation's ``decisions.csv`` (None when it has none)."""
    if not decisions_csv.is_file():
        return None
    with decisions_csv.open(newline="", encoding="utf-8") as handle:
        rows = [r for r in csv.DictReader(handle) if r.get("trial_id") == trial_id]
    if not rows:
        return None

    def column(name: str, kind: type) -> np.ndarray:
        return np.array([kind(r[name]) for r in rows], dtype=np.float64 if kind is float else
                        np.int64)  # fmt: skip

    return TrialDecisions(
        trial_id,
        column("time_s", float),
        column("target", int),
        column("raw", int),
        column("post", int),
    )


def span_labels(span: CamSpan, decisions: TrialDecisions) -> Sequence[str]:
    """Per shown decision, its role: ``gt`` (first ground-truth frame of the action), ``first``
    (first accepted prediction of it), ``noise`` (the raw prediction differs from the accepted
    one) or ``""``."""
    roles = []
    for i in span.indices:
        if i == span.detection:
            roles.append("first")
        elif i == span.ground_truth:
            roles.append("gt")
        elif decisions.raw[i] != decisions.post[i]:
            roles.append("noise")
        else:
            roles.append("")
    return roles
