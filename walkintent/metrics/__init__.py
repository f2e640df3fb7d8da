"""Metrics of the paper's tables, as torchmetrics objects with functional cores.

Classification: :class:`IntentMetrics` gives ``acc, precision,
recall, f1`` (the paper's F1 = harmonic mean of macro P and R), ``macro_f1, wrong_pct,
confusion``, and ``precision_keras, recall_keras, f1_keras`` (:class:`KerasPrecision` …: micro
over the probabilities thresholded at 0.5, what the paper's tables report). Grad-CAM focus:
:class:`CamMaskDice`, :class:`CamMaskIoU`, :class:`CamMaskFocus`.
Segmentation: :class:`BinaryIoU`, :class:`BinaryDice`, :class:`SegmentationMetrics`.
Online detection over a trial stream: :class:`OnlineIntentMetrics` gives ``ia, wia, ip, cip``.
Per-frame ranking of the probabilities: :class:`FrameMeanAveragePrecision` gives ``map, ap``.
A LightningModule of one's own that may run under ``ddp_spawn`` on CPU calls
:func:`unshare_metric_states` in its ``setup`` (as walkintent's do).
"""

from walkintent.metrics import classification, functional

# The classification metrics are listed once, in ``classification.__all__`` (torchvision's habit).
from walkintent.metrics.classification import *  # noqa: F403
from walkintent.metrics.detection import FrameMeanAveragePrecision
from walkintent.metrics.focus import CamMaskDice, CamMaskFocus, CamMaskIoU
from walkintent.metrics.online import OnlineIntentMetrics
from walkintent.metrics.segmentation import BinaryDice, BinaryIoU, SegmentationMetrics
from walkintent.metrics.states import unshare_metric_states

__all__ = [
    "BinaryDice",
    "BinaryIoU",
    "CamMaskDice",
    "CamMaskFocus",
    "CamMaskIoU",
    "FrameMeanAveragePrecision",
    "OnlineIntentMetrics",
    "SegmentationMetrics",
    "functional",
    "unshare_metric_states",
]
__all__ += classification.__all__
