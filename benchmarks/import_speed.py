"""Import speed of a 60 s trial (docs/import.md, "Speed").

Writes a ROS 1 bag of 1800 colour + 1800 depth frames of 160x160 at 30 Hz with joystick and
velocity at 30 Hz (tests/bagmaker.py's writer; a moving smooth scene, not noise, so the MP4
encoder does real work), then imports it three times as `walkintent import bag` does (MP4
colour, npz depth) and prints colour frames per second.

    OMP_NUM_THREADS=1 python benchmarks/import_speed.py /tmp/import-speed
"""

import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "tests"))
import numpy as np
from bagmaker import BagContent, class_timeline, stamps, write_bag, write_map

from walkintent.importers.bags import read_bag
from walkintent.importers.mapping import load_map
from walkintent.importers.pipeline import import_sources

root = Path(sys.argv[1])
root.mkdir(parents=True, exist_ok=True)
n, size = 1800, 160
yy, xx = np.mgrid[0:size, 0:size]
rgb = np.empty((n, size, size, 3), np.uint8)
depth = np.empty((n, size, size), np.uint16)
for i in range(n):  # a moving smooth scene (legs-like stripes), not noise
    phase = i * 0.05
    rgb[i, ..., 0] = (128 + 100 * np.sin(xx / 9.0 + phase)).astype(np.uint8)
    rgb[i, ..., 1] = (yy * 1.5).astype(np.uint8)
    rgb[i, ..., 2] = (128 + 100 * np.cos(yy / 13.0 - phase)).astype(np.uint8)
    depth[i] = (800 + 400 * np.sin(xx / 20.0 + phase) + yy * 3).astype(np.uint16)
joy, vel = class_timeline(n)
t = stamps(n)
bag = root / "P01_T01.bag"
if not bag.exists():
    start = time.perf_counter()
    write_bag(
        bag,
        BagContent(
            rgb=rgb,
            depth=depth,
            rgb_t=t,
            depth_t=t + 1_000_000,
            joy=joy,
            vel=vel,
            fx=120.0,
            cx=80.0,
        ),
    )
    print(f"wrote {bag} ({bag.stat().st_size / 1e6:.0f} MB) in {time.perf_counter() - start:.1f} s")
imap = load_map(write_map(root / "map.yaml"))
best = None
for run in range(3):
    start = time.perf_counter()
    report = import_sources([bag], root / "out", imap, read_bag, force=True, progress=False)
    seconds = time.perf_counter() - start
    print(
        f"run {run}: {report.frames} frames in {seconds:.2f} s "
        f"= {report.frames / seconds:.0f} frames/s"
    )
    best = seconds if best is None else min(best, seconds)
print(f"best: {n / best:.0f} colour frames/s ({n / best / 30:.1f}x real time)")
