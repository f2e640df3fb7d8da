"""Give every process its own metric states after a spawn launch.

``torch.multiprocessing`` moves every CPU tensor it pickles into shared memory. Lightning's
``ddp_spawn`` launcher pickles the LightningModule to each rank and then, on CPU, copies its
parameters and buffers out of that shared memory
(``_disable_module_memory_sharing``), but a torchmetrics state is neither: it is a plain tensor
attribute. Left shared, both CPU ranks add their batches into the *same* confusion matrix,
racing on each ``+=`` (updates get lost), and the epoch-end sync then sums that shared total
once per rank. The figures come out about doubled and, because of the race, not even the same
from run to run. :func:`unshare_metric_states` gives each rank private copies; the LightningModules
call it in ``setup``, which runs in every rank after the launch.
"""

from __future__ import annotations

from torch import Tensor, nn
from torchmetrics import Metric

__all__ = ["unshare_metric_states"]


def _private(tensor: Tensor) -> Tensor:
    return tensor.clone() if tensor.is_shared() else tensor


def unshare_metric_states(module: nn.Module) -> int:
    """Replace each shared-memory state tensor (and list-state item) of every torchmetrics
    ``Metric`` inside ``module`` with a private copy of equal value; returns how many were
    replaced (0 in a process that was not launched by pickling the module). The reset values
    need nothing: ``Metric.reset`` sets a clone of them."""
    replaced = 0
    for metric in module.modules():
        if not isinstance(metric, Metric):
            continue
        for name in metric._defaults:
            value = getattr(metric, name)
            if isinstance(value, Tensor):
                copy = _private(value)
                replaced += copy is not value
                setattr(metric, name, copy)
            elif isinstance(value, list):
                copies = [_private(v) if isinstance(v, Tensor) else v for v in value]
                replaced += sum(c is not v for c, v in zip(copies, value, strict=True))
                setattr(metric, name, copies)
    return replaced
