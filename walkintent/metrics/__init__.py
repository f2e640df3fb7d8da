"""Metrics of the paper's tables, as torchmetrics objects with functional cores.

Classification: :class:`IntentMetrics` gives ``acc, precision,
recall, f1`` (the paper's F1 = harmonic mean of macro P and R), ``macro_f1, wrong_pct,
confusion``, and ``precision_keras, recall_keras, f1_keras`` (:class:`KerasPrecision` …: micro
over the probabilities thresholded at 0.5, what the paper's tables report). Grad-CAM focus:
:class:`CamMaskDice`, :class:`CamMaskIoU`, :class:`CamMaskFocus`.
Segmentation: :class:`BinaryIoU`, :class:`BinaryDice`, :class:`SegmentationMetrics`.
Online detection over a trial stream: :class:`OnlineIntentMetrics` gives ``ia, wia, ip, cip``.
Per-frame ranking of the probabilities: :class:`FrameMeanAveragePrecision` gives ``map, ap``.
"""

from walkintent.metrics import functional
from walkintent.metrics.classification import (
    IntentAccuracy,
    IntentConfusionMatrix,
    IntentMetrics,
    KerasF1,
    KerasPrecision,
    KerasRecall,
    MacroF1,
    MacroPrecision,
    MacroRecall,
    PaperF1,
)
from walkintent.metrics.detection import FrameMeanAveragePrecision
from walkintent.metrics.focus import CamMaskDice, CamMaskFocus, CamMaskIoU
from walkintent.metrics.online import OnlineIntentMetrics
from walkintent.metrics.segmentation import BinaryDice, BinaryIoU, SegmentationMetrics

__all__ = [
    "BinaryDice",
    "BinaryIoU",
    "CamMaskDice",
    "CamMaskFocus",
    "CamMaskIoU",
    "FrameMeanAveragePrecision",
    "IntentAccuracy",
    "IntentConfusionMatrix",
    "IntentMetrics",
    "KerasF1",
    "KerasPrecision",
    "KerasRecall",
    "MacroF1",
    "MacroPrecision",
    "MacroRecall",
    "OnlineIntentMetrics",
    "PaperF1",
    "SegmentationMetrics",
    "functional",
]
