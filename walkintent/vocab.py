"""The names a config field may take, each declared once, for the config and its owner alike.

The config (:mod:`walkintent.config`) checks every choice as it is merged, yet the modules that
give the names their meaning (the datasets, the models, the losses, the exporters, the decision
rules, the mask sources) pull in NumPy, OpenCV or torch, which reading a config must not
(``tests/test_layers.py``). So the names live here, in a module that imports nothing, and both
sides import them: a name added here is one the config accepts and the owner must handle.

Two vocabularies grow at run time: the mask sources (:func:`walkintent.masks.registry.
register_mask_source`) and the decision rules (:func:`walkintent.online.rules.register_rule`).
They are :class:`Vocabulary` objects: the built-in names below, plus each name a plug-in
registers, so a plug-in's name is accepted by the config as soon as it is registered.
"""

from __future__ import annotations

from collections.abc import Iterable, Iterator

__all__ = [
    "EXPORT_FORMATS",
    "INPUT_FORMS",
    "INT8_FORMAT",
    "KINEMATIC_SOURCES",
    "LABEL_SOURCES",
    "MASK_REJECTION_RULES",
    "MASK_SOURCES",
    "RULES",
    "TEMPORAL_HEADS",
    "TEMPORAL_INPUTS",
    "TEMPORAL_LOSSES",
    "Vocabulary",
]


class Vocabulary:
    """An ordered set of names that plug-ins extend (``add``); iterates in declaration order."""

    def __init__(self, what: str, builtin: Iterable[str]) -> None:
        self.what = what
        self._names: dict[str, None] = dict.fromkeys(builtin)

    def add(self, name: str) -> None:
        """Accept ``name`` from now on (a registered plug-in); adding a known name is a no-op."""
        self._names[name] = None

    def __contains__(self, name: object) -> bool:
        return name in self._names

    def __iter__(self) -> Iterator[str]:
        return iter(tuple(self._names))

    def __len__(self) -> int:
        return len(self._names)

    def __repr__(self) -> str:
        return f"Vocabulary({self.what!r}, {list(self._names)})"


#: What a window's four frames become (:mod:`walkintent.data.inputs`): dif = last - first,
#: add = their sum.
INPUT_FORMS: tuple[str, ...] = ("dif", "add")
#: What a segmentation-set dataset leaves out around a rejected mask frame
#: (:func:`walkintent.data.sequences.kept_window_starts`).
MASK_REJECTION_RULES: tuple[str, ...] = ("sequence", "window")
#: The per-window labels of approach 4 (:func:`walkintent.data.labels.trial_labels`).
LABEL_SOURCES: tuple[str, ...] = ("joy_snapped", "vel", "later", "onsets")
#: Approach 4's causal heads (:mod:`walkintent.models.temporal`).
TEMPORAL_HEADS: tuple[str, ...] = ("tcn", "gru")
#: Approach 4's clip losses (:func:`walkintent.tasks.losses.clip_loss`).
TEMPORAL_LOSSES: tuple[str, ...] = ("ce", "anticipation")
#: Which wrong classes the anticipation loss forgives right after a change (``temporal.forgive``).
ANTICIPATION_FORGIVE: tuple[str, ...] = ("all", "previous")
#: What approach 4 decodes: the frames through a window encoder, or a kinematic stream alone.
TEMPORAL_INPUTS: tuple[str, ...] = ("frames", "kinematics")
#: Where approach 4's kinematic stream comes from (:mod:`walkintent.kinematics.clips`):
#: measured from depth, or the generator's truth.
KINEMATIC_SOURCES: tuple[str, ...] = ("depth", "truth")
#: The formats :func:`walkintent.export.export_model` writes, in the order it writes them.
EXPORT_FORMATS: tuple[str, ...] = ("torchscript", "export", "onnx")
#: The quantised ONNX export, made from ``onnx`` by :mod:`walkintent.export.int8`.
INT8_FORMAT = "onnx-int8"

#: The mask sources (:mod:`walkintent.masks.registry` builds them; plug-ins add theirs).
MASK_SOURCES = Vocabulary("mask source", ("depth", "silhouette"))
#: The decision rules (:mod:`walkintent.online.rules` builds them; plug-ins add theirs).
RULES = Vocabulary("decision rule", ("paper", "filter", "none"))
