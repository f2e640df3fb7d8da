"""Functional core of the paper's online detection metrics: IA, wIA, IP and cIP over a trial.

The decisions of one untrimmed trial are scored in time order. At every instant ``t`` the value
uses everything seen up to ``t``: ``K`` decisions, ``n`` classes, and the cumulative counts
``TP, TN, FP, FN`` of the decisions scored one-vs-rest for every class ``c`` (TP: pred = target
= c; TN: both differ from c; FP: pred = c != target; FN: target = c != pred). The paper's
equations::

    IA  = (TP + TN) / (K n)
    wIA = (w TP + TN / w) / (K n)
    IP  = TP / (TP + FP)
    cIP = w TP / (w TP + FP)

with ``w`` the ratio of ground-truth negatives to ground-truth positives seen so far. The paper
says ``w`` "is dynamic and always based only on the seen portion of the video"; how it is
counted is the ``w_reading`` (``docs/fidelity.md`` works both through by hand):

* ``w_reading="per_class"`` (default): one ``w_c`` per class, ``w_c`` = the class's seen
  ground-truth negatives / its seen ground-truth positives, applied inside the sums over the
  classes, with the paper's ``1 / (K n)`` normaliser::

      wIA = sum_c (w_c TP_c + TN_c / w_c) / (K n)
      cIP = sum_c w_c TP_c / (sum_c w_c TP_c + sum_c FP_c)

  ``w_c = 1`` while either count of the class is still zero, as the official IA code of the
  method the paper follows (Baptista-Rios et al., ``gramuah/ia``) does. ``w_c`` changes as the
  trial goes on (the dynamic weighting the paper describes); all-correct decisions score 1.
* ``w_reading="micro"`` (the project's reading before issue 13): one ``w`` from the counts
  summed over the classes. Each decision is a ground-truth positive of exactly one class and a
  negative of the ``n - 1`` others, so **w = n - 1 (3 for the four intentions) at every
  instant**, and with the running accuracy ``a``: IA = (1+a)/2, wIA = (1+5a)/6, IP = a,
  cIP = 3a/(1+2a) (for n = 4): the weighting adds nothing to the accuracy.

IA and IP have no ``w``: they are the same in both readings.

``average`` says how the counts are aggregated:

* ``average="micro"`` (default; the paper's counts "overall classes"): the counts are summed
  over the classes (with the ``w_reading`` above). Every decision is a prediction of one
  class, ``TP + FP = K``: micro IP is the plain accuracy ``TP / K`` and is never 0/0.
* ``average="macro"``: the equations are applied per class ``c`` with ``K`` (not ``K n``) as
  the population and ``w_c = (K - P_c) / P_c``, ``P_c`` the class's ground-truth positives
  seen so far; the classes are then averaged, leaving out those where a value is undefined:
  every class not yet seen in the ground truth (``P_c = 0``); for wIA and cIP a class that is
  all the ground truth seen so far (``P_c = K``, so ``w_c = 0`` and ``TN_c / w_c = 0/0``);
  for IP and cIP a class not predicted yet (``TP_c + FP_c = 0``). An instant where no class is
  defined is NaN (at the start of a trial, while only "stop" has been seen, macro wIA and cIP
  are NaN). This mode has its own ``w_c`` per class by construction: ``w_reading`` must be
  ``"per_class"``.

All-correct decisions score 1 for every metric in both modes (wherever defined). Values are
float64; :func:`online_means` gives the per-trial means of the curves (NaN-aware), the
numbers of the trial table.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
import torch
from torch import Tensor

from walkintent.metrics.functional.classification import _to_labels

__all__ = [
    "AVERAGES",
    "CURVES",
    "W_READINGS",
    "OnlineCounts",
    "online_counts",
    "online_curves",
    "online_means",
]

#: Accepted ``average`` values.
AVERAGES: tuple[str, ...] = ("micro", "macro")
#: Accepted ``w_reading`` values: the first is the default (see the module docstring).
W_READINGS: tuple[str, ...] = ("per_class", "micro")
#: Names of the curves, in the paper's order.
CURVES: tuple[str, ...] = ("ia", "wia", "ip", "cip")


class OnlineCounts(NamedTuple):
    """Cumulative one-vs-rest counts, each ``[T, n]`` int64 (row t: decisions 0..t)."""

    tp: Tensor
    tn: Tensor
    fp: Tensor
    fn: Tensor


def _as_tensor(x: Tensor | np.ndarray) -> Tensor:
    return x if isinstance(x, Tensor) else torch.as_tensor(np.asarray(x))


def _online_labels(
    preds: Tensor | np.ndarray, target: Tensor | np.ndarray, num_classes: int
) -> tuple[Tensor, Tensor]:
    """Class indices ``[T]`` (int64) from NumPy or torch input, scores ``[T, n]`` argmaxed."""
    if num_classes < 2:
        raise ValueError(f"num_classes must be >= 2, got {num_classes}")
    return _to_labels(_as_tensor(preds), _as_tensor(target), num_classes)


def online_counts(
    preds: Tensor | np.ndarray, target: Tensor | np.ndarray, num_classes: int = 4
) -> OnlineCounts:
    """Cumulative TP/TN/FP/FN per class over time of one stream of decisions."""
    preds, target = _online_labels(preds, target, num_classes)
    classes = torch.arange(num_classes, device=preds.device)
    is_pred = preds[:, None] == classes  # [T, n]
    is_true = target[:, None] == classes
    return OnlineCounts(
        tp=(is_pred & is_true).long().cumsum(0),
        tn=(~is_pred & ~is_true).long().cumsum(0),
        fp=(is_pred & ~is_true).long().cumsum(0),
        fn=(~is_pred & is_true).long().cumsum(0),
    )


def _ratio(num: Tensor, den: Tensor) -> Tensor:
    """``num / den``, NaN where ``den == 0`` (an undefined value, not a zero score)."""
    return torch.where(den != 0, num / torch.where(den != 0, den, 1.0), torch.nan)


def _equations(tp: Tensor, tn: Tensor, fp: Tensor, fn: Tensor) -> dict[str, Tensor]:
    """The paper's four equations on float64 counts; the population is ``TP + TN + FP + FN``
    (``K n`` for summed counts, ``K`` for one class), ``w = (TN + FP) / (TP + FN)``."""
    population = tp + tn + fp + fn
    w = _ratio(tn + fp, tp + fn)
    w = torch.where(w > 0, w, torch.nan)  # w = 0: no negatives yet, TN / w is 0/0
    return {
        "ia": _ratio(tp + tn, population),
        "wia": (w * tp + tn / w) / population,
        "ip": _ratio(tp, tp + fp),
        "cip": _ratio(w * tp, w * tp + fp),
    }


def _per_class_w(tp: Tensor, tn: Tensor, fp: Tensor, fn: Tensor) -> Tensor:
    """``w_c`` = seen negatives / seen positives of each class, 1 while either is 0 (gramuah/ia)."""
    positives, negatives = tp + fn, tn + fp
    defined = (positives > 0) & (negatives > 0)
    return torch.where(defined, negatives / torch.where(defined, positives, 1.0), 1.0)


def _per_class_w_equations(tp: Tensor, tn: Tensor, fp: Tensor, fn: Tensor) -> dict[str, Tensor]:
    """The summed equations with each class's own ``w_c`` inside the sums (``[T, n]`` counts)."""
    w = _per_class_w(tp, tn, fp, fn)
    population = (tp + tn + fp + fn).sum(1)  # K n
    weighted_tp = (w * tp).sum(1)
    summed = _equations(tp.sum(1), tn.sum(1), fp.sum(1), fn.sum(1))
    return {
        "ia": summed["ia"],
        "wia": _ratio(weighted_tp + (tn / w).sum(1), population),
        "ip": summed["ip"],
        "cip": _ratio(weighted_tp, weighted_tp + fp.sum(1)),
    }


def _check_modes(average: str, w_reading: str) -> None:
    if average not in AVERAGES:
        raise ValueError(f"average must be one of {AVERAGES}, got {average!r}")
    if w_reading not in W_READINGS:
        raise ValueError(f"w_reading must be one of {W_READINGS}, got {w_reading!r}")
    if average == "macro" and w_reading != "per_class":
        raise ValueError(
            "average='macro' has one w per class by construction: "
            f"w_reading must be 'per_class', got {w_reading!r}"
        )


def _curves_from_counts(
    counts: OnlineCounts, average: str, w_reading: str = "per_class"
) -> dict[str, Tensor]:
    _check_modes(average, w_reading)
    tp, tn, fp, fn = (c.double() for c in counts)
    if average == "micro" and w_reading == "per_class":
        return _per_class_w_equations(tp, tn, fp, fn)
    if average == "micro":
        return _equations(tp.sum(1), tn.sum(1), fp.sum(1), fn.sum(1))
    per_class = _equations(tp, tn, fp, fn)
    seen = (tp + fn) > 0
    return {k: torch.where(seen, v, torch.nan).nanmean(dim=1) for k, v in per_class.items()}


def online_curves(
    preds: Tensor | np.ndarray,
    target: Tensor | np.ndarray,
    num_classes: int = 4,
    average: str = "micro",
    w_reading: str = "per_class",
) -> dict[str, Tensor]:
    """``{"ia", "wia", "ip", "cip"}``: each ``[T]`` float64, the value at every instant using
    the decisions seen up to it (NaN where undefined; ``average`` and ``w_reading``: see the
    module docstring)."""
    _check_modes(average, w_reading)
    return _curves_from_counts(online_counts(preds, target, num_classes), average, w_reading)


def online_means(curves: dict[str, Tensor]) -> dict[str, Tensor]:
    """The mean over time of each curve (NaN instants left out; NaN for an empty curve)."""
    return {k: v.double().nanmean() for k, v in curves.items()}
