"""Per-window losses of approach 4, on clips: ``logits [B, L, C]``, ``labels [B, L]``.

Only the windows of ``mask`` (``[B, L]`` bool) count: a clip's warm-up windows give a causal
head its history and carry no loss (see :class:`walkintent.data.clips.ClipDataset`).

* :func:`clip_cross_entropy` — the mean cross-entropy over the loss windows.
* :func:`anticipation_loss` — an early-detection loss after Aliakbarian et al. (2017,
  "Encouraging LSTMs to anticipate actions very early", cited by the paper). With ``p`` the
  softmax, ``c`` the window's class and ``τ`` the seconds since its action began
  (``since_s``), each window costs

      − log p_c − w(τ) · Σ_{k ≠ c} log(1 − p_k),   w(τ) = min(1, τ / ramp_s).

  The correct class is always pushed up at full weight, from the first window after a
  transition; a wrong class (typically the action that just ended) is penalised less right after
  the change and fully once the action has lasted ``ramp_s`` (0.64 s, the paper's delay budget,
  by default). Aliakbarian et al. grow the same weight with the time since the start of the
  sequence; a walker's trial is one long sequence of actions, so here the clock restarts at every
  transition. The first action of a trial (no transition before it) has ``τ`` large, so full
  weight.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import Tensor

from walkintent.vocab import TEMPORAL_LOSSES

__all__ = ["LOSSES", "anticipation_loss", "clip_cross_entropy", "clip_loss"]

#: The losses :func:`clip_loss` knows (the config's ``temporal.loss``).
LOSSES = TEMPORAL_LOSSES


def _flat(logits: Tensor, labels: Tensor, mask: Tensor) -> tuple[Tensor, Tensor]:
    keep = mask.reshape(-1)
    return logits.reshape(-1, logits.shape[-1])[keep], labels.reshape(-1)[keep]


def clip_cross_entropy(logits: Tensor, labels: Tensor, mask: Tensor) -> Tensor:
    """Mean cross-entropy over the loss windows."""
    flat_logits, flat_labels = _flat(logits, labels, mask)
    return F.cross_entropy(flat_logits, flat_labels)


def anticipation_loss(
    logits: Tensor, labels: Tensor, mask: Tensor, since_s: Tensor, ramp_s: float = 0.64
) -> Tensor:
    """Mean of the anticipation-weighted loss over the loss windows (see the module)."""
    if ramp_s <= 0:
        raise ValueError(f"ramp_s must be > 0, got {ramp_s}")
    flat_logits, flat_labels = _flat(logits, labels, mask)
    since = since_s.reshape(-1)[mask.reshape(-1)].to(flat_logits.dtype)
    log_p = F.log_softmax(flat_logits, dim=1)
    positive = -log_p.gather(1, flat_labels[:, None])[:, 0]
    # log(1 - p_k), computed stably from log p_k
    log_not = torch.log(-torch.expm1(log_p.clamp(max=-1e-7)))
    wrong = torch.ones_like(log_p).scatter_(1, flat_labels[:, None], 0.0)
    weight = (since / ramp_s).clamp(max=1.0)
    negative = -(log_not * wrong).sum(dim=1) * weight
    return (positive + negative).mean()


def clip_loss(
    name: str,
    logits: Tensor,
    labels: Tensor,
    mask: Tensor,
    since_s: Tensor,
    ramp_s: float = 0.64,
) -> Tensor:
    """The loss called ``name`` (one of :data:`LOSSES`)."""
    if name == "ce":
        return clip_cross_entropy(logits, labels, mask)
    if name == "anticipation":
        return anticipation_loss(logits, labels, mask, since_s, ramp_s)
    raise ValueError(f"unknown loss {name!r}; choose one of {', '.join(LOSSES)}")
