"""``walkintent focus``: does a run's classifier look at the person? (Grad-CAM vs the mask)."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer
from walkintent_cli.errors import user_errors
from walkintent_cli.options import RunDataOption

from walkintent.errors import ConfigError


@user_errors
def focus(
    run_dir: Annotated[Path, typer.Argument(help="A run folder written by walkintent fit.")],
    split: Annotated[str, typer.Option(help="Participants to evaluate: val or test.")] = "val",
    data: RunDataOption = None,
    threshold: Annotated[
        float, typer.Option(min=0.0, max=1.0, help="Heatmap binarisation threshold.")
    ] = 0.5,
    target: Annotated[
        str, typer.Option(help="Class whose Grad-CAM is taken: predicted or true.")
    ] = "predicted",
    masks: Annotated[
        str | None,
        typer.Option(
            help="Mask source: depth (masks from depth, any recording) or silhouette (synthetic "
            "data). Default: the run config's focus.masks (depth)."
        ),
    ] = None,
    max_images: Annotated[
        int | None, typer.Option(min=1, help="Evaluate at most this many images.")
    ] = None,
) -> None:
    """Grad-CAM focus: Dice / IoU of the thresholded heatmap vs the person's mask.

    Writes focus.json and focus.png in the run folder and prints the figures.
    """
    from walkintent.focus import evaluate_focus

    if split not in ("val", "test"):
        raise ConfigError(f"--split must be val or test, got {split!r}")
    r = evaluate_focus(
        run_dir,
        split=split,
        data_dir=data,
        threshold=threshold,
        target=target,
        max_images=max_images,
        masks=masks,
    )
    typer.echo(
        f"{run_dir} [{r['split']}, n={r['n']}, layer {r['layer']}, threshold {r['threshold']}, "
        f"{r['target']} class, {r['masks']} masks]\n"
        f"  dice {r['dice_mean']:.4f} ± {r['dice_std']:.4f}\n"
        f"  iou  {r['iou_mean']:.4f} ± {r['iou_std']:.4f}\n"
        f"  outside-mask heat share {r['outside_mean']:.4f} ± {r['outside_std']:.4f}\n"
        f"  motion-weighted soft dice {r['motion_dice_mean']:.4f} ± {r['motion_dice_std']:.4f}\n"
        f"  -> {Path(run_dir) / 'focus.json'}, {Path(run_dir) / 'focus.png'}"
    )
