"""The paper's grid of experiments: which cells a study trains, and each cell's config.

A cell is one ``fit`` run: an approach, a registered network and an input form (DIF/ADD ×
crop/no crop). The grid is the paper's Results section: approach 1 with two backbones, approach 2
and approach 3, each on the four input forms — 16 cells. The networks depend on the preset:

* ``paper``: VGG16-BN and ResNet-50 (approach 1), ResNet-50 + channel attention (approach 2), the
  UNET classifier (approach 3) — the paper's networks.
* ``quick``: VGG16-BN and ResNet-18, ResNet-18 + channel attention, the UNET classifier at the
  quick preset's width (16). The repository registers no VGG lighter than VGG16-BN, and the pair
  exists to compare a plain convolution stack with a residual network, so VGG16-BN stays: at
  64 px it trains about 3x slower than ResNet-18 (``--only`` leaves it out when time is short).

Beyond the paper (``walkintent study --beyond``), :func:`beyond_cells` adds approach 4 per preset:
the approach-2 network of the grid as the per-window encoder of a causal temporal decoder, on DIF
without crop (``a4-resnet18_ca-dif-nocrop`` for quick), its encoder initialised from the study's
own approach-2 run of the same network and input form (:func:`encoder_cell`). These cells never
take part in the paper's selection or tables.

``--set`` overrides apply to every cell whose config has the key (``segmentation.max_epochs``
reaches approach 3 only, ``temporal.loss`` approach 4 only); a key that no approach's config has
is an error. Approach 4 computes no Grad-CAM focus, so ``focus.*`` overrides never reach it.
"""

from __future__ import annotations

import fnmatch
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from walkintent.config import ExperimentConfig, load_config, parse_override, with_overrides
from walkintent.errors import ConfigError
from walkintent.resources import read_config_text
from walkintent.run.options import FitOptions, resolve_config

__all__ = [
    "APPROACHES",
    "BEYOND_APPROACH",
    "BEYOND_FORMS",
    "GRID_MODELS",
    "INPUT_FORMS",
    "Cell",
    "beyond_cells",
    "cell_config",
    "cell_of_config",
    "encoder_cell",
    "override_scope",
    "select_cells",
    "study_grid",
]

#: The paper's approaches: the grid, its selection and its tables.
APPROACHES = (1, 2, 3)

#: Beyond the paper: the causal temporal decoder (``--beyond``).
BEYOND_APPROACH = 4

#: The input forms of the beyond-the-paper cells (the approach-4 config's own: DIF, no crop).
BEYOND_FORMS: tuple[tuple[str, bool], ...] = (("dif", False),)

#: Per preset and approach, the networks the study trains (in the paper's table order).
GRID_MODELS: dict[str, dict[int, tuple[str, ...]]] = {
    "paper": {1: ("vgg16_bn", "resnet50"), 2: ("resnet50_ca",), 3: ("unet_classifier",)},
    "quick": {1: ("vgg16_bn", "resnet18"), 2: ("resnet18_ca",), 3: ("unet_classifier",)},
}

#: The four input forms, in the paper's row order.
INPUT_FORMS: tuple[tuple[str, bool], ...] = (
    ("dif", False),
    ("dif", True),
    ("add", False),
    ("add", True),
)

#: How tables name the networks (the paper's names where it has one).
MODEL_LABELS = {
    "vgg16_bn": "VGG16-BN",
    "resnet50": "ResNet-50",
    "resnet50_ca": "ResNet-50 + attention",
    "resnet18": "ResNet-18",
    "resnet18_ca": "ResNet-18 + attention",
    "unet_classifier": "UNET classifier",
}


@dataclass(frozen=True)
class Cell:
    """One run of the grid."""

    approach: int
    model: str
    input_form: str
    crop: bool

    @property
    def name(self) -> str:
        """``a1-vgg16_bn-add-crop``: the run folder's name."""
        crop = "crop" if self.crop else "nocrop"
        return f"a{self.approach}-{self.model}-{self.input_form}-{crop}"

    @property
    def model_label(self) -> str:
        return MODEL_LABELS.get(self.model, self.model)


def study_grid(preset: str) -> list[Cell]:
    """The 16 cells of the paper's grid for ``preset``, in the paper's table order."""
    if preset not in GRID_MODELS:
        raise ConfigError(f"unknown preset {preset!r} (known: {', '.join(sorted(GRID_MODELS))})")
    return [
        Cell(approach, model, form, crop)
        for approach, models in GRID_MODELS[preset].items()
        for model in models
        for form, crop in INPUT_FORMS
    ]


def beyond_cells(preset: str) -> list[Cell]:
    """Beyond the paper: approach 4 with each approach-2 network of ``preset``'s grid, on
    :data:`BEYOND_FORMS` (``a4-resnet18_ca-dif-nocrop`` for quick)."""
    if preset not in GRID_MODELS:
        raise ConfigError(f"unknown preset {preset!r} (known: {', '.join(sorted(GRID_MODELS))})")
    return [
        Cell(BEYOND_APPROACH, model, form, crop)
        for model in GRID_MODELS[preset][2]
        for form, crop in BEYOND_FORMS
    ]


def encoder_cell(cell: Cell) -> Cell:
    """The approach-2 cell whose best checkpoint initialises an approach-4 cell's encoder."""
    return Cell(2, cell.model, cell.input_form, cell.crop)


def select_cells(cells: Sequence[Cell], patterns: Iterable[str] | None) -> list[Cell]:
    """The cells whose name matches one of the glob ``patterns`` (comma-separated allowed).

    No patterns selects every cell; a pattern that matches no cell is a :class:`ConfigError`,
    so a typo never silently runs nothing.
    """
    chosen = [p.strip() for text in patterns or () for p in text.split(",") if p.strip()]
    if not chosen:
        return list(cells)
    names = [c.name for c in cells]
    beyond = [c.name for preset in GRID_MODELS for c in beyond_cells(preset)]
    for pattern in chosen:
        if not fnmatch.filter(names, pattern):
            hint = ""
            if not any(c.approach == BEYOND_APPROACH for c in cells) and fnmatch.filter(
                beyond, pattern
            ):
                hint = "; approach 4's cells are run with --beyond"
            listed = ", ".join(names) + hint
            raise ConfigError(f"--only {pattern!r} matches no cell of the grid (cells: {listed})")
    return [c for c in cells if any(fnmatch.fnmatchcase(c.name, p) for p in chosen)]


def _approach_config(approach: int, preset: str) -> dict[str, Any]:
    return load_config(f"approach{approach}", preset=preset)


def _refusal(approach: int, config: dict[str, Any], key: str, value: Any) -> ConfigError | None:
    """None when ``config`` takes ``key=value``, else why not."""
    if approach == BEYOND_APPROACH and key.split(".")[0] == "focus":
        return ConfigError("approach 4 computes no Grad-CAM focus")
    try:
        with_overrides(config, {key: value})
    except ConfigError as exc:
        return exc
    return None


def override_scope(
    preset: str, overrides: Sequence[str], approaches: Sequence[int] = APPROACHES
) -> dict[str, tuple[int, ...]]:
    """For each ``key=value`` override, those of ``approaches`` whose config has the key (the
    paper's three by default; a study with ``--beyond`` adds approach 4).

    Raises :class:`ConfigError` for a malformed override or one that none of them accepts.
    """
    configs = {a: _approach_config(a, preset) for a in approaches}
    scope: dict[str, tuple[int, ...]] = {}
    for text in overrides:
        key, value = parse_override(text)
        accepted: list[int] = []
        error: ConfigError | None = None
        for approach, config in configs.items():
            refused = _refusal(approach, config, key, value)
            if refused is None:
                accepted.append(approach)
            else:
                error = error or refused
        if not accepted:
            assert error is not None
            hint = ""
            if BEYOND_APPROACH not in configs:
                beyond = _approach_config(BEYOND_APPROACH, preset)
                if _refusal(BEYOND_APPROACH, beyond, key, value) is None:
                    hint = "; it is approach 4's, which runs with --beyond"
            raise ConfigError(f"--set {text!r}: no approach accepts it ({error}{hint})")
        scope[text] = tuple(accepted)
    return scope


def frames_preset(preset: str) -> str:
    """Approach 4's preset for a window-encoder cell: ``<preset>-frames`` when approach4.yaml
    has one (``quick`` → ``quick-frames``: its ``quick`` is the kinematics-only recipe)."""
    import yaml

    raw = yaml.safe_load(read_config_text("approach4")) or {}
    candidate = f"{preset}-frames"
    return candidate if candidate in (raw.get("presets") or {}) else preset


def cell_config(
    cell: Cell,
    preset: str,
    overrides: Sequence[str] = (),
    *,
    approaches: Sequence[int] | None = None,
    init_from: str | Path | None = None,
) -> dict[str, Any]:
    """The resolved config of ``cell``: the approach's YAML, the preset, the overrides its config
    accepts, then the cell's own network and input form (which no override can change).

    ``approaches``: the scope the overrides are checked against (default: the paper's three and
    the cell's own); ``init_from``: an approach-4 cell's ``temporal.init_from`` (the run folder of
    its :func:`encoder_cell`).
    """
    if approaches is None:
        approaches = tuple(dict.fromkeys((*APPROACHES, cell.approach)))
    scope = override_scope(preset, overrides, approaches)
    if init_from is not None and cell.approach == BEYOND_APPROACH:
        preset = frames_preset(preset)  # the window encoder's recipe of approach 4
    config = resolve_config(
        FitOptions(
            approach=cell.approach,
            preset=preset,
            model=cell.model,
            input_form=cell.input_form,
            crop=cell.crop,
            overrides=[text for text in overrides if cell.approach in scope[text]],
            name=cell.name,
        )
    )
    if init_from is not None:
        if cell.approach != BEYOND_APPROACH:
            raise ConfigError(f"{cell.name}: temporal.init_from is approach 4's")
        config = with_overrides(config, {"temporal.init_from": str(init_from)})
    return config


def cell_of_config(config: ExperimentConfig) -> Cell:
    """The cell a resolved config describes (e.g. for ``walkintent cv``'s folder names)."""
    data = config.data
    return Cell(int(config.approach), str(config.model.name), str(data.input_form),
                bool(data.crop))  # fmt: skip
