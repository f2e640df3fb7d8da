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

  ``forgive`` says which wrong classes the ramp forgives: ``all`` of them (Aliakbarian et al.),
  or only the ``previous`` action, the one that just ended (:func:`previous_labels`), so that a
  class that is wrong on both sides of the change costs full weight at once. Why: at a stop the
  braking step looks like the slowdown before a turn; forgiving every class lets the network
  give the braking step to a turn at no cost, and a decision rule that holds an accepted action
  (the paper's 2 s) turns that flicker into a late stop. Forgiving only the ending action lets
  it keep walking while the evidence is ambiguous.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import Tensor

from walkintent.vocab import ANTICIPATION_FORGIVE, TEMPORAL_LOSSES

__all__ = [
    "LOSSES",
    "anticipation_loss",
    "clip_cross_entropy",
    "clip_loss",
    "FORGIVE",
    "previous_labels",
]

#: The losses :func:`clip_loss` knows (the config's ``temporal.loss``).
LOSSES = TEMPORAL_LOSSES
#: What the anticipation loss's ramp may forgive (the config's ``temporal.forgive``).
FORGIVE = ANTICIPATION_FORGIVE


def _flat(logits: Tensor, labels: Tensor, mask: Tensor) -> tuple[Tensor, Tensor]:
    keep = mask.reshape(-1)
    return logits.reshape(-1, logits.shape[-1])[keep], labels.reshape(-1)[keep]


def clip_cross_entropy(logits: Tensor, labels: Tensor, mask: Tensor) -> Tensor:
    """Mean cross-entropy over the loss windows."""
    flat_logits, flat_labels = _flat(logits, labels, mask)
    return F.cross_entropy(flat_logits, flat_labels)


def previous_labels(labels: Tensor) -> Tensor:
    """``[B, L]``: the class of the action before each window's own within its clip (the label
    just before the window's run of equal labels), or -1 where that run starts the clip."""
    positions = torch.arange(labels.shape[1], device=labels.device).expand_as(labels)
    changed = torch.zeros_like(labels, dtype=torch.bool)
    changed[:, 1:] = labels[:, 1:] != labels[:, :-1]
    run_start = torch.where(changed, positions, torch.zeros_like(positions)).cummax(dim=1).values
    before = labels.gather(1, (run_start - 1).clamp(min=0))
    return torch.where(run_start > 0, before, torch.full_like(labels, -1))


def anticipation_loss(
    logits: Tensor,
    labels: Tensor,
    mask: Tensor,
    since_s: Tensor,
    ramp_s: float = 0.64,
    forgive: str = "all",
) -> Tensor:
    """Mean of the anticipation-weighted loss over the loss windows (see the module).

    With ``forgive="previous"``, a window whose action began before its clip (no previous class
    in view) forgives every wrong class, as ``"all"`` does; with a warm-up of at least
    ``ramp_s`` (the default TCN's is 2 s) no loss window with a weight below 1 is one of them.
    """
    if ramp_s <= 0:
        raise ValueError(f"ramp_s must be > 0, got {ramp_s}")
    if forgive not in FORGIVE:
        raise ValueError(f"unknown forgive {forgive!r}; choose one of {', '.join(FORGIVE)}")
    flat_logits, flat_labels = _flat(logits, labels, mask)
    keep = mask.reshape(-1)
    since = since_s.reshape(-1)[keep].to(flat_logits.dtype)
    log_p = F.log_softmax(flat_logits, dim=1)
    positive = -log_p.gather(1, flat_labels[:, None])[:, 0]
    # log(1 - p_k), computed stably from log p_k
    log_not = torch.log(-torch.expm1(log_p.clamp(max=-1e-7)))
    wrong = torch.ones_like(log_p).scatter_(1, flat_labels[:, None], 0.0)
    ramp = (since / ramp_s).clamp(max=1.0)[:, None].expand_as(log_p)
    if forgive == "previous":
        previous = previous_labels(labels).reshape(-1)[keep]
        forgiven = F.one_hot(previous.clamp(min=0), log_p.shape[1]).bool()
        forgiven |= (previous < 0)[:, None]
        ramp = torch.where(forgiven, ramp, torch.ones_like(ramp))
    negative = -(log_not * wrong * ramp).sum(dim=1)
    return (positive + negative).mean()


def clip_loss(
    name: str,
    logits: Tensor,
    labels: Tensor,
    mask: Tensor,
    since_s: Tensor,
    ramp_s: float = 0.64,
    forgive: str = "all",
) -> Tensor:
    """The loss called ``name`` (one of :data:`LOSSES`); ``ramp_s`` and ``forgive`` are the
    anticipation loss's."""
    if name == "ce":
        return clip_cross_entropy(logits, labels, mask)
    if name == "anticipation":
        return anticipation_loss(logits, labels, mask, since_s, ramp_s, forgive)
    raise ValueError(f"unknown loss {name!r}; choose one of {', '.join(LOSSES)}")
