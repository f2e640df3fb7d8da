"""How many classification sequences survive dropped frames, per class and selection rule.

The target of docs/import.md: trials with 5 % of their colour frames dropped at random keep
>= 90 % of the sequences that the same trials give without drops, for every class.

The trials are the label timelines of the default synthetic dataset (the same simulation as
``walkintent synth``, without rendering a frame), with per-frame timestamps at 30 fps plus a
Gaussian jitter; a copy of each trial loses a random share of its colour frames (keeping the
labels of the frames it keeps). Both copies (the same jittered times, with and without the
drops) are planned with the preparation's own planning (``plan_trial`` on the 15 Hz
selection), and the sequences per class compared, for several tolerances and bridge lengths
(the shipped default marked).

    OMP_NUM_THREADS=1 python benchmarks/drop_retention.py --participants 15 --seeds 5
"""

from __future__ import annotations

import argparse

import numpy as np

from walkintent.data.cache import PrepParams
from walkintent.data.schema import CLASSES
from walkintent.data.sequences import (
    default_tolerance,
    participant_positions,
    plan_trial,
    timestamp_selection,
)
from walkintent.synthetic.circuits import schedule
from walkintent.synthetic.generator import simulate, trial_seed
from walkintent.synthetic.participants import sample_participants
from walkintent.timing import DEFAULT_BRIDGE_TICKS

FPS = 30.0


def synthetic_labels(
    participants: int, seed: int = 0
) -> list[tuple[str, int, np.ndarray, np.ndarray]]:
    """(trial_id, participant, joy, vel) of each trial of ``walkintent synth``'s dataset, by the
    generator's own simulation (:func:`~walkintent.synthetic.generator.simulate`, no frame
    rendered)."""
    out = []
    for person in sample_participants(participants, seed):
        for spec in schedule(person.info.id, 2, seed):
            rng = np.random.default_rng(trial_seed(seed, spec.participant, spec.index))
            sim = simulate(person, spec, rng)
            out.append((spec.trial_id, spec.participant, sim.joy, sim.vel))
    return out


def count(plans) -> np.ndarray:
    counts = np.zeros(len(CLASSES), dtype=np.int64)
    for plan in plans:
        for seq in plan.sequences:
            counts[seq.label] += 1
    return counts


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--participants", type=int, default=15)
    parser.add_argument("--seeds", type=int, default=3, help="drop patterns per trial")
    parser.add_argument("--drop", type=float, default=0.05, help="share of colour frames lost")
    parser.add_argument("--jitter-ms", type=float, default=3.0)
    args = parser.parse_args()

    trials = synthetic_labels(args.participants)
    positions = participant_positions([(tid, p) for tid, p, _, _ in trials])
    period = 1.0 / FPS
    rules = [(0.5, 0), (1.0, 0), (1.0, 1), (1.0, DEFAULT_BRIDGE_TICKS), (1.5, 0), (1.5, 2)]
    plain = np.zeros(len(CLASSES), dtype=np.int64)  # version 1.0: every 2nd frame
    base = {rule: np.zeros(len(CLASSES), dtype=np.int64) for rule in rules}
    kept = {rule: np.zeros(len(CLASSES), dtype=np.int64) for rule in rules}
    missing = {rule: [0, 0] for rule in rules}
    for seed in range(args.seeds):
        rng = np.random.default_rng(1000 + seed)
        for trial_id, _, joy, vel in trials:
            n = len(joy)
            times = np.arange(n) / FPS + rng.normal(0.0, args.jitter_ms / 1e3, n)
            times = np.maximum.accumulate(times + np.arange(n) * 1e-9)  # strictly increasing
            alive = rng.random(n) >= args.drop
            alive[0] = True
            pos = positions[trial_id]
            plain += count([plan_trial(joy, vel, FPS, pos)])
            for rule in rules:
                factor, bridge = rule
                tolerance = min(factor * period, 1 / 15 - 1e-6)
                whole = timestamp_selection(times, None, 15.0, tolerance, bridge)
                base[rule] += count([plan_trial(joy, vel, FPS, pos, selection=whole)])
                sel = timestamp_selection(times[alive], None, 15.0, tolerance, bridge)
                plan = plan_trial(joy[alive], vel[alive], FPS, pos, selection=sel)
                kept[rule] += count([plan])
                missing[rule][0] += sel.missing_ticks - sel.filled_ticks
                missing[rule][1] += sel.n_ticks
    default = (default_tolerance(FPS) / period, PrepParams().bridge_ticks)
    print(
        f"{len(trials)} trials x {args.seeds} drop patterns, {args.drop:.0%} of colour frames "
        f"dropped at random, {args.jitter_ms:g} ms jitter; sequences kept vs the same trials "
        "without drops"
    )
    header = "tolerance   bridge  " + "  ".join(f"{c:>10}" for c in CLASSES) + "   unfilled ticks"
    print(header)
    print(f"{'no drops (1.0 rule)':<20}" + "  ".join(f"{int(b):>10}" for b in plain))
    for rule in rules:
        share = kept[rule] / np.maximum(base[rule], 1)
        mark = "  <- default" if rule == default else ""
        cells = "  ".join(f"{100 * s:>9.1f}%" for s in share)
        lost = 100 * missing[rule][0] / max(missing[rule][1], 1)
        print(f"{rule[0]:>4g} period {rule[1]:>6}  {cells}   {lost:>6.2f}%{mark}")
    worst = min(kept[default] / np.maximum(base[default], 1))
    print(f"default rule: worst class keeps {100 * worst:.1f}% (target >= 90%)")


if __name__ == "__main__":
    main()
