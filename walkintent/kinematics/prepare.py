"""Measure the depth kinematics of many trials at once, in worker processes, before training.

A walker measures its legs frame by frame (:class:`~walkintent.kinematics.depth.LegKinematics`),
but a first ``fit`` on a dataset has to measure every trial of every split before its first
step: about 550 ticks a trial at a few milliseconds each, for 360 trials on the synthetic
default. The trials are independent, so they are spread over spawned processes (one OpenCV and
one torch thread each: the processes fill the cores), each writing its trial's cache entry
(:mod:`walkintent.kinematics.cache`, atomic); the caller then reads the entries back. A trial
already cached is not sent at all, so a second run costs nothing.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

from walkintent.data.cache import PrepParams, default_cache_dir
from walkintent.data.format import TrialRecording
from walkintent.kinematics.cache import cached_depth_stream, has_cached_depth_stream
from walkintent.parallel import spawned_results

__all__ = ["prepare_depth_streams"]


def _single_threaded() -> None:
    """Spawned workers use one thread each: the processes are the parallelism."""
    import cv2
    import torch

    cv2.setNumThreads(1)
    torch.set_num_threads(1)


def _measure(trial: TrialRecording, params: PrepParams, root: Path) -> str:
    cached_depth_stream(trial, params, root=root)
    return trial.meta.trial_id


def prepare_depth_streams(
    trials: Sequence[TrialRecording],
    params: PrepParams | None = None,
    *,
    workers: int = 1,
    root: Path | str | None = None,
    progress: bool = True,
) -> int:
    """Measure and cache the depth streams of the ``trials`` not cached yet; returns how many
    were measured. ``workers`` <= 1 measures in this process; more spawn that many processes
    (never forked: the caller may already run OpenCV's or torch's thread pools)."""
    params = params or PrepParams()
    folder = Path(root) if root is not None else default_cache_dir()
    missing = [t for t in trials if not has_cached_depth_stream(t, params, root=folder)]
    if not missing:
        return 0
    results = spawned_results(
        _measure, [(t, params, folder) for t in missing], workers, initializer=_single_threaded
    )
    if progress:
        from rich.progress import Progress

        with Progress(transient=False) as bar:
            task = bar.add_task("leg kinematics from depth", total=len(missing))
            for _ in results:
                bar.advance(task)
    else:
        for _ in results:
            pass
    return len(missing)
