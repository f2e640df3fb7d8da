"""Functional core of the Grad-CAM focus measures (does the network look at the person?).

Inputs: ``heatmap`` in ``[0, 1]`` (Grad-CAM, max-normalised per image) and ``mask`` (the
person's silhouette, 0/1), both ``[B, H, W]`` or ``[B, 1, H, W]``. Every measure is **per
image**; the metric classes average them over images (mean ± population std, ``ddof=0``).

* **Paper's measure (default)**: the heatmap is binarised at ``threshold`` (``heatmap >=
  threshold``, default 0.5) and compared with the mask: Dice = 2TP / (2TP + FP + FN),
  IoU = TP / (TP + FP + FN). Both empty → 1 (as :mod:`.segmentation`).
* **Outside share** (beyond the paper, "false-positive focus"): the share of the heatmap's mass
  that lies outside the mask, ``sum(h * (1 - m)) / sum(h)``; 0 for an all-zero heatmap.
* **Motion-weighted soft Dice** (beyond the paper, "human motion mask"): the mask weighted by
  the input's motion intensity ``w`` (``[B, H, W]``, see :func:`motion_intensity`),
  ``g = m * w / max(m * w)``, compared with the *soft* heatmap:
  ``2 sum(h g) / (sum(h) + sum(g))``; 1 when both are all zero.
"""

from __future__ import annotations

import torch
from torch import Tensor

from walkintent.metrics.functional.segmentation import SCORES, flatten_masks, per_image_stats

__all__ = [
    "cam_mask_scores",
    "motion_intensity",
    "motion_soft_dice",
    "outside_mask_share",
]


def _flat(x: Tensor, name: str) -> Tensor:
    return flatten_masks(x, name).double()


def cam_mask_scores(heatmap: Tensor, mask: Tensor, threshold: float = 0.5) -> dict[str, Tensor]:
    """Per-image ``{"dice": [B], "iou": [B]}`` (float64) of the binarised heatmap vs the mask."""
    tp, fp, fn = per_image_stats(heatmap.float(), mask, threshold, from_logits=False)
    return {"dice": SCORES["dice"](tp, fp, fn), "iou": SCORES["iou"](tp, fp, fn)}


def outside_mask_share(heatmap: Tensor, mask: Tensor) -> Tensor:
    """Per-image share ``[B]`` of the heatmap mass outside the mask (0 for an empty heatmap)."""
    h, m = _flat(heatmap, "heatmap"), (_flat(mask, "mask") >= 0.5).double()
    if h.shape != m.shape:
        raise ValueError(f"heatmap {tuple(heatmap.shape)} and mask {tuple(mask.shape)} differ")
    total = h.sum(dim=1)
    outside = (h * (1 - m)).sum(dim=1)
    return torch.where(total > 0, outside / torch.where(total > 0, total, 1.0), 0.0)


def motion_intensity(image: Tensor, input_form: str = "dif") -> Tensor:
    """Per-pixel motion intensity ``[B, H, W]`` of network inputs ``[B, C, H, W]`` in [0, 1].

    * ``dif`` (0.5 = no change): ``mean_c |x - 0.5|``, the mean absolute frame difference.
    * ``add`` (the sum of the frames, so static background is bright too): the deviation from
      the image's static background, estimated per image and channel by the **median** over
      pixels (the person covers a minority of the frame): ``mean_c |x - median_c(x)|``. This
      is a heuristic: a blurred moving leg differs from the background, a static one does not.
    """
    if image.ndim != 4:
        raise ValueError(f"image must be [B, C, H, W], got {tuple(image.shape)}")
    x = image.double()
    if input_form == "dif":
        ref = torch.full_like(x[:, :, :1, :1], 0.5)
    elif input_form == "add":
        ref = x.flatten(2).median(dim=2).values[:, :, None, None]
    else:
        raise ValueError(f"input_form must be 'dif' or 'add', got {input_form!r}")
    return (x - ref).abs().mean(dim=1)


def motion_soft_dice(heatmap: Tensor, mask: Tensor, motion: Tensor) -> Tensor:
    """Per-image soft Dice ``[B]`` of the heatmap vs the motion-weighted mask (see module doc)."""
    h, m = _flat(heatmap, "heatmap"), (_flat(mask, "mask") >= 0.5).double()
    w = _flat(motion, "motion")
    if not (h.shape == m.shape == w.shape):
        raise ValueError("heatmap, mask and motion must have the same size")
    g = m * w
    peak = g.amax(dim=1, keepdim=True)
    g = torch.where(peak > 0, g / torch.where(peak > 0, peak, 1.0), 0.0)
    den = h.sum(dim=1) + g.sum(dim=1)
    return torch.where(den > 0, 2 * (h * g).sum(dim=1) / torch.where(den > 0, den, 1.0), 1.0)
