"""Run independent jobs in spawned worker processes, yielding results as they complete.

The synthetic generator renders trials and the kinematics preparation measures them this way.
Workers are **spawned**, never forked: the caller (a test, a notebook, a DataModule) may already
run OpenCV's or torch's thread pools, and a forked child of such a process can deadlock. Each
worker runs ``initializer`` first (e.g. one OpenCV thread: the processes fill the cores).
"""

from __future__ import annotations

import multiprocessing
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from typing import Any, TypeVar

__all__ = ["spawned_results"]

R = TypeVar("R")


def spawned_results(
    job: Callable[..., R],
    args: Sequence[tuple[Any, ...]],
    workers: int,
    initializer: Callable[[], None] | None = None,
) -> Iterator[R]:
    """``job(*a)`` for every ``a`` of ``args``: in this process, in order, when ``workers`` <= 1
    or there is one job; else in ``workers`` spawned processes, in order of completion. A
    failure cancels the jobs not started and is raised."""
    if workers <= 1 or len(args) <= 1:
        for a in args:
            yield job(*a)
        return
    context = multiprocessing.get_context("spawn")
    with ProcessPoolExecutor(
        max_workers=min(workers, len(args)), mp_context=context, initializer=initializer
    ) as pool:
        futures = [pool.submit(job, *a) for a in args]
        try:
            for future in as_completed(futures):
                yield future.result()
        except BaseException:
            for future in futures:
                future.cancel()
            raise
