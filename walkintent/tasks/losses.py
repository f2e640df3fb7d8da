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

  ``swap_weight`` (≥ 0, 0 = off) adds ``swap_weight · −log(1 − p_k̄)`` to every window of a
  turn, ``k̄`` the opposite turn, at full weight from the first window. Why: the paper's rule
  never lets a turn right follow a turn left and holds an accepted action 2 s, so a single
  window given to the wrong direction at a turn's start costs the whole turn, while a window
  that keeps walking costs only a little delay. Both losses take it.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import Tensor

from walkintent.data.schema import TURN_LEFT, TURN_RIGHT
from walkintent.vocab import ANTICIPATION_FORGIVE, TEMPORAL_LOSSES

__all__ = [
    "LOSSES",
    "anticipation_loss",
    "clip_cross_entropy",
    "clip_loss",
    "FORGIVE",
    "previous_labels",
    "turn_swap_penalty",
]

#: The losses :func:`clip_loss` knows (the config's ``temporal.loss``).
LOSSES = TEMPORAL_LOSSES
#: What the anticipation loss's ramp may forgive (the config's ``temporal.forgive``).
FORGIVE = ANTICIPATION_FORGIVE


def _flat(logits: Tensor, labels: Tensor, mask: Tensor) -> tuple[Tensor, Tensor]:
    keep = mask.reshape(-1)
    return logits.reshape(-1, logits.shape[-1])[keep], labels.reshape(-1)[keep]


def clip_cross_entropy(
    logits: Tensor, labels: Tensor, mask: Tensor, swap_weight: float = 0.0
) -> Tensor:
    """Mean cross-entropy over the loss windows (plus the ``swap_weight`` term)."""
    flat_logits, flat_labels = _flat(logits, labels, mask)
    loss = F.cross_entropy(flat_logits, flat_labels, reduction="none")
    if swap_weight:
        log_not = _log_not(F.log_softmax(flat_logits, dim=1))
        loss = loss + swap_weight * turn_swap_penalty(log_not, flat_labels)
    return loss.mean()


def _log_not(log_p: Tensor) -> Tensor:
    """``log(1 - p)``, computed stably from ``log p``."""
    return torch.log(-torch.expm1(log_p.clamp(max=-1e-7)))


def turn_swap_penalty(log_not: Tensor, flat_labels: Tensor) -> Tensor:
    """Per window ``[N]``: ``−log(1 − p)`` of the opposite turn on turn windows, 0 elsewhere
    (the ``swap_weight`` term of the module docstring). ``log_not`` ``[N, C]`` is
    ``log(1 − p)`` of every class (:func:`_log_not`), which the anticipation loss has already."""
    opposite = torch.full_like(flat_labels, -1)
    opposite[flat_labels == TURN_RIGHT] = TURN_LEFT
    opposite[flat_labels == TURN_LEFT] = TURN_RIGHT
    is_turn = opposite >= 0
    penalty = -log_not.gather(1, opposite.clamp(min=0)[:, None])[:, 0]
    return torch.where(is_turn, penalty, torch.zeros_like(penalty))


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
    swap_weight: float = 0.0,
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
    log_not = _log_not(log_p)
    wrong = torch.ones_like(log_p).scatter_(1, flat_labels[:, None], 0.0)
    ramp = (since / ramp_s).clamp(max=1.0)[:, None].expand_as(log_p)
    if forgive == "previous":
        previous = previous_labels(labels).reshape(-1)[keep]
        forgiven = F.one_hot(previous.clamp(min=0), log_p.shape[1]).bool()
        forgiven |= (previous < 0)[:, None]
        ramp = torch.where(forgiven, ramp, torch.ones_like(ramp))
    negative = -(log_not * wrong * ramp).sum(dim=1)
    loss = positive + negative
    if swap_weight:
        loss = loss + swap_weight * turn_swap_penalty(log_not, flat_labels)
    return loss.mean()


def clip_loss(
    name: str,
    logits: Tensor,
    labels: Tensor,
    mask: Tensor,
    since_s: Tensor,
    ramp_s: float = 0.64,
    forgive: str = "all",
    swap_weight: float = 0.0,
) -> Tensor:
    """The loss called ``name`` (one of :data:`LOSSES`); ``ramp_s`` and ``forgive`` are the
    anticipation loss's, ``swap_weight`` both's."""
    if swap_weight < 0:
        raise ValueError(f"swap_weight must be >= 0, got {swap_weight}")
    if name == "ce":
        return clip_cross_entropy(logits, labels, mask, swap_weight)
    if name == "anticipation":
        return anticipation_loss(logits, labels, mask, since_s, ramp_s, forgive, swap_weight)
    raise ValueError(f"unknown loss {name!r}; choose one of {', '.join(LOSSES)}")
