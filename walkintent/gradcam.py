"""Grad-CAM (Selvaraju et al., 2017) on a classifier's ``cam_layer``.

For the chosen class ``c`` (the predicted class by default, or the true label), with ``A_k`` the
``k``-th feature map of the hooked layer and ``y_c`` the class logit (before softmax):

    alpha_k = mean_{i,j} dy_c / dA_k[i, j]          (spatial mean of the gradients)
    CAM     = ReLU(sum_k alpha_k A_k)                ([B, h, w])

The CAM is upsampled bilinearly (``align_corners=False``) to the input size, then
**max-normalised per image** to ``[0, 1]`` (``CAM / max(CAM)``; no min subtraction, as the
ReLU already puts the minimum at >= 0). An all-zero CAM (no positive evidence) stays all 0.

Gradients: Lightning runs validation / test / predict under ``torch.inference_mode()`` (or
``no_grad``). :meth:`GradCAM.__call__` therefore runs the forward and backward pass inside
``torch.inference_mode(False)`` and ``torch.enable_grad()``, and **clones** the input there:
a tensor created in inference mode cannot take part in autograd, a clone made outside it can.
The model's parameters must be normal tensors (not created in inference mode) — true of any
loaded model. The model's train/eval mode is not changed: call ``model.eval()`` first (BatchNorm
and dropout) as for any evaluation. Parameter gradients are not accumulated (``autograd.grad``
on the hooked activation only).
"""

from __future__ import annotations

from typing import Literal

import torch
import torch.nn.functional as F
from torch import Tensor, nn

__all__ = ["GradCAM", "normalize_cam"]


def normalize_cam(cam: Tensor, eps: float = 1e-12) -> Tensor:
    """Per-image max normalisation of non-negative maps ``[B, ...]``; all-zero maps stay 0."""
    flat = cam.flatten(1)
    peak = flat.amax(dim=1).clamp(min=0)
    scale = torch.where(peak > eps, 1.0 / peak.clamp(min=eps), torch.zeros_like(peak))
    return (flat * scale[:, None]).reshape(cam.shape)


class GradCAM:
    """Grad-CAM heatmaps of ``model`` at ``layer`` (default: ``model.cam_layer``).

    ``layer``'s output must be a feature map ``[B, C, h, w]``. Calling the object returns a
    tuple ``(heatmap [B, 1, H, W] in [0, 1], logits [B, K],
    class_index [B])``; :attr:`raw_cam` keeps the last un-normalised low-resolution CAM.
    """

    def __init__(self, model: nn.Module, layer: nn.Module | None = None) -> None:
        if layer is None:
            layer = getattr(model, "cam_layer", None)
            if layer is None and hasattr(model, "net"):
                layer = getattr(model.net, "cam_layer", None)
            if layer is None:
                raise ValueError("no layer given and the model has no cam_layer")
        self.model = model
        self.layer = layer
        self._activation: Tensor | None = None
        self.raw_cam: Tensor | None = None

    def _hook(self, _module: nn.Module, _inputs: object, output: Tensor) -> None:
        if not isinstance(output, Tensor) or output.dim() != 4:
            raise ValueError(f"Grad-CAM layer must output [B, C, h, w], got {type(output)}")
        self._activation = output

    def __call__(
        self,
        x: Tensor,
        target: Literal["predicted"] | Tensor = "predicted",
    ) -> tuple[Tensor, Tensor, Tensor]:
        """Heatmaps for ``x [B, C, H, W]``; ``target`` = "predicted" or class indices ``[B]``."""
        handle = self.layer.register_forward_hook(self._hook)
        try:
            with torch.inference_mode(False), torch.enable_grad():
                inp = x.detach().clone()
                self._activation = None
                logits = self.model(inp)
                act = self._activation
                if act is None:
                    raise RuntimeError("the Grad-CAM layer was not called by the forward pass")
                if isinstance(target, str):
                    if target != "predicted":
                        raise ValueError(f"target must be 'predicted' or a tensor, got {target!r}")
                    cls = logits.detach().argmax(dim=1)
                else:
                    cls = target.detach().clone().to(device=logits.device, dtype=torch.long)
                score = logits.gather(1, cls[:, None]).sum()
                (grad,) = torch.autograd.grad(score, act)
                alpha = grad.mean(dim=(2, 3), keepdim=True)
                cam = F.relu((alpha * act).sum(dim=1, keepdim=True)).detach()
        finally:
            handle.remove()
            self._activation = None
        self.raw_cam = cam
        up = F.interpolate(cam, size=x.shape[-2:], mode="bilinear", align_corners=False)
        return normalize_cam(up.clamp(min=0)), logits.detach(), cls
