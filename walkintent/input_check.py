"""``walkintent data inputs``: will a dataset's ADD (and DIF) results mean anything?

Two measurements, per class, on any dataset in the trial format (real recordings included):

1. **Motion share** (:mod:`walkintent.data.motion`): the part of each input image that is motion
   rather than the static appearance of the window's last frame, on the windows the network
   would see (after the crop when ``crop``).  A still window has share 0; ADD's share is small
   when a window is nearly a still image weighted four times.
2. **Single-frame baseline**: one small CNN (:func:`walkintent.models.probe.probe_cnn`), the same
   network, seed and schedule for each input, trained on the training participants' windows and
   scored on the validation participants: on the window's **last frame** alone, on **ADD** and on
   **DIF**, each cropped and resized to ``size`` as the network input is.  What ADD scores above
   the frame is what its motion adds; an ADD that scores like the frame learns appearance
   (and, with few participants, memorises the training trials: compare its train accuracy).

The probe is not the paper's network (trained from scratch at ``size`` px for a few epochs), so
its accuracies are lower than a trained approach's; only the differences between its inputs are
read.  ``quick`` samples at most :data:`QUICK_WINDOWS` windows per split (class-balanced) and
trains :data:`QUICK_EPOCHS` epochs; otherwise every window and :data:`EPOCHS` epochs.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import nn

from walkintent.atomic import atomic_path
from walkintent.data.api import load_recordings, resolve_split
from walkintent.data.datamodule import WalkIntentDataModule
from walkintent.data.inputs import crop, make_input, resize_pad
from walkintent.data.motion import class_shares
from walkintent.data.schema import CLASSES
from walkintent.data.splits import Split
from walkintent.models import get_model

#: Probe inputs, in report order: the window's last frame, then the paper's two forms.
PROBE_INPUTS: tuple[str, ...] = ("frame", "add", "dif")
QUICK_WINDOWS = {"train": 2400, "val": 800}
QUICK_EPOCHS = 4
EPOCHS = 8
#: Below these, the verdict says ADD is a still image here (documented in docs/fidelity.md).
STILL_SHARE = 0.15
STILL_GAIN = 0.05

Progress = Callable[[Iterable[Any], str], Iterable[Any]]


def _plain(items: Iterable[Any], _description: str) -> Iterable[Any]:
    return items


def _sample(labels: np.ndarray, limit: int | None, rng: np.random.Generator) -> np.ndarray:
    """Indices of at most ``limit`` windows, as balanced over the classes as they allow."""
    if limit is None or limit >= len(labels):
        return np.arange(len(labels))
    classes = [np.flatnonzero(labels == c) for c in range(len(CLASSES))]
    classes = [rng.permutation(c) for c in classes if len(c)]
    per_class = limit // len(classes)
    chosen = np.concatenate([c[:per_class] for c in classes])
    return np.sort(chosen)


def probe_images(
    frames: np.ndarray, size: int, roi: tuple[int, int, int, int] | None
) -> dict[str, np.ndarray]:
    """The three probe inputs of one window ``uint8 [k, H, W, 3]``: float32 ``[size, size, 3]``
    in [0, 1] each, with the network input's crop, resize and padding."""
    last = frames[-1:] if roi is None else crop(frames[-1:], roi)
    return {
        "frame": resize_pad(last[0].astype(np.float32) / 255.0, size, 0.0),
        "add": make_input(frames, "add", size, roi),
        "dif": make_input(frames, "dif", size, roi),
    }


def _accuracy(net: nn.Module, x: torch.Tensor, y: torch.Tensor) -> dict[str, Any]:
    net.eval()
    with torch.no_grad():
        pred = torch.cat([net(x[i : i + 256].float()).argmax(1) for i in range(0, len(x), 256)])
    right = (pred == y).numpy()
    labels = y.numpy()
    per_class = {
        name: float(right[labels == c].mean()) if (labels == c).any() else None
        for c, name in enumerate(CLASSES)
    }
    return {"acc": float(right.mean()), "per_class": per_class}


def train_probe(
    train: tuple[torch.Tensor, torch.Tensor],
    val: tuple[torch.Tensor, torch.Tensor],
    epochs: int,
    seed: int,
    batch_size: int = 64,
    lr: float = 1e-3,
) -> dict[str, Any]:
    """Train :func:`probe_cnn` on ``train`` (images ``[N, 3, S, S]``, labels ``[N]``) with Adam
    from ``seed``; its train and validation accuracy (overall and per class)."""
    torch.manual_seed(seed)
    net = get_model("probe_cnn", num_classes=len(CLASSES))
    optimiser = torch.optim.Adam(net.parameters(), lr=lr)
    loss_fn = nn.CrossEntropyLoss()
    x, y = train
    generator = torch.Generator().manual_seed(seed)
    for _ in range(epochs):
        net.train()
        for batch in torch.randperm(len(x), generator=generator).split(batch_size):
            optimiser.zero_grad()
            loss_fn(net(x[batch].float()), y[batch]).backward()
            optimiser.step()
    return {"train": _accuracy(net, *train), "val": _accuracy(net, *val)}


def _verdict(shares: dict[str, Any], baseline: dict[str, Any]) -> list[str]:
    share = shares["add"]["all"]["motion_share"]
    frame, add, dif = (baseline[name]["val"]["acc"] for name in PROBE_INPUTS)
    lines = [
        f"ADD is {100 * share:.1f} % motion, {100 * (1 - share):.1f} % the static appearance of "
        "one frame.",
        f"Validation accuracy of the probe: one frame {100 * frame:.1f} %, ADD {100 * add:.1f} %, "
        f"DIF {100 * dif:.1f} %.",
    ]
    if share < STILL_SHARE and add - frame < STILL_GAIN:
        lines.append(
            "ADD behaves like a still image here: what it scores measures how well one frame's "
            "appearance tells the classes apart, not motion."
        )
    elif add - frame < STILL_GAIN:
        lines.append("ADD scores no better than one frame: its motion adds little here.")
    else:
        lines.append(
            f"ADD scores {100 * (add - frame):.1f} points above one frame: it carries motion the "
            "frame does not."
        )
    return lines


def check_inputs(
    data_dir: Path | str | None,
    split: Split | None = None,
    *,
    crop_roi: bool = False,
    size: int = 32,
    quick: bool = False,
    seed: int = 0,
    cache_dir: Path | str | None = None,
    progress: Progress | None = None,
) -> dict[str, Any]:
    """The report of the module docstring, as plain data (``walkintent data inputs --json``)."""
    progress = progress or _plain
    dm = WalkIntentDataModule(
        data_dir, input_form="add", crop=crop_roi, image_size=size, num_workers=0, split=split,
        seed=seed, augment=False, cache_dir=cache_dir,
    )  # fmt: skip
    dm.prepare_data()
    dm.setup("fit")
    roi = dm.roi
    rng = np.random.default_rng(seed)
    images: dict[str, dict[str, torch.Tensor]] = {}
    labels: dict[str, torch.Tensor] = {}
    picked_windows: list[tuple[np.ndarray, int]] = []
    for part in ("train", "val"):
        ds = dm.datasets[part]
        chosen = _sample(ds.labels, QUICK_WINDOWS[part] if quick else None, rng)
        out = {name: np.empty((len(chosen), 3, size, size), np.float16) for name in PROBE_INPUTS}
        for row, index in enumerate(progress(chosen, f"{part} windows")):
            frames = ds.frames(int(index))
            for name, image in probe_images(frames, size, roi).items():
                out[name][row] = image.transpose(2, 0, 1)
            cropped = frames if roi is None else crop(frames, roi)
            picked_windows.append((cropped, int(ds.labels[index])))
        images[part] = {name: torch.from_numpy(a) for name, a in out.items()}
        labels[part] = torch.from_numpy(ds.labels[chosen].astype(np.int64))
    shares = {form: class_shares(picked_windows, form, CLASSES) for form in ("add", "dif")}
    epochs = QUICK_EPOCHS if quick else EPOCHS
    baseline = {
        name: train_probe(
            (images["train"][name], labels["train"]),
            (images["val"][name], labels["val"]),
            epochs,
            seed,
        )  # fmt: skip
        for name in progress(PROBE_INPUTS, "probe CNN")
    }
    return {
        "dataset": str(dm.recordings.root),
        "split": dm.split.to_dict(),
        "crop": bool(crop_roi),
        "size": size,
        "seed": seed,
        "quick": quick,
        "windows": {part: len(labels[part]) for part in labels},
        "shares": shares,
        "probe": {"model": "probe_cnn", "epochs": epochs, "optimiser": "adam 1e-3, batch 64"},
        "baseline": baseline,
        "verdict": _verdict(shares, baseline),
    }


def check_dataset_inputs(
    data_dir: Path | str | None,
    *,
    val: str | None = None,
    test: str | None = None,
    load_progress: bool = True,
    **options: Any,
) -> dict[str, Any]:
    """``walkintent data inputs`` in one call: open ``data_dir`` (None: the default synthetic
    dataset, generated on first use), resolve the split from participant ids (None: the
    paper's) and :func:`check_inputs` it with ``options``."""
    recordings = load_recordings(data_dir, progress=load_progress)
    split = resolve_split(recordings, val=val, test=test)
    return check_inputs(recordings.root, split, **options)


def plot_input_check(result: dict[str, Any], out_png: Path) -> Path:
    """Per class: the motion share of ADD and DIF, and the probe's validation accuracy on one
    frame, ADD and DIF."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(10, 3.8))
    share_ax, acc_ax = fig.subplots(1, 2)
    x = np.arange(len(CLASSES) + 1)
    keys = [*CLASSES, "all"]
    for i, form in enumerate(("add", "dif")):
        values = [100 * result["shares"][form][k]["motion_share"] for k in keys]
        share_ax.bar(x + (i - 0.5) * 0.38, values, 0.38, label=form.upper())
    share_ax.set(xticks=x, xticklabels=keys, ylabel="motion share, %", ylim=(0, 125),
                 title="How much of the input is motion")  # fmt: skip
    share_ax.legend(loc="upper center", ncol=2)
    for i, name in enumerate(PROBE_INPUTS):
        val = result["baseline"][name]["val"]
        values = [100 * (val["per_class"][k] or 0.0) for k in CLASSES] + [100 * val["acc"]]
        acc_ax.bar(
            x + (i - 1) * 0.27, values, 0.27, label=name if name == "frame" else name.upper()
        )
    acc_ax.set(xticks=x, xticklabels=keys, ylabel="validation accuracy, %", ylim=(0, 125),
               title="Probe CNN: one frame vs ADD vs DIF")  # fmt: skip
    acc_ax.legend(loc="upper center", ncol=3)
    FigureCanvasAgg(fig)
    with atomic_path(out_png) as tmp:
        fig.savefig(tmp, format="png", dpi=110, bbox_inches="tight")
    return out_png
