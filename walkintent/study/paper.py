"""The paper's published figures (``paper_results.yaml``, shipped in the package), read and checked.

The file holds what the paper's tables print, in its units (percentages as 97.02, losses,
hours, seconds), keyed by the ``paper`` preset's cell names. :func:`load_paper_results` reads it
with :mod:`importlib.resources` and checks every field's type and every section's cells, so a
typo in the data is an error naming the field, never a silently missing comparison.

:func:`paper_cell` maps a cell of any preset onto the paper's cell at the same place of the
grid (``quick``'s ResNet-18 onto the paper's ResNet-50), which the side-by-side tables
(:mod:`walkintent.study.compare`) use to find the paper's row.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from functools import lru_cache
from importlib.resources import files
from typing import Any

import yaml

from walkintent.data.schema import TRANSITIONS
from walkintent.errors import ConfigError
from walkintent.study.grid import GRID_MODELS, Cell, study_grid

__all__ = [
    "PAPER_FILE",
    "SECTIONS",
    "PaperResults",
    "PaperTrial",
    "load_paper_results",
    "paper_cell",
    "selected_cell_place",
]

PAPER_FILE = "paper_results.yaml"

#: Per table section: its required fields, then the fields only some cells have.
SECTIONS: dict[str, tuple[tuple[str, ...], tuple[str, ...]]] = {
    "validation": (("acc", "f1", "precision", "recall", "train_time_h"), ("loss",)),
    "focus_val": (("dice", "dice_std", "iou", "iou_std"), ()),
    "focus_test": (("dice", "dice_std", "iou", "iou_std"), ()),
    "segmentation_val": (
        ("accuracy", "loss", "iou", "iou_std", "dice", "dice_std", "train_time_h"),
        (),
    ),
    "segmentation_test": (("iou", "iou_std", "dice", "dice_std"), ()),
    "test_wrong": (("wrong_pct",), ()),
}

#: Which approaches each section covers in the paper (its tables cover no more).
SECTION_APPROACHES: dict[str, tuple[int, ...]] = {
    "validation": (1, 2, 3),
    "focus_val": (1, 2, 3),
    "focus_test": (1, 2),
    "segmentation_val": (3,),
    "segmentation_test": (3,),
    "test_wrong": (2,),
}

ONLINE_FIELDS = ("metrics_min", "metrics_max", "accuracy_above")


@dataclass(frozen=True)
class PaperTrial:
    """One of the paper's representative trials and its published delays (s, per transition)."""

    label: str
    participant: int
    turn: str
    speed_mps: float
    delays_s: dict[str, float]


@dataclass(frozen=True)
class PaperResults:
    """``tables[section][paper cell][field]``; ``online``: the selected cell's online figures;
    ``trials``: the representative trials by label (``A``, ``B``)."""

    tables: dict[str, dict[str, dict[str, float]]]
    online: dict[str, Any]
    trials: dict[str, PaperTrial]

    def value(self, section: str, cell: str, field: str) -> float | None:
        return self.tables.get(section, {}).get(cell, {}).get(field)


def _number(where: str, value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ConfigError(f"{PAPER_FILE}: {where} must be a number, got {value!r}")
    return float(value)


def _mapping(where: str, value: Any) -> dict[str, Any]:
    if not isinstance(value, dict):
        raise ConfigError(f"{PAPER_FILE}: {where} must be a mapping, got {type(value).__name__}")
    return value


def _section(name: str, raw: Any) -> dict[str, dict[str, float]]:
    required, optional = SECTIONS[name]
    expected = {c.name for c in study_grid("paper") if c.approach in SECTION_APPROACHES[name]}
    rows = _mapping(name, raw)
    if set(rows) != expected:
        missing, extra = sorted(expected - set(rows)), sorted(set(rows) - expected)
        raise ConfigError(f"{PAPER_FILE}: {name} has cells missing {missing} / unknown {extra}")
    out: dict[str, dict[str, float]] = {}
    for cell, fields in rows.items():
        fields = _mapping(f"{name}.{cell}", fields)
        unknown = set(fields) - set(required) - set(optional)
        absent = set(required) - set(fields)
        if unknown or absent:
            raise ConfigError(
                f"{PAPER_FILE}: {name}.{cell}: missing {sorted(absent)} / unknown {sorted(unknown)}"
            )
        out[cell] = {k: _number(f"{name}.{cell}.{k}", v) for k, v in fields.items()}
    return out


def _trial(label: str, raw: Any) -> PaperTrial:
    where = f"trials.{label}"
    fields = _mapping(where, raw)
    participant = fields.get("participant")
    if isinstance(participant, bool) or not isinstance(participant, int):
        raise ConfigError(f"{PAPER_FILE}: {where}.participant must be an integer")
    turn = fields.get("turn")
    if turn not in ("left", "right"):
        raise ConfigError(f"{PAPER_FILE}: {where}.turn must be left or right, got {turn!r}")
    delays = _mapping(f"{where}.delays_s", fields.get("delays_s"))
    if set(delays) != set(TRANSITIONS):
        raise ConfigError(f"{PAPER_FILE}: {where}.delays_s must have {', '.join(TRANSITIONS)}")
    return PaperTrial(
        label=label,
        participant=participant,
        turn=turn,
        speed_mps=_number(f"{where}.speed_mps", fields.get("speed_mps")),
        delays_s={k: _number(f"{where}.delays_s.{k}", delays[k]) for k in TRANSITIONS},
    )


def parse_paper_results(text: str) -> PaperResults:
    """Check and convert the text of a ``paper_results.yaml`` (see the module doc)."""
    data = _mapping("the file", yaml.safe_load(text))
    tables = {name: _section(name, data.get(name)) for name in SECTIONS}
    online_raw = _mapping("online", data.get("online"))
    cells = {c.name for c in study_grid("paper")}
    if online_raw.get("cell") not in cells:
        raise ConfigError(f"{PAPER_FILE}: online.cell must be a cell of the paper's grid")
    online: dict[str, Any] = {"cell": online_raw["cell"]}
    online.update({k: _number(f"online.{k}", online_raw.get(k)) for k in ONLINE_FIELDS})
    trials_raw = _mapping("trials", data.get("trials"))
    trials = {str(label): _trial(str(label), raw) for label, raw in trials_raw.items()}
    return PaperResults(tables, online, trials)


@lru_cache(maxsize=1)
def load_paper_results() -> PaperResults:
    """The shipped ``paper_results.yaml``, checked (read once per process)."""
    text = (files("walkintent.study") / PAPER_FILE).read_text(encoding="utf-8")
    return parse_paper_results(text)


def paper_cell(cell: Cell) -> Cell | None:
    """The paper's cell at ``cell``'s place in the grid: same approach, input form and crop, the
    paper preset's network at the position ``cell``'s network has in its own preset's grid
    (None for a network no preset's grid has, or an approach beyond the paper's)."""
    paper_models = GRID_MODELS["paper"].get(cell.approach)
    if paper_models is None:
        return None
    for models in GRID_MODELS.values():
        found = models.get(cell.approach, ())
        if cell.model in found:
            model = paper_models[found.index(cell.model)]
            return Cell(cell.approach, model, cell.input_form, cell.crop)
    return None


def selected_cell_place(cells: Sequence[Cell], paper: PaperResults | None = None) -> Cell | None:
    """The cell of ``cells`` at the place of the paper's selected cell (``online.cell``:
    approach 2, ADD, crop), the one whose simulation stands beside the paper's online range and
    trials A and B; None when ``cells`` has none there."""
    wanted = (paper or load_paper_results()).online["cell"]
    for cell in cells:
        theirs = paper_cell(cell)
        if theirs is not None and theirs.name == wanted:
            return cell
    return None
