"""Functional core of the intention metrics, all computed from one confusion matrix.

Conventions (those of scikit-learn with ``zero_division=0`` and of torchmetrics' macro average):

* ``confmat[i, j]`` counts samples of true class ``i`` predicted as ``j`` (sklearn's layout);
* per class, a ratio whose denominator is 0 counts 0 (a class never predicted has precision 0,
  a class never present has recall 0);
* macro averages run over the classes that occur in the targets **or** the predictions
  (``TP + FP + FN > 0``), as ``sklearn.metrics.precision_score(average="macro")`` without
  ``labels=`` does; a class absent from both would otherwise drag the mean down by a 0 it did
  not earn.

**Thresholded micro precision and recall** (``keras_precision``, ``keras_recall``,
``keras_f1``): what Keras' default ``Precision()`` / ``Recall()`` metrics report for a softmax
classifier trained on one-hot targets, the pattern of the paper's tables (P >= ACC >= R; see
``docs/fidelity.md``). The class probabilities ``[B, C]`` are thresholded at 0.5 (a class is
predicted where its probability is *strictly* above the threshold, as Keras) and scored
against the one-hot targets as a multilabel matrix, counts pooled over all cells::

    P = TP / (TP + FP)    R = TP / (TP + FN)    F1 = 2PR / (P + R)

(0 where a denominator is 0, as Keras' ``divide_no_nan``). With at most one probability above
0.5 per row, a row whose largest probability is not above 0.5 predicts nothing: it is an FN of
its class but no FP, so P > R as soon as one row is unsure. Class indices ``[B]`` are one-hot
(each row predicts exactly one class), where P = R = ACC. ``scores`` says what ``[B, C]``
holds: ``"logits"`` (softmax first), ``"probabilities"`` (used as they are), or ``"auto"``
(probabilities if every entry is in [0, 1] and every row sums to 1 within 1e-3, else logits).
"""

from __future__ import annotations

import torch
from torch import Tensor

__all__ = [
    "SCORES",
    "accuracy",
    "confusion_matrix",
    "keras_f1",
    "keras_precision",
    "keras_recall",
    "macro_f1",
    "macro_precision",
    "macro_recall",
    "paper_f1",
]


def _to_labels(preds: Tensor, target: Tensor, num_classes: int) -> tuple[Tensor, Tensor]:
    """Class indices from logits/probabilities ``[B, C]`` (argmax) or indices ``[B]``."""
    if preds.ndim == 2:
        if preds.shape[1] != num_classes:
            raise ValueError(f"preds has {preds.shape[1]} columns, expected {num_classes}")
        preds = preds.argmax(dim=1)
    elif preds.ndim != 1:
        raise ValueError(f"preds must be [B, C] scores or [B] class indices, got {preds.shape}")
    if preds.is_floating_point():
        raise ValueError("1-D preds must be integer class indices")
    if target.ndim != 1 or target.shape[0] != preds.shape[0]:
        raise ValueError(f"target must be [B] class indices matching preds, got {target.shape}")
    preds, target = preds.long(), target.long()
    for name, t in (("preds", preds), ("target", target)):
        if t.numel() and (t.min() < 0 or t.max() >= num_classes):
            raise ValueError(f"{name} holds class indices outside [0, {num_classes})")
    return preds, target


def _confusion_matrix_update(preds: Tensor, target: Tensor, num_classes: int) -> Tensor:
    """The batch's ``[C, C]`` confusion matrix (int64)."""
    preds, target = _to_labels(preds, target, num_classes)
    flat = torch.bincount(target * num_classes + preds, minlength=num_classes**2)
    return flat.reshape(num_classes, num_classes)


def _safe_divide(num: Tensor, den: Tensor) -> Tensor:
    """``num / den`` where ``den > 0``, else 0 (float32, exact for counts below 2**24)."""
    num, den = num.float(), den.float()
    return torch.where(den > 0, num / torch.where(den > 0, den, 1.0), 0.0)


def _stats(confmat: Tensor) -> tuple[Tensor, Tensor, Tensor]:
    tp = confmat.diagonal()
    return tp, confmat.sum(dim=0) - tp, confmat.sum(dim=1) - tp  # tp, fp, fn


def _macro(per_class: Tensor, confmat: Tensor) -> Tensor:
    tp, fp, fn = _stats(confmat)
    present = (tp + fp + fn) > 0
    if not bool(present.any()):
        return torch.zeros((), dtype=per_class.dtype, device=per_class.device)
    return per_class[present].mean()


def _accuracy_compute(confmat: Tensor) -> Tensor:
    return _safe_divide(confmat.diagonal().sum(), confmat.sum())


def _precision_per_class(confmat: Tensor) -> Tensor:
    tp, fp, _ = _stats(confmat)
    return _safe_divide(tp, tp + fp)


def _recall_per_class(confmat: Tensor) -> Tensor:
    tp, _, fn = _stats(confmat)
    return _safe_divide(tp, tp + fn)


def _macro_precision_compute(confmat: Tensor) -> Tensor:
    return _macro(_precision_per_class(confmat), confmat)


def _macro_recall_compute(confmat: Tensor) -> Tensor:
    return _macro(_recall_per_class(confmat), confmat)


def _paper_f1_compute(confmat: Tensor) -> Tensor:
    """The paper's F1: harmonic mean of *macro* precision and *macro* recall (0 if both 0)."""
    p, r = _macro_precision_compute(confmat), _macro_recall_compute(confmat)
    return _safe_divide(2 * p * r, p + r)


def _macro_f1_compute(confmat: Tensor) -> Tensor:
    """The usual macro-F1: mean over classes of ``2TP / (2TP + FP + FN)``."""
    tp, fp, fn = _stats(confmat)
    return _macro(_safe_divide(2 * tp, 2 * tp + fp + fn), confmat)


def confusion_matrix(preds: Tensor, target: Tensor, num_classes: int = 4) -> Tensor:
    """``[C, C]`` counts, rows = true class, columns = predicted class."""
    return _confusion_matrix_update(preds, target, num_classes)


def accuracy(preds: Tensor, target: Tensor, num_classes: int = 4) -> Tensor:
    """Correct / total."""
    return _accuracy_compute(_confusion_matrix_update(preds, target, num_classes))


def macro_precision(preds: Tensor, target: Tensor, num_classes: int = 4) -> Tensor:
    """Mean over classes of TP / (TP + FP)."""
    return _macro_precision_compute(_confusion_matrix_update(preds, target, num_classes))


def macro_recall(preds: Tensor, target: Tensor, num_classes: int = 4) -> Tensor:
    """Mean over classes of TP / (TP + FN)."""
    return _macro_recall_compute(_confusion_matrix_update(preds, target, num_classes))


def paper_f1(preds: Tensor, target: Tensor, num_classes: int = 4) -> Tensor:
    """2PR / (P + R) with P, R the macro precision and recall (the paper's definition)."""
    return _paper_f1_compute(_confusion_matrix_update(preds, target, num_classes))


def macro_f1(preds: Tensor, target: Tensor, num_classes: int = 4) -> Tensor:
    """Mean of the per-class F1 scores (sklearn's ``f1_score(average="macro")``)."""
    return _macro_f1_compute(_confusion_matrix_update(preds, target, num_classes))


# --------------------------------------------------------------- thresholded micro P / R (Keras)

#: Accepted ``scores`` values of the thresholded metrics.
SCORES: tuple[str, ...] = ("auto", "logits", "probabilities")


def _probabilities(preds: Tensor, scores: str) -> Tensor:
    """``[B, C]`` class probabilities from logits or probabilities (see the module docstring)."""
    if scores not in SCORES:
        raise ValueError(f"scores must be one of {SCORES}, got {scores!r}")
    preds = preds.float()
    if scores == "probabilities":
        return preds
    if scores == "auto" and preds.numel():
        in_range = bool(((preds >= 0) & (preds <= 1)).all())
        if in_range and bool(((preds.sum(1) - 1).abs() <= 1e-3).all()):
            return preds
    return preds.softmax(dim=1)


def _thresholded_stats_update(
    preds: Tensor,
    target: Tensor,
    num_classes: int,
    threshold: float = 0.5,
    scores: str = "auto",
) -> Tensor:
    """``[3]`` int64: TP, FP, FN of the thresholded ``[B, C]`` predictions against the one-hot
    targets, pooled over every cell (Keras' ``Precision()`` / ``Recall()`` counts)."""
    _to_labels(preds, target, num_classes)  # the same shape and range checks
    if preds.ndim == 2 and preds.is_floating_point():
        predicted = _probabilities(preds, scores) > threshold
    else:
        predicted = torch.nn.functional.one_hot(preds.long(), num_classes).bool()
    truth = torch.nn.functional.one_hot(target.long(), num_classes).bool()
    return torch.stack(
        [(predicted & truth).sum(), (predicted & ~truth).sum(), (~predicted & truth).sum()]
    ).long()


def _keras_precision_compute(stats: Tensor) -> Tensor:
    return _safe_divide(stats[0], stats[0] + stats[1])


def _keras_recall_compute(stats: Tensor) -> Tensor:
    return _safe_divide(stats[0], stats[0] + stats[2])


def _keras_f1_compute(stats: Tensor) -> Tensor:
    p, r = _keras_precision_compute(stats), _keras_recall_compute(stats)
    return _safe_divide(2 * p * r, p + r)


def keras_precision(
    preds: Tensor,
    target: Tensor,
    num_classes: int = 4,
    threshold: float = 0.5,
    scores: str = "auto",
) -> Tensor:
    """Micro precision of the probabilities thresholded at ``threshold`` (Keras' default)."""
    stats = _thresholded_stats_update(preds, target, num_classes, threshold, scores)
    return _keras_precision_compute(stats)


def keras_recall(
    preds: Tensor,
    target: Tensor,
    num_classes: int = 4,
    threshold: float = 0.5,
    scores: str = "auto",
) -> Tensor:
    """Micro recall of the probabilities thresholded at ``threshold`` (Keras' default)."""
    stats = _thresholded_stats_update(preds, target, num_classes, threshold, scores)
    return _keras_recall_compute(stats)


def keras_f1(
    preds: Tensor,
    target: Tensor,
    num_classes: int = 4,
    threshold: float = 0.5,
    scores: str = "auto",
) -> Tensor:
    """``2PR / (P + R)`` of :func:`keras_precision` and :func:`keras_recall`."""
    stats = _thresholded_stats_update(preds, target, num_classes, threshold, scores)
    return _keras_f1_compute(stats)
