"""Approach 4 on kinematics: a causal decoder over a per-tick stream of leg kinematics, no CNN.

Input: one feature vector per 15 Hz tick (:mod:`walkintent.kinematics.features`: feet, shanks,
inter-foot distance and their velocities, measured from depth or, on synthetic data, the
generator's truth), ``NaN`` where the tick is not valid (depth missing, mask failed). The decoder

1. standardises each feature with the training split's mean and standard deviation (buffers,
   so an exported file carries them) and puts 0 where a value is ``NaN``;
2. appends one validity flag per feature (1 valid, 0 missing), so the head can tell "no
   measurement" from "a measurement at the mean";
3. runs the same causal heads as the window encoder's (:class:`~walkintent.models.temporal.
   CausalConvHead` or :class:`~walkintent.models.temporal.GRUHead`) over the ticks;
4. with ``min_valid`` > 0, answers "no measurement" at a tick where less than that share of
   the features is valid: all-zero logits, the uniform distribution, instead of the head's
   guess.  Why: a depth camera in sunlight loses whole seconds of depth, and over a receptive
   field of nothing but missing values the head outputs one fixed vector whose argmax is an
   arbitrary class (turn right on the default dataset), which a rule then accepts as a command.
   The uniform output carries no evidence, so the filter rule's update is a pure prediction
   (it keeps its belief) and the paper rule, which sees no unique argmax, keeps its action
   (:meth:`walkintent.online.PostProcessor.decide`).  On the synthetic data a tick's valid
   share is either about 1 or 0 (docs/training.md), so the gate acts on outages only.

It has the interface of :class:`~walkintent.models.temporal.TemporalDecoder` (``forward`` over a
clip ``[B, L, F]``, ``step`` over one tick ``[B, F]`` with the head's state, ``initial_state``),
so the same training task, streaming wrapper and per-step export serve both. A few thousand
parameters: a step costs microseconds on a walker's CPU.
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
from torch import Tensor, nn

from walkintent.errors import ConfigError
from walkintent.models.registry import register_model
from walkintent.models.temporal import CausalConvHead, GRUHead

__all__ = ["KinematicDecoder", "kinematic_decoder"]


class KinematicDecoder(nn.Module):
    """Standardise, flag missing values, causal head (see the module)."""

    def __init__(
        self, num_features: int, head: nn.Module, mean: Tensor | None = None,
        std: Tensor | None = None, min_valid: float = 0.0,
    ) -> None:  # fmt: skip
        super().__init__()
        if num_features < 1:
            raise ConfigError("the kinematic decoder needs at least one feature")
        if not 0.0 <= min_valid <= 1.0:
            raise ConfigError(
                f"the kinematic decoder's min_valid must be in [0, 1], got {min_valid}"
            )
        self.num_features = num_features
        self.min_valid = float(min_valid)
        self.head = head
        self.register_buffer("mean", torch.zeros(num_features) if mean is None else mean.float())
        self.register_buffer("std", torch.ones(num_features) if std is None else std.float())

    @property
    def receptive_field(self) -> int | None:
        """Ticks one decision depends on (None: unbounded, the GRU)."""
        return getattr(self.head, "receptive_field", None)

    def set_normalisation(
        self, mean: Sequence[float] | Tensor, std: Sequence[float] | Tensor
    ) -> None:
        """The training split's per-feature mean and standard deviation (std 0 is taken as 1)."""
        mean_t = torch.as_tensor(mean, dtype=torch.float32).reshape(self.num_features)
        std_t = torch.as_tensor(std, dtype=torch.float32).reshape(self.num_features)
        std_t = torch.where(std_t > 1e-8, std_t, torch.ones_like(std_t))
        self.mean.copy_(mean_t)
        self.std.copy_(std_t)

    def encode(self, features: Tensor) -> Tensor:
        """``[..., F]`` raw features (NaN = missing) → ``[..., 2F]``: standardised, and flags."""
        valid = features == features  # False exactly where NaN (exports as Equal)
        z = torch.where(valid, (features - self.mean) / self.std, torch.zeros_like(features))
        return torch.cat([z, valid.to(features.dtype)], dim=-1)

    def gate(self, encoded: Tensor, logits: Tensor) -> Tensor:
        """``logits [..., C]`` where at least ``min_valid`` of the tick's features are valid,
        else zeros ("no measurement": the uniform distribution); ``min_valid`` 0 passes every
        tick. ``encoded [..., 2F]`` is :meth:`encode`'s output, whose flags (its last ``F``
        values, 1 valid and 0 missing) give the share, so validity is found once per tick."""
        if self.min_valid <= 0.0:
            return logits
        measured = encoded[..., self.num_features :].mean(dim=-1, keepdim=True)
        return torch.where(measured >= self.min_valid, logits, torch.zeros_like(logits))

    def initial_state(self, batch: int = 1, device: torch.device | None = None) -> Tensor:
        """The head's state at the start of a stream (zeros)."""
        return torch.zeros(self.head.state_shape(batch), device=device)

    def forward_with_state(
        self, clips: Tensor, state: Tensor | None = None
    ) -> tuple[Tensor, Tensor]:
        """``clips [B, L, F]`` → logits ``[B, L, C]`` and the state after the last tick."""
        if state is None:
            state = self.initial_state(clips.shape[0], clips.device).to(clips.dtype)
        encoded = self.encode(clips)
        logits, state = self.head(encoded, state)
        return self.gate(encoded, logits), state

    def forward(self, clips: Tensor) -> Tensor:
        """``clips [B, L, F]`` → logits ``[B, L, C]``, from the start-of-stream state."""
        return self.forward_with_state(clips)[0]

    def step(self, features: Tensor, state: Tensor) -> tuple[Tensor, Tensor]:
        """One tick ``[B, F]`` and the state → logits ``[B, C]`` and the new state."""
        encoded = self.encode(features)
        logits, state = self.head(encoded[:, None], state)
        return self.gate(encoded, logits[:, 0]), state

    def example_clip(self, steps: int, generator: torch.Generator) -> Tensor:
        """A random clip ``[1, steps, F]`` with some missing values and, from its middle on,
        every third tick missing whole (an outage, so the export checks see the gate)."""
        clip = torch.randn((1, steps, self.num_features), generator=generator)
        missing = torch.rand((1, steps, self.num_features), generator=generator) < 0.1
        outage = torch.zeros((1, steps, 1), dtype=torch.bool)
        outage[:, steps // 2 :: 3] = True
        return torch.where(missing | outage, torch.full_like(clip, float("nan")), clip)


@register_model()
def kinematic_decoder(
    num_features: int = 1,
    num_classes: int = 4,
    *,
    head: str = "tcn",
    hidden: int = 64,
    layers: int = 3,
    kernel: int = 3,
    dropout: float = 0.1,
    tbptt_steps: int = 8,
    min_valid: float = 0.0,
    **_: object,
) -> KinematicDecoder:
    """Approach 4 without a CNN: ``num_features`` kinematic features per tick, a causal ``head``
    (``tcn`` or ``gru``) over their standardised values and validity flags, and "no
    measurement" (uniform) where less than ``min_valid`` of a tick's features are valid (0:
    never). Other keywords (the window models' ``in_channels``, ``weights``) are accepted and
    ignored."""
    in_features = 2 * num_features
    if head == "tcn":
        module: nn.Module = CausalConvHead(
            in_features, num_classes, hidden, layers, kernel, dropout
        )
    elif head == "gru":
        module = GRUHead(in_features, num_classes, hidden, layers, dropout, tbptt_steps)
    else:
        raise ConfigError(f"unknown temporal head {head!r}; choose one of tcn, gru")
    return KinematicDecoder(num_features, module, min_valid=min_valid)
