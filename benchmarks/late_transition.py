"""Plot the class probabilities around the latest-detected transitions of a simulation.

    python benchmarks/late_transition.py RUN/replay [--type stop] [--out late.png]

Reads the simulation's ``decisions.csv`` and ``trials.csv`` (and the kinematic ceiling's
``ceiling/decisions.csv`` when there is one): for the transition type given (default: the type
with the fewest detections within ±0.64 s), the three trials where it was detected latest, each
panel p(class) over ±3 s around the JOY transition, the JOY time, the true onset (synthetic
data) and the accepted decision; the ceiling's probability of the new class dashed beside it.
"""

from __future__ import annotations

import argparse
import csv
import json
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from walkintent.data.schema import CLASSES, TRANSITIONS  # noqa: E402
from walkintent.replay.delays import ground_truth_transitions  # noqa: E402


def _decisions(path: Path) -> dict[str, dict[str, np.ndarray]]:
    rows: dict[str, list[dict[str, str]]] = {}
    with path.open() as f:
        for row in csv.DictReader(f):
            rows.setdefault(row["trial_id"], []).append(row)
    out = {}
    for trial, rs in rows.items():
        out[trial] = {
            "time": np.array([float(r["time_s"]) for r in rs]),
            "target": np.array([int(r["target"]) for r in rs]),
            "post": np.array([int(r["post"]) for r in rs]),
            "p": np.array([[float(r[f"p_{c}"]) for c in CLASSES] for r in rs]),
        }
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("simulation", type=Path)
    parser.add_argument("--type", choices=TRANSITIONS)
    parser.add_argument("--out", type=Path)
    parser.add_argument("--no-ceiling", action="store_true", help="leave the ceiling's line out")
    args = parser.parse_args()
    sim = args.simulation
    summary = json.loads((sim / "summary.json").read_text())
    kind = args.type or min(TRANSITIONS, key=lambda t: summary["delays"][t]["within_window"] or 0.0)
    trials = list(csv.DictReader((sim / "trials.csv").open()))
    delays = [(float(r[f"delay_{kind}_s"]) if r[f"delay_{kind}_s"] else np.inf, r) for r in trials]
    worst = sorted(delays, key=lambda d: -d[0])[:3]
    decisions = _decisions(sim / "decisions.csv")
    ceiling_file = sim / "ceiling" / "decisions.csv"
    ceiling = _decisions(ceiling_file) if ceiling_file.is_file() and not args.no_ceiling else {}
    fig, axes = plt.subplots(len(worst), 1, figsize=(9, 2.6 * len(worst)), squeeze=False)
    for ax, (delay, row) in zip(axes[:, 0], worst, strict=True):
        d = decisions[row["trial_id"]]
        gt = ground_truth_transitions(d["target"], d["time"])
        t0, cls = gt[kind]
        near = np.abs(d["time"] - t0) <= 3.0
        for k, name in enumerate(CLASSES):
            ax.plot(d["time"][near] - t0, d["p"][near, k], label=f"p({name})")
        if row["trial_id"] in ceiling:
            c = ceiling[row["trial_id"]]
            cn = np.abs(c["time"] - t0) <= 3.0
            ax.plot(c["time"][cn] - t0, c["p"][cn, cls], "k--", lw=1,
                    label=f"ceiling p({CLASSES[cls]})")  # fmt: skip
        ax.axvline(0.0, color="k", lw=1)
        onset = row.get(f"onset_delay_{kind}_s")
        if onset:
            ax.axvline(delay - float(onset) if np.isfinite(delay) else np.nan, color="g", ls=":",
                       label="true onset")  # fmt: skip
        if np.isfinite(delay):
            ax.axvline(delay, color="r", ls="--", label="decision")
        ax.axvspan(-0.64, 0.64, color="0.9", zorder=-1)
        ax.set_ylim(-0.02, 1.02)
        ax.set_title(f"{row['trial_id']} ({row['circuit']}, {row['speed_mps']} m/s): {kind} "
                     f"detected {delay:+.2f} s after JOY", fontsize=9)  # fmt: skip
        ax.set_xlabel("seconds from the JOY transition")
    axes[0, 0].legend(fontsize=7, ncol=4, loc="upper left")
    fig.tight_layout()
    out = args.out or sim / f"late_{kind}.png"
    fig.savefig(out, dpi=110)
    print(out)


if __name__ == "__main__":
    main()
