"""LightningModules for the paper's approaches; each takes the network as an ``nn.Module``.

- :class:`IntentClassifier`: approaches 1 and 2 and the light backbones (SGD, cross-entropy).
- :class:`LegSegmenter`: approach 3, stage 1 (UNET, Adam, binary cross-entropy).
- :class:`EncoderClassifier`: approach 3, stage 2 (the trained UNET's encoder classifies).
- :class:`TemporalClassifier`: approach 4 (a causal temporal decoder on whole-trial clips).
"""

from walkintent.tasks.classification import IntentClassifier
from walkintent.tasks.encoder import EncoderClassifier
from walkintent.tasks.segmentation import LegSegmenter
from walkintent.tasks.temporal import TemporalClassifier

__all__ = ["EncoderClassifier", "IntentClassifier", "LegSegmenter", "TemporalClassifier"]
