"""Per-frame average precision of class probabilities: the online action detection figure.

LSTR, MiniROAD, TeSTra and the rest of the online action detection literature report, beside
any point metric, the per-frame **mAP**: for each class, the average precision of its score over
all frames (every decision of every trial pooled, one-vs-rest), then the mean over the classes.
It measures how well the probabilities *rank* the frames, independently of any decision rule.

Average precision is scikit-learn's ``average_precision_score`` (step-wise, no interpolation):
sort the frames by score, descending; at each *distinct* score ``s_n`` (tied frames enter
together) take precision ``P_n`` and recall ``R_n`` of the frames scoring ``>= s_n``; then
``AP = Σ_n (R_n - R_{n-1}) · P_n`` with ``R_0 = 0``. A class without positive frames has no AP
(NaN: recall is undefined) and is left out of the mean; the mean of no class is NaN.
"""

from __future__ import annotations

import numpy as np
import torch
from torch import Tensor

__all__ = ["average_precision", "frame_average_precision"]


def _as_inputs(
    probabilities: Tensor | np.ndarray, targets: Tensor | np.ndarray, num_classes: int
) -> tuple[Tensor, Tensor]:
    """float64 ``[N, K]`` scores and int64 ``[N]`` labels on the CPU, checked."""
    scores = torch.as_tensor(probabilities).detach().to("cpu", torch.float64)
    labels = torch.as_tensor(targets).detach().to("cpu", torch.int64).reshape(-1)
    if num_classes < 1:
        raise ValueError(f"num_classes must be >= 1, got {num_classes}")
    if scores.ndim != 2 or scores.shape[1] != num_classes:
        raise ValueError(f"probabilities must be [N, {num_classes}], got {tuple(scores.shape)}")
    if scores.shape[0] != labels.numel():
        raise ValueError(f"{scores.shape[0]} rows of probabilities but {labels.numel()} targets")
    if labels.numel() and (labels.min() < 0 or labels.max() >= num_classes):
        raise ValueError(f"targets must be class indices in 0..{num_classes - 1}")
    if not torch.isfinite(scores).all():
        raise ValueError("probabilities must be finite")
    return scores, labels


def average_precision(scores: Tensor, positives: Tensor) -> Tensor:
    """AP of one class: ``scores [N]`` against the boolean ``positives [N]`` (float64 scalar,
    NaN without any positive), ties handled as scikit-learn does."""
    scores = scores.to(torch.float64).reshape(-1)
    positives = positives.to(torch.bool).reshape(-1)
    n_pos = int(positives.sum())
    if n_pos == 0:
        return torch.tensor(float("nan"), dtype=torch.float64)
    order = torch.argsort(scores, descending=True, stable=True)
    s, y = scores[order], positives[order].to(torch.float64)
    tps = torch.cumsum(y, 0)
    # the last frame of each group of equal scores: where the curve has a point
    last = torch.ones_like(s, dtype=torch.bool)
    last[:-1] = s[1:] != s[:-1]
    tp = tps[last]
    seen = torch.arange(1, s.numel() + 1, dtype=torch.float64)[last]
    precision = tp / seen
    recall = tp / n_pos
    step = torch.diff(recall, prepend=torch.zeros(1, dtype=torch.float64))
    return (step * precision).sum()


def frame_average_precision(
    probabilities: Tensor | np.ndarray, targets: Tensor | np.ndarray, num_classes: int = 4
) -> tuple[Tensor, Tensor]:
    """Per-class AP ``[num_classes]`` (NaN for a class without positives) and their mean over
    the classes that have positives (float64 scalar, NaN when none has), see the module doc.

    ``probabilities [N, K]`` are the per-frame class scores (softmax), ``targets [N]`` the
    ground-truth class of each frame.
    """
    scores, labels = _as_inputs(probabilities, targets, num_classes)
    ap = torch.stack([average_precision(scores[:, k], labels == k) for k in range(num_classes)])
    present = ~torch.isnan(ap)
    mean = ap[present].mean() if bool(present.any()) else torch.tensor(float("nan"))
    return ap, mean.to(torch.float64)
