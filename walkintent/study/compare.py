"""The paper's published figures beside the study's, with the difference, table by table.

Each :class:`Comparison` is one figure: the paper's value (``paper_results.yaml``), the study's
in the paper's unit (percent, seconds, hours), ``difference = ours - paper`` and whether the two
**compare**: the same metric definition on the same network. Which columns compare:

* validation ACC: yes; the paper's F1 / precision / recall are Keras' thresholded micro
  ``Precision()``/``Recall()`` and their harmonic mean (P >= ACC >= R in every row of its
  tables; issue 13), so they compare with ``f1_keras`` / ``precision_keras`` /
  ``recall_keras``, **not** with the macro ``f1`` / ``precision`` / ``recall`` (shown beside,
  marked); the approach-3 loss (categorical cross-entropy): yes;
* focus Dice / IoU (mean and std over images), validation and test: yes (the heatmap threshold,
  0.5 of each map's maximum, is the project's: the paper states none);
* segmentation pixel accuracy, loss (binary cross-entropy), IoU, Dice: yes;
* test wrong predictions (%): yes;
* training times: never (other hardware, framework and, with ``quick``, image size and epochs);
* online metrics: the paper prints only the range of its four average online metrics (91.72 to
  98.65 %) and "accuracy above 93 %"; the study's lowest and highest of IA / wIA / IP / cIP
  compare with that range only when wIA and cIP use the per-class dynamic ``w`` (a
  ``summary.json`` with ``w_reading`` other than ``micro``; before it, ``w`` was always 3);
* trials A and B delays: yes when the shown trial is the paper's (participant, turn, speed).

A cell of another preset compares with the paper's cell at its place in the grid
(:func:`walkintent.study.paper.paper_cell`), but a different network (``quick``'s ResNet-18 for
the paper's ResNet-50) makes none of its figures compare.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace
from typing import Any

from walkintent.data.schema import TRANSITIONS
from walkintent.study.grid import MODEL_LABELS, Cell
from walkintent.study.markdown import MISSING, Table
from walkintent.study.paper import PaperResults, load_paper_results, paper_cell
from walkintent.study.results import CellResult
from walkintent.study.trials import ChosenTrial

__all__ = [
    "Comparison",
    "cell_comparisons",
    "comparison_table",
    "headline_table",
    "online_comparisons",
    "paper_tables",
    "trial_comparisons",
]

#: How each section's table is titled.
TITLES = {
    "validation": "Validation: the paper beside the study",
    "focus_val": "Focus on validation: the paper beside the study",
    "focus_test": "Focus on test: the paper beside the study",
    "segmentation_val": "Segmentation on validation (approach 3): the paper beside the study",
    "segmentation_test": "Segmentation on test (approach 3): the paper beside the study",
    "test_wrong": "Wrong test predictions: the paper beside the study",
    "online": "Online metrics of the selected cell: the paper beside the study",
    "trials": "Delays of trials A and B: the paper beside the study",
}

MACRO = "macro average: the paper's P and R are Keras' thresholded micro values"
TIME = "other hardware and framework"
THRESHOLD = "heatmap threshold 0.5 of its maximum is the project's (the paper states none)"


@dataclass(frozen=True)
class Comparison:
    """One published figure beside the study's (both in the paper's ``unit``)."""

    section: str
    cell: str
    paper_cell: str
    measure: str
    unit: str
    paper: float | None
    ours: float | None
    comparable: bool
    why: str = ""

    @property
    def difference(self) -> float | None:
        if self.paper is None or self.ours is None:
            return None
        return self.ours - self.paper

    def record(self) -> dict[str, Any]:
        return {
            "section": self.section,
            "cell": self.cell,
            "paper_cell": self.paper_cell,
            "measure": self.measure,
            "unit": self.unit,
            "paper": self.paper,
            "ours": self.ours,
            "difference": self.difference,
            "comparable": self.comparable,
            "why": self.why,
        }


Getter = Callable[[CellResult], Any]


@dataclass(frozen=True)
class _Measure:
    label: str
    paper_key: str
    ours: Getter
    unit: str = "%"
    comparable: bool = True
    why: str = ""


def _get(*path: str, scale: float = 100.0) -> Getter:
    """A getter of ``metrics[path...]`` scaled to the paper's unit (None when absent)."""

    def get(result: CellResult) -> float | None:
        node: Any = result.metrics
        for key in path:
            node = node.get(key) if isinstance(node, dict) else None
        return None if node is None else scale * float(node)

    return get


def _focus(name: str, key: str) -> Getter:
    def get(result: CellResult) -> float | None:
        figures = result.focus if name == "val" else result.focus_test
        value = (figures or {}).get(key)
        return None if value is None else 100.0 * float(value)

    return get


def _focus_measures(split: str) -> tuple[_Measure, ...]:
    """Dice and IoU (mean and std) of one split's focus: ``<key>_mean`` / ``<key>_std``."""
    return tuple(
        _Measure(label, key, _focus(split, key if key.endswith("_std") else f"{key}_mean"),
                 why=THRESHOLD)
        for label, key in (("Dice", "dice"), ("Dice std", "dice_std"), ("IoU", "iou"),
                           ("IoU std", "iou_std"))
    )  # fmt: skip


def _seg(part: str, key: str, scale: float = 100.0) -> Getter:
    return _get("segmentation", part, key, scale=scale)


def _hours(*path: str) -> Getter:
    return _get(*path, scale=1.0 / 3600.0)


MEASURES: dict[str, tuple[_Measure, ...]] = {
    "validation": (
        _Measure("ACC", "acc", _get("val", "acc")),
        _Measure("F1 (Keras)", "f1", _get("val", "f1_keras")),
        _Measure("Precision (Keras)", "precision", _get("val", "precision_keras")),
        _Measure("Recall (Keras)", "recall", _get("val", "recall_keras")),
        _Measure("Loss", "loss", _get("val", "loss", scale=1.0), unit=""),
        _Measure("F1 (macro)", "f1", _get("val", "f1"), comparable=False, why=MACRO),
        _Measure(
            "Precision (macro)", "precision", _get("val", "precision"), comparable=False, why=MACRO
        ),
        _Measure("Recall (macro)", "recall", _get("val", "recall"), comparable=False, why=MACRO),
        _Measure("Training time", "train_time_h", _hours("train_time_s"), "h", False, TIME),
    ),
    "focus_val": _focus_measures("val"),
    "focus_test": _focus_measures("test"),
    "segmentation_val": (
        _Measure("Pixel accuracy", "accuracy", _seg("val", "accuracy")),
        _Measure("Loss", "loss", _seg("val", "loss", scale=1.0), unit=""),
        _Measure("IoU", "iou", _seg("val", "iou")),
        _Measure("IoU std", "iou_std", _seg("val", "iou_std")),
        _Measure("Dice", "dice", _seg("val", "dice")),
        _Measure("Dice std", "dice_std", _seg("val", "dice_std")),
        _Measure(
            "Training time",
            "train_time_h",
            _hours("segmentation", "train_time_s"),
            "h",
            False,
            TIME,
        ),
    ),  # fmt: skip
    "segmentation_test": (
        _Measure("IoU", "iou", _seg("test", "iou")),
        _Measure("IoU std", "iou_std", _seg("test", "iou_std")),
        _Measure("Dice", "dice", _seg("test", "dice")),
        _Measure("Dice std", "dice_std", _seg("test", "dice_std")),
    ),
    "test_wrong": (
        _Measure("Wrong predictions", "wrong_pct", _get("test", "wrong_pct", scale=1.0)),
    ),
}


def _network_mismatch(cell: Cell, paper: Cell) -> str:
    if cell.model == paper.model:
        return ""
    ours, theirs = MODEL_LABELS.get(cell.model, cell.model), MODEL_LABELS.get(paper.model)
    return f"network {ours}, the paper's {theirs or paper.model}"


def cell_comparisons(
    grid: Sequence[Cell],
    results: Sequence[CellResult],
    paper: PaperResults | None = None,
) -> list[Comparison]:
    """Every published cell figure beside the study's, over ``grid`` in its order (the study's
    value None where the cell has not finished or its files predate the figure)."""
    paper = paper or load_paper_results()
    by_name = {r.cell.name: r for r in results}
    out: list[Comparison] = []
    for section, measures in MEASURES.items():
        for cell in grid:
            theirs = paper_cell(cell)
            if theirs is None or theirs.name not in paper.tables[section]:
                continue
            result = by_name.get(cell.name)
            mismatch = _network_mismatch(cell, theirs)
            for m in measures:
                published = paper.value(section, theirs.name, m.paper_key)
                if published is None:
                    continue  # e.g. the loss, printed for approach 3 only
                ours = None if result is None else m.ours(result)
                why = "; ".join(w for w in (mismatch, m.why) if w)
                out.append(
                    Comparison(section, cell.name, theirs.name, m.label, m.unit, published, ours,
                               m.comparable and not mismatch, why)
                )  # fmt: skip
    return out


def _w_reading(summary: dict[str, Any]) -> str | None:
    reading = summary.get("w_reading")
    return None if reading is None else str(reading)


def online_comparisons(
    cell: str,
    summary: dict[str, Any],
    paper: PaperResults | None = None,
    cell_obj: Cell | None = None,
) -> list[Comparison]:
    """The selected cell's online figures beside the paper's range and accuracy bound."""
    paper = paper or load_paper_results()
    online = paper.online
    reasons = []
    theirs = paper_cell(cell_obj) if cell_obj is not None else None
    if theirs is None or theirs.name != online["cell"]:
        reasons.append(f"the simulated cell is {cell}, the paper's {online['cell']}")
    reading = _w_reading(summary)
    if reading is None or reading == "micro":
        reasons.append("wIA/cIP with w counted over all classes at once (always 3), not per class")
    figures = [summary.get(k) for k in ("ia", "wia", "ip", "cip")]
    values = [100.0 * float(v) for v in figures if v is not None]
    lowest = min(values) if len(values) == 4 else None
    highest = max(values) if len(values) == 4 else None
    why = "; ".join(reasons)
    range_note = "the paper gives only the range of its four average online metrics"
    acc = summary.get("acc_post")
    return [
        Comparison("online", cell, online["cell"], "Lowest of IA/wIA/IP/cIP", "%",
                   online["metrics_min"], lowest, not reasons, "; ".join([*reasons, range_note])),
        Comparison("online", cell, online["cell"], "Highest of IA/wIA/IP/cIP", "%",
                   online["metrics_max"], highest, not reasons, "; ".join([*reasons, range_note])),
        Comparison("online", cell, online["cell"], "Accuracy (post-processed), paper: above", "%",
                   online["accuracy_above"], None if acc is None else 100.0 * float(acc),
                   not why, "; ".join([*reasons, "the paper gives a lower bound"])),
    ]  # fmt: skip


def _delay(row: dict[str, str], name: str) -> float | None:
    value = (row.get(f"delay_{name}_s") or "").strip()
    return float(value) if value else None


#: The transitions as the tables name them (the paper's columns: Walk, Turn, Walk, Stop).
DELAY_NAMES = {
    "walk": "stop → walk",
    "turn": "walk → turn",
    "walk_after_turn": "turn → walk",
    "stop": "walk → stop",
}


def trial_comparisons(
    cell: str,
    chosen: Sequence[ChosenTrial],
    paper: PaperResults | None = None,
    cell_obj: Cell | None = None,
) -> list[Comparison]:
    """The delays of the shown trials A and B beside the paper's (seconds; missed: None)."""
    paper = paper or load_paper_results()
    theirs = paper_cell(cell_obj) if cell_obj is not None else None
    out: list[Comparison] = []
    for c in chosen:
        published = paper.trials.get(c.spec.label)
        if published is None:
            continue
        reasons = []
        if not c.exact:
            reasons.append(f"trial {c.trial_id} is not the paper's ({c.spec.describe()})")
        if theirs is None or theirs.name != paper.online["cell"]:
            reasons.append(f"the simulated cell is {cell}, the paper's {paper.online['cell']}")
        for name in TRANSITIONS:
            measure = f"Trial {c.spec.label} ({c.trial_id}) delay, {DELAY_NAMES[name]}"
            out.append(
                Comparison("trials", cell, paper.online["cell"], measure, "s",
                           published.delays_s[name], _delay(c.row, name), not reasons,
                           "; ".join(reasons))
            )  # fmt: skip
    return out


def _shown(value: float | None, unit: str) -> str:
    if value is None:
        return MISSING
    return f"{value:.2f}"


def _signed(value: float | None) -> str:
    return MISSING if value is None else f"{value:+.2f}"


def comparison_table(section: str, comparisons: Sequence[Comparison]) -> Table:
    """One section's comparisons as a table: a row per figure (Markdown) and per record (CSV)."""
    rows = [
        [
            c.cell,
            c.measure + (f" ({c.unit})" if c.unit else ""),
            _shown(c.paper, c.unit),
            _shown(c.ours, c.unit),
            _signed(c.difference),
            "yes" if c.comparable else "no",
            c.why or "",
        ]
        for c in comparisons
    ]
    columns = ["Cell", "Measure", "Paper", "Study", "Difference", "Compares", "Why / note"]
    notes = [
        "Difference = study - paper, in the measure's unit (percentage points for %). "
        "Compares: the same metric definition on the same network (docs/commands.md, "
        "`walkintent study`; walkintent.study.compare). The study's value is missing where the "
        "cell has not finished or its files predate the figure."
    ]
    records = [c.record() for c in comparisons]
    return Table(TITLES.get(section, section), columns, rows, records, notes)


def paper_tables(comparisons: Sequence[Comparison]) -> dict[str, Table]:
    """``paper_<section>`` -> table, for every section with comparisons, in the order given."""
    sections = list(dict.fromkeys(c.section for c in comparisons))
    return {
        f"paper_{s}": comparison_table(s, [c for c in comparisons if c.section == s])
        for s in sections
    }


#: What the headline table calls each section.
SECTION_NAMES = {
    "validation": "Validation",
    "focus_val": "Focus (val)",
    "focus_test": "Focus (test)",
    "test_wrong": "Test",
    "online": "Online",
    "trials": "Trials",
}

#: The headline rows: these measures of the paper's selected cell, then the online figures
#: and the trials' delays.
HEADLINE: dict[str, tuple[str, ...]] = {
    "validation": ("ACC", "F1 (Keras)", "F1 (macro)"),
    "focus_val": ("Dice",),
    "focus_test": ("Dice",),
    "test_wrong": ("Wrong predictions",),
}


def headline_table(comparisons: Sequence[Comparison], paper: PaperResults | None = None) -> Table:
    """The few figures that sum the paper up (its selected cell, the online range, trials A
    and B), beside the study's: what the report and the README show first."""
    paper = paper or load_paper_results()
    cell = paper.online["cell"]
    picked = [
        c
        for c in comparisons
        if (c.paper_cell == cell and c.measure in HEADLINE.get(c.section, ()))
        or c.section in ("online", "trials")
    ]
    named = [replace(c, measure=f"{SECTION_NAMES[c.section]}: {c.measure}") for c in picked]
    table = comparison_table("headline", named)
    table.title = f"The paper's headline figures ({cell}) beside the study's"
    return table
