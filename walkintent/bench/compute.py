"""What a decision costs in arithmetic, and what this machine can do: the latency's floor.

:func:`count_gflops` counts the network's floating-point operations for one input (one
decision) with ``torch.utils.flop_counter.FlopCounterMode``, which counts the matrix-multiply
and convolution kernels (2 per multiply-add) and ignores element-wise work (activations,
normalisation, pooling): a slight under-count, fine for a lower bound.

:func:`matmul_gflops_per_s` times float32 square matmuls, best of several, with torch's current
thread count: close to the best dense throughput torch reaches here.  ``GFLOPs / (GFLOP/s)``
is then a floor no runtime can beat on this machine; the gap to the measured latency is
preprocessing, overheads and kernels slower than a large matmul.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

import torch
from torch import Tensor
from torch.utils.flop_counter import FlopCounterMode

__all__ = ["MATMUL_REPEATS", "MATMUL_SIZE", "count_gflops", "matmul_gflops_per_s"]

MATMUL_SIZE = 1024
MATMUL_REPEATS = 7


def count_gflops(model: Callable[[Tensor], Any], image_size: int, in_channels: int = 3) -> float:
    """GFLOPs of one forward pass on a ``[1, in_channels, S, S]`` input (CPU).

    Works for eager and TorchScript modules; raises for what it cannot trace (ONNX).
    """
    x = torch.rand(1, in_channels, image_size, image_size)
    with torch.no_grad(), FlopCounterMode(display=False) as counter:
        model(x)
    return counter.get_total_flops() / 1e9


def _synchronize(device: torch.device) -> None:
    if device.type == "cuda":
        torch.cuda.synchronize(device)


def matmul_gflops_per_s(
    size: int = MATMUL_SIZE, repeats: int = MATMUL_REPEATS, device: str | torch.device = "cpu"
) -> float:
    """Best float32 ``size × size`` matmul throughput on ``device``, GFLOP/s."""
    device = torch.device(device)
    generator = torch.Generator().manual_seed(0)
    a = torch.rand(size, size, generator=generator).to(device)
    b = torch.rand(size, size, generator=generator).to(device)
    out = torch.empty(size, size, device=device)
    torch.matmul(a, b, out=out)  # warm-up: thread pool, kernel selection
    best = float("inf")
    for _ in range(repeats):
        _synchronize(device)
        start = time.perf_counter()
        torch.matmul(a, b, out=out)
        _synchronize(device)
        best = min(best, time.perf_counter() - start)
    return 2 * size**3 / best / 1e9
