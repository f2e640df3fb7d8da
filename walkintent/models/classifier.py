"""The shared classification head: backbone features → [attention] → GAP → linear."""

from __future__ import annotations

from torch import Tensor, nn

from walkintent.models.attention import ChannelAttention

__all__ = ["BackboneClassifier"]


class BackboneClassifier(nn.Module):
    """A backbone's feature maps, an optional attention block, global average pooling and a new
    linear layer giving logits ``[B, num_classes]`` (softmax belongs to the loss / the caller).

    Attention is an option of this one class (timm's ``attn_layer`` habit), so ``resnet50`` and
    ``resnet50_ca`` differ by one block and share the state-dict keys of everything else.

    ``cam_layer_name`` names the submodule whose output Grad-CAM should use; see
    :attr:`cam_layer`.
    """

    # ``cam_layer`` returns a module: TorchScript must not try to compile it.
    __jit_unused_properties__ = ["cam_layer"]

    def __init__(
        self,
        features: nn.Module,
        num_features: int,
        num_classes: int = 4,
        *,
        attention: bool = False,
        reduction: int = 16,
        dropout: float = 0.0,
        cam_layer_name: str = "features",
    ) -> None:
        super().__init__()
        if num_classes < 1:
            raise ValueError(f"num_classes must be >= 1, got {num_classes}")
        self.num_classes = num_classes
        self.num_features = num_features
        self.features = features
        self.attention: nn.Module = (
            ChannelAttention(num_features, reduction) if attention else nn.Identity()
        )
        self.pool = nn.AdaptiveAvgPool2d(1)
        self.dropout = nn.Dropout(dropout) if dropout > 0 else nn.Identity()
        self.fc = nn.Linear(num_features, num_classes)
        # With attention, Grad-CAM looks at the re-weighted maps, i.e. the attention's output.
        self._cam_layer_name = "attention" if attention else cam_layer_name

    @property
    def cam_layer(self) -> nn.Module:
        """The module whose output (feature maps ``[B, C, h, w]``) Grad-CAM should hook."""
        return self.get_submodule(self._cam_layer_name)

    def forward_features(self, x: Tensor) -> Tensor:
        """Feature maps after the backbone and the attention block, before pooling."""
        return self.attention(self.features(x))

    def forward(self, x: Tensor) -> Tensor:
        x = self.forward_features(x)
        x = self.pool(x).flatten(1)
        return self.fc(self.dropout(x))
