"""Which cell of a study goes on to the trial simulations.

The paper chose its final model on classification *and* focus together (ResNet-50 with attention
on cropped ADD: among the best validation F1 and the most human-centred Grad-CAMs). As a rule a
program can apply:

1. the highest validation F1 wins;
2. cells within :data:`F1_TIE` of it (0.01 percentage point, the precision of the paper's tables)
   are tied, and the tie goes to the highest mean focus Dice on validation;
3. a remaining tie goes to the cell that comes first in the grid's order.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

__all__ = ["F1_TIE", "Candidate", "select_best"]

#: Validation F1 differences up to this are ties (0.01 % in the paper's percentages).
F1_TIE = 1e-4


@dataclass(frozen=True)
class Candidate:
    """What the rule looks at, for one finished cell (in grid order)."""

    name: str
    val_f1: float
    focus_dice: float | None


def select_best(candidates: Sequence[Candidate], tie: float = F1_TIE) -> Candidate | None:
    """The cell the rule of the module doc picks; None when there is no candidate."""
    if not candidates:
        return None
    top = max(c.val_f1 for c in candidates)
    tied = [c for c in candidates if c.val_f1 >= top - tie]
    # max() keeps the first of equal keys, i.e. the earliest cell in the grid's order.
    return max(tied, key=lambda c: -1.0 if c.focus_dice is None else c.focus_dice)
