"""Functional core of the binary (leg) segmentation metrics.

* IoU = TP / (TP + FP + FN); Dice = 2TP / ((TP + FP) + (TP + FN)).
* *micro*: TP, FP, FN summed over every pixel of every image, then one ratio;
  *per image*: one ratio per image, then mean and (population, ``ddof=0``) std over images,
  the paper's "mean ± std".
* An image where both the prediction and the target are empty (``TP + FP + FN = 0``) scores
  **1** for both IoU and Dice: nothing to find, nothing found. (Micro scores with no positive
  pixel at all are 1 too.)
* Inputs: bool masks; or floats thresholded at ``threshold`` (``pred >= threshold`` is
  positive). Floats are logits when ``from_logits=True``; with ``from_logits=None`` (default,
  torchmetrics' rule) a float tensor with values outside [0, 1] is taken as logits and passed
  through a sigmoid first. Integer masks must be 0/1. Shapes ``[B, H, W]`` or ``[B, 1, H, W]``.
"""

from __future__ import annotations

import torch
from torch import Tensor

__all__ = [
    "binarize",
    "dice_score",
    "iou_score",
    "per_image_stats",
    "pixel_accuracy",
    "pixel_accuracy_from_counts",
]


def binarize(x: Tensor, threshold: float = 0.5, from_logits: bool | None = None) -> Tensor:
    """A bool mask from bool / 0-1 integer / probability / logit input."""
    if x.dtype == torch.bool:
        return x
    if not x.is_floating_point():
        if x.numel() and (x.min() < 0 or x.max() > 1):
            raise ValueError("integer masks must hold only 0 and 1")
        return x.bool()
    if from_logits is None:
        from_logits = bool(x.numel()) and bool(((x < 0) | (x > 1)).any())
    if from_logits:
        x = x.sigmoid()
    return x >= threshold


def flatten_masks(x: Tensor, name: str = "masks") -> Tensor:
    """``[B, H*W]`` of one-channel maps ``[B, H, W]`` or ``[B, 1, H, W]`` (masks, heatmaps);
    ``name`` says which argument in the error."""
    if x.ndim == 4:
        if x.shape[1] != 1:
            raise ValueError(f"{name} must have 1 channel, got shape {tuple(x.shape)}")
        x = x[:, 0]
    if x.ndim != 3:
        raise ValueError(f"{name} must be [B, H, W] or [B, 1, H, W], got {tuple(x.shape)}")
    return x.reshape(x.shape[0], -1)


def per_image_stats(
    preds: Tensor,
    target: Tensor,
    threshold: float = 0.5,
    from_logits: bool | None = None,
) -> tuple[Tensor, Tensor, Tensor]:
    """Per-image ``(tp, fp, fn)`` counts, each ``[B]`` int64."""
    p = flatten_masks(binarize(preds, threshold, from_logits), "preds")
    t = flatten_masks(binarize(target, 0.5, False), "target")
    if p.shape != t.shape:
        raise ValueError(f"preds {tuple(preds.shape)} and target {tuple(target.shape)} differ")
    tp = (p & t).sum(dim=1)
    fp = (p & ~t).sum(dim=1)
    fn = (~p & t).sum(dim=1)
    return tp, fp, fn


def _iou(tp: Tensor, fp: Tensor, fn: Tensor) -> Tensor:
    den = (tp + fp + fn).double()
    return torch.where(den > 0, tp.double() / torch.where(den > 0, den, 1.0), 1.0)


def _dice(tp: Tensor, fp: Tensor, fn: Tensor) -> Tensor:
    den = ((tp + fp) + (tp + fn)).double()
    return torch.where(den > 0, 2 * tp.double() / torch.where(den > 0, den, 1.0), 1.0)


SCORES = {"iou": _iou, "dice": _dice}


def _score(
    name: str,
    preds: Tensor,
    target: Tensor,
    threshold: float,
    from_logits: bool | None,
    average: str,
) -> Tensor:
    tp, fp, fn = per_image_stats(preds, target, threshold, from_logits)
    fn_ = SCORES[name]
    if average == "micro":
        return fn_(tp.sum(), fp.sum(), fn.sum()).float()
    if average == "image":
        return fn_(tp, fp, fn).mean().float()
    if average == "none":
        return fn_(tp, fp, fn).float()
    raise ValueError(f"average must be 'image', 'micro' or 'none', got {average!r}")


def iou_score(
    preds: Tensor,
    target: Tensor,
    threshold: float = 0.5,
    from_logits: bool | None = None,
    average: str = "image",
) -> Tensor:
    """IoU: mean over images (``"image"``), pooled pixels (``"micro"``) or per image
    (``"none"``)."""
    return _score("iou", preds, target, threshold, from_logits, average)


def dice_score(
    preds: Tensor,
    target: Tensor,
    threshold: float = 0.5,
    from_logits: bool | None = None,
    average: str = "image",
) -> Tensor:
    """Dice: mean over images (``"image"``), pooled pixels (``"micro"``) or per image
    (``"none"``)."""
    return _score("dice", preds, target, threshold, from_logits, average)


def pixel_accuracy_from_counts(pixels: Tensor, fp: Tensor, fn: Tensor) -> Tensor:
    """``(pixels - FP - FN) / pixels`` (1 when there is no pixel), as float32."""
    den = pixels.double()
    right = (pixels - fp.sum() - fn.sum()).double()
    return torch.where(den > 0, right / torch.where(den > 0, den, 1.0), 1.0).float()


def pixel_accuracy(
    preds: Tensor, target: Tensor, threshold: float = 0.5, from_logits: bool | None = None
) -> Tensor:
    """The share of pixels whose binarised prediction equals the mask, pooled over the batch
    (Keras' ``binary_accuracy`` of a segmentation)."""
    tp, fp, fn = per_image_stats(preds, target, threshold, from_logits)
    return pixel_accuracy_from_counts(torch.tensor(preds.numel()), fp, fn)
