"""Functional forms of the metrics (plain functions of tensors; the classes accumulate)."""

from walkintent.metrics.functional.classification import (
    accuracy,
    confusion_matrix,
    keras_f1,
    keras_precision,
    keras_recall,
    macro_f1,
    macro_precision,
    macro_recall,
    paper_f1,
)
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
    "accuracy",
    "average_precision",
    "binarize",
    "cam_mask_scores",
    "confusion_matrix",
    "dice_score",
    "frame_average_precision",
    "iou_score",
    "keras_f1",
    "keras_precision",
    "keras_recall",
    "macro_f1",
    "macro_precision",
    "macro_recall",
    "motion_intensity",
    "motion_soft_dice",
    "online_counts",
    "online_curves",
    "online_means",
    "outside_mask_share",
    "paper_f1",
    "per_image_stats",
]
