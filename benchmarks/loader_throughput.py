"""Images per second delivered by the training DataLoader (augmented 224×224 inputs).

    /work/venv/bin/python benchmarks/loader_throughput.py [--data-dir D] [--images 3000]

Without ``--data-dir`` a small dataset (160×160 MP4 trials, 5 participants) is generated in a
temporary folder.  The frame cache is built first (not timed); each configuration then runs a
few warm-up batches before ``--images`` images are timed.  Baselines in the same run: 0 workers,
and no augmentation.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np

from walkintent.data.datamodule import WalkIntentDataModule
from walkintent.data.schema import (
    CameraInfo,
    Circuit,
    DatasetInfo,
    Participant,
    TrialData,
    TrialMeta,
)
from walkintent.data.splits import Split
from walkintent.data.writer import write_dataset_info, write_trial
from walkintent.synthetic.circuits import phase_classes

SIZE = 160
SEG = 96


def generate(root: Path, participants: int = 5, trials: int = 4) -> Split:
    """A small dataset of moving-texture trials; returns the split to use with it."""
    camera = CameraInfo(30.0, SIZE, SIZE, 120.0, 120.0, 80.0, 80.0)
    people = tuple(Participant(p) for p in range(1, participants + 1))
    write_dataset_info(root, DatasetInfo("bench", camera, (40, 16, 80, 144), people))
    yy, xx = np.mgrid[0:SIZE, 0:SIZE].astype(np.float32)
    for p in range(1, participants + 1):
        for t in range(trials):
            circuit = Circuit("right" if t % 2 == 0 else "left", "wide")
            labels = np.repeat(phase_classes(circuit), SEG)
            n = len(labels)
            phase = np.arange(n, dtype=np.float32)[:, None, None] * 0.2
            base = 127 + 100 * np.sin(xx / 9.0 + phase) * np.cos(yy / 13.0 - phase / 2)
            rgb = np.repeat(base[..., None], 3, axis=3).astype(np.uint8)
            meta = TrialMeta(f"P{p:02d}_T{t + 1:02d}", p, circuit, 0.7, "bench", n)
            depth = np.full((n, SIZE, SIZE), 1000, np.uint16)
            write_trial(root, TrialData(meta, rgb, depth, labels, labels.copy()))
    return Split(train=tuple(range(1, participants - 1)), val=(participants - 1,),
                 test=(participants,))  # fmt: skip


def measure(dm: WalkIntentDataModule, images: int, warmup_batches: int = 3) -> float:
    dm.setup("fit")
    loader = dm.train_dataloader()
    seen, started, batches = 0, None, 0
    while started is None or seen < images:
        for x, _ in loader:
            batches += 1
            if started is None and batches >= warmup_batches:
                started = time.perf_counter()
                continue
            if started is not None:
                seen += x.shape[0]
                if seen >= images:
                    break
    elapsed = time.perf_counter() - started
    del loader  # stops persistent workers
    return seen / elapsed


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data-dir", type=Path, default=None)
    parser.add_argument("--images", type=int, default=3000)
    parser.add_argument("--batch-size", type=int, default=64)
    parser.add_argument("--form", default="dif", choices=["dif", "add"])
    parser.add_argument("--crop", action="store_true")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        split = None
        data_dir = args.data_dir
        if data_dir is None:
            data_dir = Path(tmp) / "data"
            t0 = time.perf_counter()
            split = generate(data_dir)
            print(f"generated {data_dir} in {time.perf_counter() - t0:.1f} s")
        common = dict(
            data_dir=data_dir,
            split=split,
            input_form=args.form,
            crop=args.crop,
            image_size=224,
            batch_size=args.batch_size,
            cache_dir=Path(tmp) / "cache",
        )
        t0 = time.perf_counter()
        WalkIntentDataModule(**common, num_workers=0).prepare_data()
        print(f"cache built in {time.perf_counter() - t0:.1f} s")
        configs = [(2, True), (0, True), (2, False), (0, False)]
        print(f"form={args.form} crop={args.crop} batch={args.batch_size} images={args.images}")
        for workers, augment in configs:
            dm = WalkIntentDataModule(**common, num_workers=workers, augment=augment)
            rate = measure(dm, args.images)
            label = f"workers={workers} augment={'yes' if augment else 'no '}"
            print(f"{label}: {rate:8.0f} img/s")


if __name__ == "__main__":
    main()
