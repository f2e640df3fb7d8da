"""Whole-decision latency of approach 4 on leg kinematics against approach 2, in one run.

Issue 20's cost target compares the kinematic decoder's whole decision (the depth frame's leg
mask, the leg geometry and its rates, one decoder step, the softmax and the rule) with approach
2's (the window of 4 frames, its DIF/ADD image, the CNN, the rule), measured in the same run so
that a busy machine slows both alike. Rounds alternate the two; each figure is the best round's
median, and the ratio is formed per runtime that both have (eager, TorchScript).

Approach 2 is a finished run folder (``--frames RUN``) or, by default, the network the README's
main command trains (the quick preset's ResNet-18 + channel attention at 64 px) with random
weights: the cost of a forward pass does not depend on its weights.

    python benchmarks/kinematic_vs_frames.py runs/approach4 --threads 2
    python benchmarks/kinematic_vs_frames.py runs/approach4 --frames runs/approach2 --threads 2
"""

from __future__ import annotations

import argparse
import os

from walkintent.bench import bench_latency
from walkintent.bench.kinematic import bench_kinematic_latency
from walkintent.bench.latency import LatencyReport


def _medians(report: LatencyReport) -> dict[str, float]:
    return {row.runtime: row.median_ms for row in report.rows}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("kinematic", help="an approach-4 kinematic run folder or export folder")
    parser.add_argument("--frames", default=None, help="an approach-2 run folder (default: the "
                        "quick preset's resnet18_ca at 64 px, random weights)")  # fmt: skip
    parser.add_argument("--model", default="resnet18_ca")
    parser.add_argument("--image-size", type=int, default=64)
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--decisions", type=int, default=200)
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--rule", default="paper", help="the decision rule of both")
    args = parser.parse_args()
    print(f"load average at start: {os.getloadavg()[0]:.2f}; threads {args.threads}")
    best_k: dict[str, float] = {}
    best_f: dict[str, float] = {}
    geometry = []
    for round_ in range(args.rounds):
        kin = bench_kinematic_latency(args.kinematic, decisions=args.decisions,
                                      threads=args.threads, rule=args.rule)  # fmt: skip
        if args.frames:
            frames = bench_latency(args.frames, decisions=args.decisions, threads=args.threads,
                                   int8=False)  # fmt: skip
        else:
            frames = bench_latency(model=args.model, image_size=args.image_size,
                                   decisions=args.decisions, threads=args.threads,
                                   int8=False)  # fmt: skip
        geometry.append(kin.preprocess_median_ms)
        for name, value in _medians(kin).items():
            best_k[name] = min(best_k.get(name, value), value)
        for name, value in _medians(frames).items():
            best_f[name] = min(best_f.get(name, value), value)
        print(f"round {round_ + 1}: kinematic {_medians(kin)}; approach 2 {_medians(frames)}")
    print(f"\nleg geometry alone (mask + geometry + rates), best median: {min(geometry):.2f} ms")
    print(f"{'runtime':<22}{'kinematic ms':>14}{'approach 2 ms':>15}{'ratio':>8}")
    for name in sorted(set(best_k) | set(best_f)):
        k, f = best_k.get(name), best_f.get(name)
        ratio = f"{k / f:.2f}x" if k is not None and f is not None else "-"
        ks = f"{k:.2f}" if k is not None else "-"
        fs = f"{f:.2f}" if f is not None else "-"
        print(f"{name:<22}{ks:>14}{fs:>15}{ratio:>8}")


if __name__ == "__main__":
    main()
