"""Re-score a simulation from its ``decisions.csv`` alone (an independent check of summary.json).

    python benchmarks/score_decisions.py RUN/replay

Per trial, the accepted decisions (``post``) and the ground truth (``target``) at each decision
time give the transitions (the longest-run anchors of :mod:`walkintent.replay.delays`), each
transition's delay and the share within ±0.64 s, per type and overall, the missed ones, the false
switches per trial and the whole-trial ACC; printed beside the summary's figures.
"""

from __future__ import annotations

import argparse
import csv
import json
from pathlib import Path

import numpy as np

from walkintent.data.schema import TRANSITIONS
from walkintent.replay.delays import false_switches, ground_truth_transitions, transition_delays


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("replay", type=Path, help="a simulate-trials output folder")
    sim = parser.parse_args().replay
    for name in ("summary.json", "decisions.csv"):
        if not (sim / name).is_file():
            parser.error(f"{sim / name}: not found (give a simulate-trials output folder)")
    summary = json.loads((sim / "summary.json").read_text())
    rows: dict[str, list[dict[str, str]]] = {}
    with (sim / "decisions.csv").open() as f:
        for row in csv.DictReader(f):
            rows.setdefault(row["trial_id"], []).append(row)
    found = {t: [] for t in TRANSITIONS}
    switches, accs = 0, []
    for trial_rows in rows.values():
        times = np.array([float(r["time_s"]) for r in trial_rows])
        target = np.array([int(r["target"]) for r in trial_rows])
        post = np.array([int(r["post"]) for r in trial_rows])
        gt = ground_truth_transitions(target, times)
        for name, delay in transition_delays(post, times, gt).items():
            found[name].append(delay)
        switches += false_switches(post, target, times, gt)
        accs.append(float((post == target).mean()))
    total = sum(len(v) for v in found.values())
    within = sum(1 for v in found.values() for d in v if d is not None and abs(d) <= 0.64 + 1e-9)
    missed = sum(1 for v in found.values() for d in v if d is None)
    print(f"{len(rows)} trials, {total} transitions (rule {summary['rule']})")
    print(
        f"within ±0.64 s: {within / total:.4f} (summary {summary['within_window']:.4f}); "
        f"missed {missed} (summary {summary['missed']}); false switches/trial "
        f"{switches / len(rows):.3f} (summary {summary['false_switches_per_trial']:.3f}); "
        f"ACC {np.mean(accs):.4f} (summary {summary['acc_post']:.4f})"
    )
    for name, delays in found.items():
        ok = [d for d in delays if d is not None]
        share = sum(1 for d in ok if abs(d) <= 0.64 + 1e-9) / len(delays)
        print(
            f"  {name:<16} within {share:.3f} (summary "
            f"{summary['delays'][name]['within_window']:.3f}), median "
            f"{np.median(ok):+.3f} s, missed {len(delays) - len(ok)}"
        )


if __name__ == "__main__":
    main()
