"""Options several commands share, declared once so that their names, defaults and help read the
same in every command (``fit``, ``cv``, ``study``, ``test``, ``simulate-trials``, …)."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

Approach = Annotated[
    int, typer.Option(min=1, max=4, help="The approach: the paper's 1, 2 or 3, or 4 (temporal).")
]
Preset = Annotated[
    str | None,
    typer.Option(
        help="quick (small CPU runs) or paper (the paper's settings). Default: paper when a CUDA "
        "GPU is present, else quick."
    ),
]
Model = Annotated[
    str | None, typer.Option(help="Registered network name, e.g. vgg16_bn, resnet18_ca.")
]
InputForm = Annotated[str | None, typer.Option("--input", help="Input form: dif or add.")]
Crop = Annotated[
    bool | None, typer.Option("--crop/--no-crop", help="Crop inputs to the dataset's ROI.")
]
Overrides = Annotated[
    list[str] | None,
    typer.Option("--set", help="Dotted config override, e.g. trainer.max_epochs=30."),
]
DataOption = Annotated[
    Path | None, typer.Option("--data", help="Dataset folder (default: the synthetic default).")
]
RunDataOption = Annotated[
    Path | None,
    typer.Option(
        "--data",
        help="Dataset folder (default: the one the run was trained on, checked unchanged; the "
        "synthetic default for a model file).",
    ),
]
DataArgument = Annotated[
    Path | None,
    typer.Argument(
        help="Dataset folder (docs/data-format.md). Default: the synthetic default, generated "
        "on first use."
    ),
]
AsJson = Annotated[bool, typer.Option("--json", help="Print one JSON object instead.")]
Quiet = Annotated[
    bool,
    typer.Option(
        "--quiet", help="No progress bars or library messages (errors and warnings still print)."
    ),
]
#: ``--force`` of the commands that write a dataset into OUT_DIR (synth, import bag / video).
ForceOutDir = Annotated[
    bool, typer.Option("--force", help="Replace the contents of a non-empty OUT_DIR.")
]
Threads = Annotated[
    int | None,
    typer.Option(min=1, help="torch threads (default: torch's; 1 is steadiest on a busy CPU)."),
]
Rule = Annotated[
    str,
    typer.Option(
        help="Decision rule: paper (the paper's post-processing, --min-duration), filter (the "
        "probabilistic online filter: an HMM forward filter, TR<->TL impossible) or none (raw "
        "argmax)."
    ),
]
