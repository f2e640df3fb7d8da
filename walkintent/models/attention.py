"""Channel-wise attention (approach 2): a squeeze-and-excitation style gate on feature maps."""

from __future__ import annotations

from torch import Tensor, nn

__all__ = ["ChannelAttention"]


class ChannelAttention(nn.Module):
    """``x * sigmoid(conv1x1(relu(conv1x1(avgpool(x)))))``, as the paper's approach 2.

    Global average pooling summarises each channel; two 1×1 convolutions (``C → C/r → C``, with
    bias) learn which channels matter for the intention, and the sigmoid weights rescale the
    maps. ``reduction`` is the ratio ``r``; the hidden width never falls below ``min_channels``.
    """

    def __init__(self, channels: int, reduction: int = 16, min_channels: int = 1) -> None:
        super().__init__()
        if reduction < 1:
            raise ValueError(f"reduction must be >= 1, got {reduction}")
        hidden = max(channels // reduction, min_channels)
        self.pool = nn.AdaptiveAvgPool2d(1)
        self.fc1 = nn.Conv2d(channels, hidden, kernel_size=1)
        self.act = nn.ReLU(inplace=True)
        self.fc2 = nn.Conv2d(hidden, channels, kernel_size=1)
        self.gate = nn.Sigmoid()

    def attention_weights(self, x: Tensor) -> Tensor:
        """The per-channel weights ``[B, C, 1, 1]`` in (0, 1) (useful to inspect the attention)."""
        return self.gate(self.fc2(self.act(self.fc1(self.pool(x)))))

    def forward(self, x: Tensor) -> Tensor:
        return x * self.attention_weights(x)
