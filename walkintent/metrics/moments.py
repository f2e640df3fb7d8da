"""The base of the per-image metrics (segmentation, Grad-CAM focus): each score's float64 sum
and sum of squares over images, states that add across processes (``dist_reduce_fx="sum"``)
and keep memory constant over an epoch, so that ``compute`` gives the mean over images and the
population std (``ddof=0``), the paper's "mean ± std"."""

from __future__ import annotations

import torch
from torch import Tensor
from torchmetrics import Metric


class ScoreMoments(Metric):
    """Sums and sums of squares of the per-image ``score_names``; a subclass registers its own
    counts (``n_images`` at least) before calling :meth:`_add_score_states`."""

    is_differentiable = False
    higher_is_better: bool | None = True
    full_state_update = False

    n_images: Tensor
    #: the per-image scores accumulated as sum / sum of squares
    score_names: tuple[str, ...] = ()

    def _add_score_states(self) -> None:
        for score in self.score_names:
            for suffix in ("sum", "sumsq"):
                self.add_state(
                    f"{score}_{suffix}",
                    default=torch.zeros((), dtype=torch.float64),
                    dist_reduce_fx="sum",
                )

    def _add(self, score: str, values: Tensor) -> None:
        setattr(self, f"{score}_sum", getattr(self, f"{score}_sum") + values.sum())
        setattr(self, f"{score}_sumsq", getattr(self, f"{score}_sumsq") + (values**2).sum())

    def _count(self, score: str) -> Tensor:
        """How many images ``score`` was measured on."""
        return self.n_images

    def _mean_std(self, score: str) -> tuple[Tensor, Tensor]:
        n = self._count(score).double().clamp(min=1)
        mean = getattr(self, f"{score}_sum") / n
        var = (getattr(self, f"{score}_sumsq") / n - mean**2).clamp(min=0)  # ddof=0
        return mean.float(), var.sqrt().float()
