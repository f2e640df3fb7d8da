"""Human (leg) masks from depth frames, with per-frame quality control.

:mod:`walkintent.masks.depth` isolates the user (floor plane and background removed, central
components kept), :mod:`walkintent.masks.quality` repairs minor defects and rejects corrupted
frames, :mod:`walkintent.masks.source` combines both per trial (the ``"depth"`` mask source),
:mod:`walkintent.masks.registry` names the mask sources the frame cache
(:mod:`walkintent.data.cache`) can store and :mod:`walkintent.masks.report` summarises a dataset.
"""

from walkintent.masks.depth import DepthMaskConfig, depth_masks, fit_floor_ransac, known_floor
from walkintent.masks.quality import KEPT, REJECTED, REPAIRED, QualityConfig, classify

__all__ = [
    "KEPT",
    "REJECTED",
    "REPAIRED",
    "DepthMaskConfig",
    "QualityConfig",
    "classify",
    "depth_masks",
    "fit_floor_ransac",
    "known_floor",
]
