"""Quantitative focus evaluation of a run: does the classifier's Grad-CAM fall on the person?

:func:`evaluate_focus` loads a run's best classifier, computes Grad-CAM heatmaps at its
``cam_layer`` for every image of a split and compares them with the person's masks
(``build_datamodule(config, data_dir, masks=...)``, default the run config's ``focus.masks``,
``depth`` when absent) with
:class:`walkintent.metrics.CamMaskFocus`. It writes ``focus.json`` and ``focus.png`` in the run
folder (or ``out``) and returns the figures:

* the paper's measure: ``dice_mean, dice_std, iou_mean, iou_std`` (heatmap >= ``threshold``);
* beyond the paper: ``outside_mean, outside_std`` (share of heatmap mass outside the mask) and
  ``motion_dice_mean, motion_dice_std`` (soft Dice vs the motion-weighted mask, see
  :func:`walkintent.metrics.functional.motion_intensity`);
* ``n, threshold, layer, split, target, masks, input_form``.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import torch

from walkintent.atomic import atomic_path
from walkintent.errors import ConfigError
from walkintent.focus.plots import plot_focus_grid
from walkintent.gradcam import GradCAM
from walkintent.metrics.focus import CamMaskFocus
from walkintent.metrics.functional.focus import cam_mask_scores, motion_intensity
from walkintent.run.folder import RunFolder
from walkintent.run.recipe import build_datamodule, load_classifier

__all__ = ["evaluate_focus", "layer_name"]

TARGETS = ("predicted", "true")


def layer_name(model: torch.nn.Module, layer: torch.nn.Module) -> str:
    """The dotted name of ``layer`` inside ``model`` ("?" if it is not a submodule)."""
    for name, module in model.named_modules():
        if module is layer:
            return name
    return "?"


def evaluate_focus(
    run_dir: str | Path,
    split: str = "val",
    data_dir: str | Path | None = None,
    threshold: float = 0.5,
    target: str = "predicted",
    max_images: int | None = None,
    *,
    masks: str | None = None,
    out: str | Path | None = None,
    n_examples: int = 4,
) -> dict[str, Any]:
    """Grad-CAM focus figures of a run's best classifier on ``split`` (see module doc)."""
    if split not in ("train", "val", "test"):
        raise ConfigError(f"split must be train, val or test, got {split!r}")
    if target not in TARGETS:
        raise ConfigError(f"target must be 'predicted' or 'true', got {target!r}")
    if not 0.0 <= threshold <= 1.0:
        raise ConfigError(f"threshold must be in [0, 1], got {threshold}")
    run = RunFolder(run_dir)
    typed = run.experiment()
    module = load_classifier(run)
    net = module.net.eval()
    layer = net.cam_layer
    input_form = typed.data.input_form
    masks = masks or typed.focus.masks
    dm = build_datamodule(typed, run.dataset(data_dir), masks=masks)
    # in order, no shuffling (the train split keeps its augmentation: prefer val / test)
    loader = dm._loader(dm._dataset(split), None)

    cam = GradCAM(net, layer)
    metric = CamMaskFocus(threshold=threshold)
    keep_images: list[np.ndarray] = []
    keep_heat: list[np.ndarray] = []
    keep_mask: list[np.ndarray] = []
    dice_all: list[np.ndarray] = []
    labels_all: list[np.ndarray] = []
    preds_all: list[np.ndarray] = []
    n = 0
    for batch in loader:
        image, label, mask = batch[0], batch[1], batch[2]
        if max_images is not None:
            if n >= max_images:
                break
            image, label, mask = (
                image[: max_images - n],
                label[: max_images - n],
                mask[: max_images - n],
            )
        heat, logits, _ = cam(image, "predicted" if target == "predicted" else label)
        motion = motion_intensity(image, input_form)
        metric.update(heat, mask, motion)
        dice_all.append(cam_mask_scores(heat, mask, threshold)["dice"].numpy())
        labels_all.append(label.numpy())
        preds_all.append(logits.argmax(1).numpy())
        keep_images.append(image.permute(0, 2, 3, 1).numpy())
        keep_heat.append(heat[:, 0].numpy())
        keep_mask.append(mask[:, 0].numpy())
        n += image.shape[0]
    if n == 0:
        raise ConfigError(f"{run_dir}: the {split} split has no images")

    figures = {k: float(v) for k, v in metric.compute().items()}
    result: dict[str, Any] = {
        "dice_mean": figures["dice"],
        "dice_std": figures["dice_std"],
        "iou_mean": figures["iou"],
        "iou_std": figures["iou_std"],
        "n": n,
        "threshold": threshold,
        "layer": layer_name(net, layer),
        "split": split,
        "target": target,
        "masks": masks,
        "input_form": input_form,
        "outside_mean": figures["outside"],
        "outside_std": figures["outside_std"],
        "motion_dice_mean": figures["motion_dice"],
        "motion_dice_std": figures["motion_dice_std"],
    }
    out_dir = Path(out) if out is not None else run.path
    with atomic_path(out_dir / "focus.json") as tmp:
        tmp.write_text(json.dumps(result, indent=2) + "\n")

    dice = np.concatenate(dice_all)
    order = np.argsort(-dice, kind="stable")
    k = min(n_examples, n)
    chosen = np.concatenate([order[:k], order[::-1][:k]])
    images, heats, msks = (np.concatenate(a) for a in (keep_images, keep_heat, keep_mask))
    labels, preds = np.concatenate(labels_all), np.concatenate(preds_all)
    if images.shape[-1] != 3:  # single-channel inputs
        images = np.repeat(images[..., :1], 3, axis=-1)
    titles = [f"#{i} dice {dice[i]:.2f}\ny={labels[i]} p={preds[i]}" for i in chosen]
    plot_focus_grid(images[chosen], heats[chosen], msks[chosen], titles, out_dir / "focus.png")
    return result
