"""Replay speed: the batched replay against the streaming decoder, on the same trials, in one run.

    .venv/bin/python benchmarks/replay_speed.py runs/approach2 [--trials 12] [--threads 1]
        [--workers 2] [--batch-size 64] [--data D] [--test 8,11,15] [--json out.json]

The model is what ``walkintent simulate-trials SOURCE`` would replay (a run folder, an export
folder or a model file) with the same decision rule (the run config's) and the same trials (the
run's test split, or ``--test``). ``--trials N`` takes N of them spread evenly over the list
(speeds and circuits mixed); without it every trial is replayed (the streaming replay of the 72
test trials of the README's main run takes ~20 min on the shared 2-core machine).

Each mode replays the same trials from the same prepared frames (the frame cache is filled
before anything is timed): the batched replay in this process, the batched replay in
``--workers`` processes when asked (their start-up included), then the streaming decoder
(``simulate-trials --stream``). For each it prints the wall time, the seconds per minute of
recording, the real-time factor (recording seconds per wall second) and the speed-up over the
streaming decoder; then whether every decision of every trial is the same as the stream's and
the largest probability difference.
"""

from __future__ import annotations

import argparse
import json
import platform
from pathlib import Path
from typing import Any

import numpy as np
import torch

from walkintent.data.api import load_recordings
from walkintent.data.cache import FrameCache
from walkintent.replay.batched import (
    DEFAULT_BATCH,
    ReplayTiming,
    Stopwatch,
    recording_seconds,
    replay_trials,
)
from walkintent.replay.run import (
    _cache_options,
    _participants,
    replay_decoder,
    replay_rule,
    trial_streams,
)
from walkintent.replay.streaming import TrialResult, stream_trials
from walkintent.run.folder import RunFolder
from walkintent.run.source import streaming_decoder


def _spread(items: list[Any], count: int | None) -> list[Any]:
    if count is None or count >= len(items):
        return items
    picks = np.linspace(0, len(items) - 1, count).round().astype(int)
    return [items[i] for i in sorted(set(picks.tolist()))]


def _compare(reference: list[TrialResult], other: list[TrialResult]) -> dict[str, Any]:
    same = all(
        np.array_equal(a.post, b.post) and np.array_equal(a.raw, b.raw)
        for a, b in zip(reference, other, strict=True)
    )
    diff = max(
        (float(np.abs(a.probabilities - b.probabilities).max(initial=0.0)))
        for a, b in zip(reference, other, strict=True)
    )
    return {"decisions_identical": same, "max_probability_diff": diff}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("source", type=Path)
    parser.add_argument("--data", type=Path, default=None)
    parser.add_argument("--test", default=None, help="participants, e.g. 8,11,15")
    parser.add_argument("--trials", type=int, default=None, help="replay N of the trials")
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--workers", type=int, default=0, help="also time N worker processes")
    parser.add_argument("--batch-size", type=int, default=DEFAULT_BATCH)
    parser.add_argument("--no-stream", action="store_true", help="skip the streaming baseline")
    parser.add_argument("--json", type=Path, default=None, help="write the figures here")
    args = parser.parse_args()

    torch.set_num_threads(args.threads)
    run = RunFolder(args.source) if RunFolder.is_run(args.source) else None
    config = run.config() if run is not None else None
    online = dict(config.get("online") or {}) if config is not None else None
    rule = replay_rule(None, None, None, online)
    data_dir = run.dataset(args.data) if run is not None else args.data
    decoder = streaming_decoder(args.source, rule)  # what --stream replays
    batch_decoder, factory, note = replay_decoder(args.source, rule)  # and the batched replay
    recordings = load_recordings(data_dir, progress=False)
    participants, _ = _participants(recordings, args.test, config, decoder.contract)
    streams = _spread(trial_streams(recordings, participants, decoder, FrameCache(
        *_cache_options(config))), args.trials)  # fmt: skip
    for s in streams:  # fill the frame cache and map the frames before timing
        s.cached.frames().sum(dtype=np.uint64)
    recording_s = recording_seconds(streams)
    print(f"{args.source}: {len(streams)} trials, {recording_s / 60:.2f} min of recording, "
          f"rule {rule.name}, {args.threads} torch thread(s), {platform.processor() or ''} "
          f"{torch.get_num_threads()}/{__import__('os').cpu_count()} cores")  # fmt: skip

    rows: list[dict[str, Any]] = []
    results: dict[str, list[TrialResult]] = {}

    def timed(name: str, fn: Any) -> None:
        with Stopwatch() as watch:
            out = fn()
        results[name] = out
        rows.append({"mode": name, **ReplayTiming(watch.seconds, recording_s).to_dict()})

    network = ""

    def batched() -> list[TrialResult]:
        nonlocal network
        out, network = replay_trials(batch_decoder, streams, batch_size=args.batch_size)
        network += note
        return out

    timed("batched", batched)
    if args.workers > 1:
        timed(f"batched, {args.workers} workers", lambda: replay_trials(
            batch_decoder, streams, batch_size=args.batch_size, workers=args.workers,
            factory=factory, threads=args.threads)[0])  # fmt: skip
    if not args.no_stream:
        timed("stream", lambda: stream_trials(decoder, streams))
    stream_row = next((r for r in rows if r["mode"] == "stream"), None)
    print(f"batched network: {network}")
    print(f"{'mode':<22}{'wall s':>9}{'s/min':>9}{'x real time':>13}{'speed-up':>10}")
    for r in rows:
        speed = stream_row["wall_s"] / r["wall_s"] if stream_row else None
        r["speed_up"] = speed
        shown = "" if speed is None else f"{speed:.1f}x"
        print(f"{r['mode']:<22}{r['wall_s']:>9.1f}{r['seconds_per_minute']:>9.2f}"
              f"{r['real_time_factor']:>13.1f}{shown:>10}")  # fmt: skip
    checks = {}
    if "stream" in results:
        for name, out in results.items():
            if name != "stream":
                checks[name] = _compare(results["stream"], out)
                print(f"{name} vs stream: decisions identical on every trial: "
                      f"{checks[name]['decisions_identical']}; max |p diff| "
                      f"{checks[name]['max_probability_diff']:.2e}")  # fmt: skip
    if args.json is not None:
        record = {
            "source": str(args.source),
            "trials": [s.meta.trial_id for s in streams],
            "recording_s": recording_s,
            "threads": args.threads,
            "batch_size": args.batch_size,
            "network": network,
            "rows": rows,
            "checks": checks,
        }
        args.json.write_text(json.dumps(record, indent=2) + "\n", encoding="utf-8")


if __name__ == "__main__":
    main()
