"""Per-frame cost of the depth leg kinematics (docs/kinematics.md, "Cost").

Times, on the 15 Hz depth frames of a trial (the first of DATASET unless named), in one run and
interleaved so that a busy machine slows all of them alike:

* ``mask``: the depth leg mask and its quality control alone (what the ``"depth"`` mask source
  computes per frame): the baseline;
* ``step``: the whole online extraction, ``LegKinematics.step`` (mask + geometry + rates);

at 1 and 2 OpenCV threads, best of 3 rounds, wall-clock and CPU milliseconds per frame.

    python benchmarks/leg_geometry.py ~/.cache/walkintent/synthetic-v1-p15-t2-160px-seed0
"""

from __future__ import annotations

import sys
import time

import cv2

from walkintent.data.cache import PrepParams
from walkintent.data.format import open_dataset
from walkintent.kinematics.depth import LegKinematics
from walkintent.masks.depth import floor_plane

recordings = open_dataset(sys.argv[1])
trial = (
    recordings.trials[0]
    if len(sys.argv) < 3
    else next(t for t in recordings.trials if t.trial_id == sys.argv[2])
)
selection = PrepParams().frames(trial)
depth = trial.read_depth_stream(selection.depth)
plane = floor_plane(depth, trial.camera)
times = trial.frame_times(selection.rgb)
print(f"{trial.trial_id}: {len(depth)} frames of {trial.camera.width}x{trial.camera.height}")
for threads in (1, 2):
    cv2.setNumThreads(threads)
    best: dict[str, tuple[float, float]] = {}
    for _ in range(3):
        for name in ("mask", "step"):
            online = LegKinematics(trial.camera, plane)
            wall, cpu = time.perf_counter(), time.process_time()
            for i, frame in enumerate(depth):
                if name == "mask":
                    online.mask(frame)
                else:
                    online.step(frame, int(selection.ticks[i]), float(times[i]))
            wall = (time.perf_counter() - wall) / len(depth) * 1000
            cpu = (time.process_time() - cpu) / len(depth) * 1000
            old = best.get(name)
            best[name] = (wall, cpu) if old is None or wall < old[0] else old
    parts = [f"{n} {w:.2f} ms (cpu {c:.2f})" for n, (w, c) in best.items()]
    extra = best["step"][0] - best["mask"][0]
    print(f"{threads} thread(s): " + ", ".join(parts) + f"; geometry + rates {extra:.2f} ms")
