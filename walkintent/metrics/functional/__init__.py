"""Functional forms of the metrics (plain functions of tensors; the classes accumulate)."""

from walkintent.metrics.functional import classification

# The classification functions are listed once, in ``classification.__all__``.
from walkintent.metrics.functional.classification import *  # noqa: F403
from walkintent.metrics.functional.detection import (
    average_precision,
    frame_average_precision,
)
from walkintent.metrics.functional.focus import (
    cam_mask_scores,
    motion_intensity,
    motion_soft_dice,
    outside_mask_share,
)
from walkintent.metrics.functional.online import (
    OnlineCounts,
    online_counts,
    online_curves,
    online_means,
)
from walkintent.metrics.functional.segmentation import (
    binarize,
    dice_score,
    iou_score,
    per_image_stats,
)

__all__ = [
    "OnlineCounts",
    "average_precision",
    "binarize",
    "cam_mask_scores",
    "dice_score",
    "frame_average_precision",
    "iou_score",
    "motion_intensity",
    "motion_soft_dice",
    "online_counts",
    "online_curves",
    "online_means",
    "outside_mask_share",
    "per_image_stats",
]
__all__ += classification.__all__
