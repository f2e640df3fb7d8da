"""Approach 4: a per-window encoder and a causal temporal head over the recent windows.

The paper's networks decide from one 4-frame window and never see a transition in training.
Here every 15 Hz window of a whole trial is encoded by a registered backbone (the same
``BackboneClassifier`` as approaches 1 and 2: its pooled features and its own 4 logits), and a
**causal** head turns the sequence of encodings into one decision per window, looking only at
the current and past windows. Two heads:

* :class:`CausalConvHead` (``tcn``): a projection to ``hidden`` channels, then ``layers``
  residual causal convolutions with kernel ``k`` and dilations 1, 2, 4, …; its receptive field
  is ``1 + (k - 1) · (2^layers - 1)`` windows (15 for k = 3, 3 layers: one second). Its state
  for streaming is, per layer, the last ``(k - 1) · dilation`` inputs of that layer, so a step
  computes exactly what the clip forward computes at that position.
* :class:`GRUHead` (``gru``): a projection, a stacked GRU that carries its hidden state, a
  linear layer. Training clips back-propagate through at most ``tbptt_steps`` steps (the state is
  detached in between: truncated back-propagation through time).

Streaming costs the same at every step: :meth:`TemporalDecoder.step` encodes one new window and
updates the head's state (``(window [B, 3, S, S], state) → (logits [B, C], state)``);
:class:`TemporalStep` is that step as a module, the form the exports take, and
:class:`StatefulModel` carries the state between calls for the online decoder.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

import torch
from torch import Tensor, nn

from walkintent.errors import ConfigError
from walkintent.models.registry import get_model, register_model
from walkintent.vocab import TEMPORAL_HEADS

__all__ = [
    "CausalConvHead",
    "GRUHead",
    "StatefulModel",
    "TemporalDecoder",
    "TemporalStep",
    "load_encoder",
    "stateful_model",
    "temporal_decoder",
]


class CausalConvHead(nn.Module):
    """Residual dilated causal 1-D convolutions over the window encodings (see the module).

    State: ``[B, hidden, sum_l (kernel - 1) · 2^l]``, the past inputs of every layer, oldest
    first, layer after layer; zeros at the start of a stream (= the zero padding of a clip).
    """

    def __init__(
        self,
        in_features: int,
        num_classes: int = 4,
        hidden: int = 128,
        layers: int = 3,
        kernel: int = 3,
        dropout: float = 0.1,
    ) -> None:
        super().__init__()
        if layers < 1 or kernel < 2 or hidden < 1:
            raise ConfigError("tcn head: layers >= 1, kernel >= 2 and hidden >= 1 required")
        self.hidden = hidden
        self.kernel = kernel
        self.dilations = [2**i for i in range(layers)]
        self.pads = [(kernel - 1) * d for d in self.dilations]
        self.proj = nn.Linear(in_features, hidden)
        self.convs = nn.ModuleList(
            nn.Conv1d(hidden, hidden, kernel, dilation=d) for d in self.dilations
        )
        self.act = nn.ReLU()
        self.dropout = nn.Dropout(dropout)
        self.out = nn.Linear(hidden, num_classes)

    @property
    def receptive_field(self) -> int:
        """Windows that influence one decision (the current one included)."""
        return 1 + sum(self.pads)

    def state_shape(self, batch: int) -> tuple[int, ...]:
        return (batch, self.hidden, sum(self.pads))

    def forward(self, x: Tensor, state: Tensor) -> tuple[Tensor, Tensor]:
        """``x [B, L, F]`` and the state → logits ``[B, L, C]`` and the new state."""
        h = self.proj(x).transpose(1, 2)  # [B, H, L]
        kept: list[Tensor] = []
        offset = 0
        for conv, pad in zip(self.convs, self.pads, strict=True):
            past = state[:, :, offset : offset + pad]
            offset += pad
            inp = torch.cat([past, h], dim=2)
            kept.append(inp[:, :, inp.shape[2] - pad :])
            h = h + self.dropout(self.act(conv(inp)))
        logits = self.out(h.transpose(1, 2))
        return logits, torch.cat(kept, dim=2)


class GRUHead(nn.Module):
    """A projection, a stacked GRU and a linear layer. State: ``[layers, B, hidden]``.

    ``tbptt_steps``: while training, the hidden state is detached every ``tbptt_steps`` windows,
    so gradients flow through at most that many recurrent steps.
    """

    def __init__(
        self,
        in_features: int,
        num_classes: int = 4,
        hidden: int = 128,
        layers: int = 1,
        dropout: float = 0.1,
        tbptt_steps: int = 8,
    ) -> None:
        super().__init__()
        if layers < 1 or hidden < 1 or tbptt_steps < 1:
            raise ConfigError("gru head: layers, hidden and tbptt_steps must be >= 1")
        self.hidden = hidden
        self.layers = layers
        self.tbptt_steps = tbptt_steps
        self.proj = nn.Linear(in_features, hidden)
        self.gru = nn.GRU(
            hidden, hidden, num_layers=layers, batch_first=True,
            dropout=dropout if layers > 1 else 0.0,
        )  # fmt: skip
        self.dropout = nn.Dropout(dropout)
        self.out = nn.Linear(hidden, num_classes)

    #: The GRU sees every past window.
    receptive_field: int | None = None

    def state_shape(self, batch: int) -> tuple[int, ...]:
        return (self.layers, batch, self.hidden)

    def forward(self, x: Tensor, state: Tensor) -> tuple[Tensor, Tensor]:
        """``x [B, L, F]`` and the state → logits ``[B, L, C]`` and the new state."""
        h = torch.relu(self.proj(x))
        if self.training and h.shape[1] > self.tbptt_steps:
            outputs = []
            for start in range(0, h.shape[1], self.tbptt_steps):
                chunk, state = self.gru(h[:, start : start + self.tbptt_steps], state)
                outputs.append(chunk)
                state = state.detach()
            y = torch.cat(outputs, dim=1)
        else:
            y, state = self.gru(h, state)
        return self.out(self.dropout(y)), state


class TemporalDecoder(nn.Module):
    """Encoder (per window) + causal head (over windows): clips in, one decision per window.

    ``encoder`` is a :class:`~walkintent.models.BackboneClassifier`; each window's encoding is its
    pooled features concatenated with its own logits (so an encoder initialised from an
    approach-1/2 run hands the head its per-window opinion from the first step).
    """

    def __init__(self, encoder: nn.Module, head: nn.Module) -> None:
        super().__init__()
        self.encoder = encoder
        self.head = head

    @property
    def receptive_field(self) -> int | None:
        """Windows one decision depends on (None: unbounded, the GRU)."""
        return getattr(self.head, "receptive_field", None)

    def encode(self, images: Tensor) -> Tensor:
        """``[N, 3, S, S]`` → ``[N, features + classes]``."""
        maps = self.encoder.forward_features(images)
        pooled = self.encoder.pool(maps).flatten(1)
        logits = self.encoder.fc(self.encoder.dropout(pooled))
        return torch.cat([pooled, logits], dim=1)

    def initial_state(self, batch: int = 1, device: torch.device | None = None) -> Tensor:
        """The head's state at the start of a stream (zeros)."""
        return torch.zeros(self.head.state_shape(batch), device=device)

    def forward_with_state(
        self, clips: Tensor, state: Tensor | None = None
    ) -> tuple[Tensor, Tensor]:
        """``clips [B, L, 3, S, S]`` → logits ``[B, L, C]`` and the state after the last window."""
        b, length = clips.shape[:2]
        codes = self.encode(clips.reshape(b * length, *clips.shape[2:])).reshape(b, length, -1)
        if state is None:
            state = self.initial_state(b, clips.device).to(codes.dtype)
        return self.head(codes, state)

    def forward(self, clips: Tensor) -> Tensor:
        """``clips [B, L, 3, S, S]`` → logits ``[B, L, C]``, from the start-of-stream state."""
        return self.forward_with_state(clips)[0]

    def step(self, window: Tensor, state: Tensor) -> tuple[Tensor, Tensor]:
        """One new window ``[B, 3, S, S]`` and the state → logits ``[B, C]`` and the new state."""
        logits, state = self.head(self.encode(window)[:, None], state)
        return logits[:, 0], state


class TemporalStep(nn.Module):
    """:meth:`TemporalDecoder.step` as a module: ``(window, state) → (logits, state)``.

    The form every export of approach 4 takes, so a client without walkintent runs it with a
    zero state of the shape the contract gives and feeds each returned state back in.
    """

    def __init__(self, decoder: nn.Module) -> None:
        super().__init__()
        self.decoder = decoder  # a TemporalDecoder or a KinematicDecoder (same step)

    def forward(self, window: Tensor, state: Tensor) -> tuple[Tensor, Tensor]:
        return self.decoder.step(window, state)


class StatefulModel:
    """A per-step model made to look like a window → logits callable, for the online decoder.

    ``step(window, state) -> (logits, state)`` is an eager :class:`TemporalStep`, a loaded
    TorchScript / ``torch.export`` / ONNX file of one; the state is kept between calls and
    :meth:`reset` (a new stream) puts back ``initial_state``.
    """

    def __init__(self, step: Callable[[Tensor, Tensor], Any], initial_state: Tensor) -> None:
        self.step = step
        self.initial_state = initial_state.detach().clone()
        self.state = self.initial_state.clone()

    def to(self, device: torch.device | str) -> StatefulModel:
        if isinstance(self.step, nn.Module):
            self.step = self.step.to(device)
        self.initial_state = self.initial_state.to(device)
        self.state = self.state.to(device)
        return self

    def eval(self) -> StatefulModel:
        if isinstance(self.step, nn.Module):
            try:
                self.step.eval()
            except NotImplementedError:
                pass  # torch.export modules fix their mode at export time
        return self

    def reset(self) -> None:
        self.state = self.initial_state.clone()

    def __call__(self, window: Tensor) -> Tensor:
        with torch.no_grad():
            logits, state = self.step(window, self.state)
        self.state = state
        return logits


def stateful_model(decoder: nn.Module) -> StatefulModel:
    """An eager decoder streamed step by step, from the start-of-stream state."""
    return StatefulModel(TemporalStep(decoder), decoder.initial_state(1))


def load_encoder(decoder: TemporalDecoder, checkpoint: str | Path) -> Path:
    """Initialise ``decoder.encoder`` from an approach-1/2 checkpoint file (``weights_only=True``;
    a run folder's best one: :func:`walkintent.run.recipe.init_from_checkpoint`); the backbones
    must match. Returns the file used."""
    path = Path(checkpoint)
    try:
        checkpoint = torch.load(path, map_location="cpu", weights_only=True)
        state = checkpoint["state_dict"]
    except Exception as exc:  # noqa: BLE001 - any unreadable file is the user's input
        raise ConfigError(f"{path}: not a readable checkpoint ({type(exc).__name__})") from None
    prefix = "net."
    weights = {k[len(prefix) :]: v for k, v in state.items() if k.startswith(prefix)}
    own = decoder.encoder.state_dict()
    if set(weights) != set(own) or any(weights[k].shape != own[k].shape for k in own):
        raise ConfigError(
            f"{path}: its network does not match this encoder (model.name and model.options "
            "must be the run's)"
        )
    decoder.encoder.load_state_dict(weights)
    return path


@register_model()
def temporal_decoder(
    backbone: str = "resnet18_ca",
    num_classes: int = 4,
    in_channels: int = 3,
    weights: str | Path = "none",
    *,
    head: str = "tcn",
    hidden: int = 128,
    layers: int = 3,
    kernel: int = 3,
    dropout: float = 0.1,
    tbptt_steps: int = 8,
    backbone_options: dict[str, Any] | None = None,
) -> TemporalDecoder:
    """Approach 4: a registered ``backbone`` (weights as its builder takes them) and a causal
    ``head`` (``tcn`` or ``gru``; see the module)."""
    if head not in TEMPORAL_HEADS:
        known = ", ".join(TEMPORAL_HEADS)
        raise ConfigError(f"unknown temporal head {head!r}; choose one of {known}")
    encoder = get_model(
        backbone, num_classes=num_classes, in_channels=in_channels, weights=weights,
        **dict(backbone_options or {}),
    )  # fmt: skip
    if not hasattr(encoder, "forward_features") or not hasattr(encoder, "fc"):
        raise ConfigError(f"model {backbone!r} cannot be approach 4's encoder (no pooled features)")
    in_features = int(encoder.num_features) + num_classes
    if head == "tcn":
        module: nn.Module = CausalConvHead(
            in_features, num_classes, hidden, layers, kernel, dropout
        )
    else:
        module = GRUHead(in_features, num_classes, hidden, layers, dropout, tbptt_steps)
    return TemporalDecoder(encoder, module)
