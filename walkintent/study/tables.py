"""The study's tables, in the layout of the paper's Results tables.

1. ``validation`` — validation ACC, the paper's F1 / precision / recall (Keras' thresholded
   micro ``*_keras``, the ones that compare with the paper's) beside the macro ones, the loss
   and training time per model and input form (the paper's Tables 3 and 6);
2. ``focus`` and ``focus_test`` — Grad-CAM focus on validation and on test, Dice and IoU mean ±
   std, input forms × models (Tables 4 and 7, and the appendix's test table);
3. ``segmentation`` — approach 3's UNET: pixel accuracy, loss, IoU and Dice mean ± std per
   input form (Table 5 and the appendix's test table);
4. ``test_wrong`` — wrongly classified test windows (%), input forms × models (Table 8, there for
   the final model only);
5. ``simulation`` — the trial simulations of the study's selected cell and, when it is another
   cell, of the paper's selected cell (approach 2, ADD, crop, at its place in the study's grid),
   one column each: mean IA / wIA / IP / cIP, median delay per transition, share within the
   0.64 s budget (Table 9 and the text around it), and beyond the paper the share within
   ±0.64 s, the false switches per trial and the per-frame mAP;
6. ``rules`` — beyond the paper: the same cells' online results per decision rule (raw, the
   paper's, the filter, re-applied to the same probabilities: the summary's ``by_rule``);
7. ``trials`` — the delays of the representative trials A and B in the paper's layout (Walk,
   Turn, Walk, Stop), the paper's rows beside (:func:`trial_delays_table`).

The paper's published figures beside the study's are :mod:`walkintent.study.compare`'s
``paper_*`` tables.

Beyond the paper (``walkintent study --beyond``, :func:`write_beyond_tables`):

8. ``beyond`` — approach 4 beside the paper's best cell: one row per cell and decision rule from
   each simulation summary's ``by_rule`` (whole-trial ACC, IA, within ±0.64 s, missed
   transitions, false switches per trial, median delays, the per-frame mAP);
9. ``beyond_windows`` — the approach-4 cells' window-level val/test ACC and F1, which are over
   every window of whole trials and do not compare with tables 1 and 4 (balanced sequences).

The Markdown shows percentages as the paper does; the CSV holds the raw figures in [0, 1] (and
``wrong_pct`` in %, as ``metrics.json``), one row per run.
"""

from __future__ import annotations

import json
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

from walkintent.data.schema import TRANSITIONS
from walkintent.study.grid import INPUT_FORMS, Cell
from walkintent.study.markdown import MISSING, Table, duration, pct, pct_pm, write_table
from walkintent.study.paper import PaperTrial
from walkintent.study.results import CellResult
from walkintent.study.trials import ChosenTrial

__all__ = [
    "TRANSITION_LABELS",
    "beyond_table",
    "beyond_windows_table",
    "focus_table",
    "rule_text",
    "rules_table",
    "rules_tables",
    "segmentation_table",
    "simulation_table",
    "simulations_table",
    "test_wrong_table",
    "trial_delays_table",
    "validation_table",
    "write_beyond_tables",
    "write_study_tables",
]

TRANSITION_LABELS = {
    "walk": "stop → walk",
    "turn": "walk → turn",
    "walk_after_turn": "turn → walk",
    "stop": "walk → stop",
}


def _form(cell: Cell) -> list[str]:
    return [cell.input_form.upper(), str(cell.crop)]


def _ident(cell: Cell) -> dict[str, Any]:
    return {
        "cell": cell.name,
        "approach": cell.approach,
        "model": cell.model,
        "input_form": cell.input_form,
        "crop": cell.crop,
    }


def _models(results: Sequence[CellResult]) -> list[tuple[int, str]]:
    return list(dict.fromkeys((r.cell.approach, r.cell.model) for r in results))


def _label(results: Sequence[CellResult], key: tuple[int, str]) -> str:
    cell = next(r.cell for r in results if (r.cell.approach, r.cell.model) == key)
    return f"{cell.model_label} (approach {cell.approach})"


def _wide(
    results: Sequence[CellResult],
    columns_per_model: Sequence[str],
    values: Callable[[CellResult], list[str]],
) -> tuple[list[str], list[list[str]]]:
    """Rows = input forms, column groups = models: the paper's layout for focus and errors.

    ``values(result)`` gives the strings of one model's columns for one input form.
    """
    models = _models(results)
    by_key = {(r.cell.approach, r.cell.model, r.cell.input_form, r.cell.crop): r for r in results}
    columns = ["Input", "Crop"]
    for key in models:
        columns.extend(f"{_label(results, key)} {c}".strip() for c in columns_per_model)
    rows = []
    for form, crop in INPUT_FORMS:
        if not any((a, m, form, crop) in by_key for a, m in models):
            continue
        row = [form.upper(), str(crop)]
        for a, m in models:
            found = by_key.get((a, m, form, crop))
            row.extend(values(found) if found else [MISSING] * len(columns_per_model))
        rows.append(row)
    return columns, rows


#: The validation columns: the accuracy, the paper's (Keras') P/R/F1, then the macro ones.
VALIDATION_KEYS = (
    ("acc", "ACC (%)"),
    ("f1_keras", "F1 Keras (%)"),
    ("precision_keras", "Precision Keras (%)"),
    ("recall_keras", "Recall Keras (%)"),
    ("f1", "F1 macro (%)"),
    ("precision", "Precision macro (%)"),
    ("recall", "Recall macro (%)"),
)


def _number_or_missing(value: Any, digits: int = 2) -> str:
    return MISSING if value is None else f"{float(value):.{digits}f}"


def validation_table(results: Sequence[CellResult]) -> Table:
    rows, records = [], []
    for r in results:
        val = r.metrics["val"]
        label = f"{r.cell.model_label} (approach {r.cell.approach})"
        figures = [pct(val.get(k)) for k, _ in VALIDATION_KEYS]
        loss = _number_or_missing(val.get("loss"), 3)
        train_time = duration(r.metrics.get("train_time_s"))
        rows.append([label, *_form(r.cell), *figures, loss, train_time])
        records.append(
            {
                **_ident(r.cell),
                **{f"val_{k}": val.get(k) for k, _ in VALIDATION_KEYS},
                "val_macro_f1": val.get("macro_f1"),
                "val_loss": val.get("loss"),
                "train_time_s": r.metrics.get("train_time_s"),
            }
        )
    columns = ["Model", "Input", "Crop", *(label for _, label in VALIDATION_KEYS), "Loss"]
    columns.append("Training time")
    notes = [
        "The Keras columns are what the paper's tables report (P >= ACC >= R in all its rows): "
        "Keras' default Precision()/Recall(), micro over the one-hot outputs thresholded at 0.5, "
        "and their harmonic mean; compare those with the paper. The macro columns are the "
        "macro averages and the harmonic mean of the macro precision and recall (the paper's "
        "formulas as written; macro recall equals accuracy on a balanced split). A run whose "
        "metrics.json predates the Keras figures shows — there. Loss: the cross-entropy of the "
        "best checkpoint (from the training log where metrics.json has none). Each run keeps "
        "its best checkpoint by validation F1 (macro). Training time: the classifier stage "
        "(approach 3's segmentation stage is in the segmentation table)."
    ]
    return Table("Validation results", columns, rows, records, notes)


def focus_table(results: Sequence[CellResult], split: str = "val") -> Table:
    """Grad-CAM focus of each cell on ``split`` (``val``: ``focus.json``; ``test``:
    ``focus-test/focus.json``), input forms × models; cells without it are left out."""

    def figures(r: CellResult) -> dict[str, Any]:
        return r.focus if split == "val" else r.focus_test

    present = [r for r in results if figures(r)]
    columns, rows = _wide(
        present,
        ("Dice (± std)", "IoU (± std)"),
        lambda r: [
            pct_pm(figures(r).get("dice_mean"), figures(r).get("dice_std")),
            pct_pm(figures(r).get("iou_mean"), figures(r).get("iou_std")),
        ],
    )
    keys = ("split", "n", "dice_mean", "dice_std", "iou_mean", "iou_std")
    keys += ("masks", "threshold", "target", "layer")
    records = [{**_ident(r.cell), **{k: figures(r).get(k) for k in keys}} for r in present]
    first = figures(present[0]) if present else {}
    name = "validation" if split == "val" else "test"
    notes = [
        f"Grad-CAM of the predicted class at each network's last convolutional layer, "
        f"thresholded at {first.get('threshold', 0.5)} of its maximum, against the person's "
        f"{first.get('masks', 'depth')} masks on the {name} windows (%, mean ± std over "
        "windows)."
    ]
    title = f"Focus evaluation ({name} Grad-CAMs)"
    return Table(title, columns, rows, records, notes)


def segmentation_table(results: Sequence[CellResult]) -> Table:
    rows, records = [], []
    for r in results:
        seg = r.metrics.get("segmentation")
        if not seg:
            continue
        val, test = seg.get("val", {}), seg.get("test", {})
        rows.append(
            [
                *_form(r.cell),
                pct(val.get("accuracy")),
                _number_or_missing(val.get("loss"), 3),
                pct_pm(val.get("iou"), val.get("iou_std")),
                pct_pm(val.get("dice"), val.get("dice_std")),
                pct_pm(test.get("iou"), test.get("iou_std")),
                pct_pm(test.get("dice"), test.get("dice_std")),
                duration(seg.get("train_time_s")),
            ]
        )
        record: dict[str, Any] = {**_ident(r.cell), "masks": seg.get("masks")}
        for part, figures in (("val", val), ("test", test)):
            for key in ("accuracy", "loss", "iou", "iou_std", "dice", "dice_std"):
                record[f"{part}_{key}"] = figures.get(key)
        records.append({**record, "train_time_s": seg.get("train_time_s")})
    columns = ["Input", "Crop", "Val pixel accuracy (%)", "Val loss", "Val IoU (± std)"]
    columns += ["Val Dice (± std)", "Test IoU (± std)", "Test Dice (± std)", "Training time"]
    notes = [
        "Approach 3, stage 1: the UNET's leg segmentation (%, mean ± std over images). Pixel "
        "accuracy: the share of pixels classified right, pooled over the split (— for a run "
        "trained before it was computed); loss: the binary cross-entropy of the best "
        "checkpoint (the lowest validation loss of the training log where metrics.json has "
        "none)."
    ]
    return Table("Segmentation (approach 3, UNET)", columns, rows, records, notes)


def test_wrong_table(results: Sequence[CellResult]) -> Table:
    columns, rows = _wide(
        results, ("",), lambda r: [f"{float(r.metrics['test']['wrong_pct']):.2f}"]
    )
    keys = ("wrong_pct", "acc", "f1", "precision", "recall")
    records = [
        {**_ident(r.cell), **{f"test_{k}": r.metrics["test"].get(k) for k in keys}} for r in results
    ]
    notes = ["Share of the test windows classified wrongly by each run's best checkpoint (%)."]
    return Table("Wrong predictions on the test set (%)", columns, rows, records, notes)


def _delay(d: dict[str, Any]) -> str:
    median = d.get("median_s")
    shown = MISSING if median is None else f"{median:+.2f}"
    found, missed = int(d.get("detected", 0)), int(d.get("missed", 0))
    return f"{shown} ({found}/{found + missed} detected, {pct(d.get('within_budget'))} % within)"


def _plain(value: Any) -> str:
    if isinstance(value, float):
        return f"{value:g}"
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(_plain(v) for v in value) + "]"
    return str(value)


def rule_text(rule: str | None, params: dict[str, Any] | None, min_duration_s: Any = None) -> str:
    """The decision rule of a simulation in words, with its parameters (older summaries, from
    before ``rule`` was recorded, were the paper's rule with ``min_duration_s``)."""
    params = dict(params or {})
    if rule in (None, "paper"):
        duration = params.get("min_duration_s", min_duration_s)
        forbidden = params.get("forbidden", [[2, 3], [3, 2]])
        lock = "TR↔TL forbidden" if forbidden else "TR↔TL allowed"
        return f"the paper's post-processing (minimum action duration {_plain(duration)} s, {lock})"
    if rule == "none":
        return "no decision rule (the raw argmax of every window)"
    shown = ", ".join(f"{k} {_plain(v)}" for k, v in params.items() if k != "forbidden")
    name = "the probabilistic filter" if rule == "filter" else f"the rule {rule!r}"
    return f"{name} ({shown})" if shown else name


def simulation_table(cell: str, summary: dict[str, Any]) -> Table:
    budget = float(summary.get("budget_s", 0.64))
    people = ", ".join(map(str, summary.get("participants", [])))
    rows = [
        ["Trials", f"{summary.get('trials')} (participants {people})"],
        *[[f"{k} (%)", pct(summary.get(k.lower()))] for k in ("IA", "wIA", "IP", "cIP")],
    ]
    accuracy = f"{pct(summary.get('acc_raw'))} / {pct(summary.get('acc_post'))}"
    rows.append(["Accuracy raw / post-processed (%)", accuracy])
    delays = summary.get("delays", {})
    for name, label in TRANSITION_LABELS.items():
        if name in delays:
            rows.append([f"Median delay, {label} (s)", _delay(delays[name])])
    rows.append([f"Within {budget:g} s, all transitions (%)", pct(summary.get("within_budget"))])
    if "within_window" in summary:
        rows.append([f"Within ±{budget:g} s, all transitions (%)",
                     pct(summary.get("within_window"))])  # fmt: skip
    if "false_switches_per_trial" in summary:
        rows.append(["False switches per trial", _number(summary["false_switches_per_trial"])])
    if "frame_map" in summary:
        rows.append(["Per-frame mAP (%)", pct(summary.get("frame_map"))])
    rule = summary.get("rule")
    record: dict[str, Any] = {
        "cell": cell,
        "trials": summary.get("trials"),
        "participants": " ".join(map(str, summary.get("participants", []))),
        "rule": rule or "paper",
        "rule_params": json.dumps(summary.get("rule_params") or {}),
        "min_duration_s": summary.get("min_duration_s"),
        **{k: summary.get(k) for k in ("ia", "wia", "ip", "cip")},
        **{f"{k}_raw": (summary.get("raw") or {}).get(k) for k in ("ia", "wia", "ip", "cip")},
        "acc_raw": summary.get("acc_raw"),
        "acc_post": summary.get("acc_post"),
    }
    for name, d in delays.items():
        for key in ("median_s", "mean_s", "detected", "missed", "within_budget", "within_window"):
            if key in d:
                record[f"{name}_{key}"] = d.get(key)
    record["within_budget"] = summary.get("within_budget")
    for key in ("within_window", "missed", "false_switches", "false_switches_per_trial"):
        if key in summary:
            record[key] = summary[key]
    if "frame_map" in summary:
        record["frame_map"] = summary["frame_map"]
        record.update({f"frame_ap_{c}": v for c, v in (summary.get("frame_ap") or {}).items()})
    words = rule_text(rule, summary.get("rule_params"), summary.get("min_duration_s"))
    notes = [
        f"Cell {cell}, decisions after {words}. IA/wIA/IP/cIP: the mean over "
        "trials of each trial's mean; delays: decision time minus the ground-truth transition "
        f"(negative = early); budget {budget:g} s = one healthy step at 1 m/s (within {budget:g} "
        f"s counts any early detection, within ±{budget:g} s only those at most {budget:g} s "
        "early). False switches: accepted changes to a class the ground truth does not have "
        "there that detect no transition. Per-frame mAP: average precision of each class's "
        "probability over every decision, pooled, averaged over the classes."
    ]
    return Table(f"Trial simulations ({cell})", ["Measure", "Value"], rows, [record], notes)


#: A simulated cell for the tables: (cell name, its role in words or "", its summary).
Simulation = tuple[str, str, dict[str, Any]]


def _titled(cell: str, role: str) -> str:
    return f"{cell} ({role})" if role else cell


def simulations_table(simulations: Sequence[Simulation]) -> Table:
    """:func:`simulation_table` of several cells side by side: one value column per cell, one
    CSV record per cell (with its ``role``)."""
    singles = [simulation_table(cell, summary) for cell, _, summary in simulations]
    if len(singles) == 1:
        singles[0].records[0]["role"] = simulations[0][1]
        return singles[0]
    measures = list(dict.fromkeys(row[0] for t in singles for row in t.rows))
    values = [dict(t.rows) for t in singles]
    rows = [[m, *(v.get(m, MISSING) for v in values)] for m in measures]
    records = []
    for (_, role, _), table in zip(simulations, singles, strict=True):
        records.append({**table.records[0], "role": role})
    names = [_titled(cell, role) for cell, role, _ in simulations]
    title = "Trial simulations (" + "; ".join(cell for cell, _, _ in simulations) + ")"
    notes = [note for t in singles for note in t.notes]
    return Table(title, ["Measure", *names], rows, records, notes)


def _number(value: float | None, digits: int = 2) -> str:
    return MISSING if value is None else f"{value:.{digits}f}"


def rules_table(cell: str, summary: dict[str, Any]) -> Table:
    """Beyond the paper: online results per decision rule, on the same probabilities."""
    budget = float(summary.get("budget_s", 0.64))
    by_rule = summary.get("by_rule") or {}
    columns = ["Rule", "ACC (%)", "IA (%)", f"Within ±{budget:g} s (%)", "Missed"]
    columns += [
        "False switches/trial",
        *[f"Median delay, {t} (s)" for t in TRANSITION_LABELS.values()],
    ]
    rows, records = [], []
    for name, r in by_rule.items():
        delays = r.get("delays", {})
        medians = [(delays.get(t) or {}).get("median_s") for t in TRANSITION_LABELS]
        rows.append(
            [
                name,
                pct(r.get("acc")),
                pct(r.get("ia")),
                pct(r.get("within_window")),
                str(r.get("missed", MISSING)),
                _number(r.get("false_switches_per_trial")),
                *[MISSING if m is None else f"{m:+.2f}" for m in medians],
            ]
        )
        record: dict[str, Any] = {"cell": cell, "rule": name, "params": json.dumps(r.get("params"))}
        for key in ("acc", "ia", "wia", "ip", "cip", "within_window", "within_budget", "missed"):
            record[key] = r.get(key)
        record["false_switches_per_trial"] = r.get("false_switches_per_trial")
        record.update({f"{t}_median_s": m for t, m in zip(TRANSITION_LABELS, medians, strict=True)})
        records.append(record)
    rules = "; ".join(f"{name}: {rule_text(name, r.get('params'))}" for name, r in by_rule.items())
    notes = [
        f"Cell {cell}: each decision rule re-applied to the same per-window probabilities of the "
        f"simulation ({rules}). ACC: whole-trial accuracy of the accepted decisions; missed: "
        "transitions never detected; median delays over the detected ones (negative = early)."
    ]
    return Table(f"Online results per decision rule ({cell})", columns, rows, records, notes)


def rules_tables(simulations: Sequence[Simulation]) -> Table | None:
    """:func:`rules_table` of every simulation that has ``by_rule``; with several, one table
    with a leading Cell column (None when none has)."""
    singles = [(c, role, rules_table(c, s)) for c, role, s in simulations if s.get("by_rule")]
    if not singles:
        return None
    if len(singles) == 1:
        return singles[0][2]
    first = singles[0][2]
    rows = [[_titled(c, role), *row] for c, role, t in singles for row in t.rows]
    records = [{**r, "role": role} for _, role, t in singles for r in t.records]
    cells = "; ".join(c for c, _, _ in singles)
    notes = [note for _, _, t in singles for note in t.notes]
    return Table(f"Online results per decision rule ({cells})", ["Cell", *first.columns], rows,
                 records, notes)  # fmt: skip


def _csv_delay(row: dict[str, str], name: str) -> float | None:
    value = (row.get(f"delay_{name}_s") or "").strip()
    return float(value) if value else None


def trial_delays_table(
    cell: str, chosen: Sequence[ChosenTrial], paper: Sequence[PaperTrial] = ()
) -> Table:
    """The paper's table of trials A and B: the delay of each transition in circuit order
    (Walk, Turn, Walk, Stop), the paper's row above the study's (missed: "missed")."""
    published = {t.label: t for t in paper}
    rows, records = [], []
    for c in chosen:
        theirs = published.get(c.spec.label)
        if theirs is not None:
            rows.append(
                [c.spec.label, "paper", theirs_text(theirs),
                 *[f"{theirs.delays_s[n]:+.2f}" for n in TRANSITIONS]]
            )  # fmt: skip
        ours = {n: _csv_delay(c.row, n) for n in TRANSITIONS}
        shown = [MISSING if ours[n] is None else f"{ours[n]:+.2f}" for n in TRANSITIONS]
        what = f"{c.trial_id} ({c.row.get('circuit', '?')}, {c.row.get('speed_mps', '?')} m/s)"
        rows.append([c.spec.label, f"study ({cell})", what, *shown])
        record: dict[str, Any] = {
            "label": c.spec.label,
            "cell": cell,
            "trial_id": c.trial_id,
            "exact": c.exact,
            "participant": c.row.get("participant"),
            "circuit": c.row.get("circuit"),
            "speed_mps": c.row.get("speed_mps"),
        }
        for n in TRANSITIONS:
            record[f"{n}_delay_s"] = ours[n]
            record[f"paper_{n}_delay_s"] = None if theirs is None else theirs.delays_s[n]
        records.append(record)
    columns = ["Trial", "Source", "Which", "Walk (s)", "Turn (s)", "Walk (s)", "Stop (s)"]
    notes = [
        "Delay of the decisions after the rule against the ground truth, per transition in "
        "circuit order (stop → walk, walk → turn, turn → walk, walk → stop); negative = early; "
        "—: missed (or a transition the trial's ground truth does not have). "
        + " ".join(c.note for c in chosen)
    ]
    return Table("Delays of trials A and B", columns, rows, records, notes)


def theirs_text(trial: PaperTrial) -> str:
    return f"participant {trial.participant}, turn {trial.turn}, {trial.speed_mps:g} m/s"


def write_study_tables(
    results: Sequence[CellResult],
    folder: Path,
    simulation: tuple[str, dict[str, Any]] | Sequence[Simulation] | None = None,
    extra: Mapping[str, Table] | None = None,
) -> dict[str, tuple[Path, Path, Table]]:
    """Write every table that has rows, then ``extra`` (e.g. ``trials`` and the ``paper_*``
    comparisons); returns ``stem -> (md path, csv path, table)``.

    ``simulation``: one ``(cell, summary)``, or several ``(cell, role, summary)`` (the study's
    selected cell and the paper's cell), side by side in the ``simulation`` and ``rules``
    tables."""
    tables: dict[str, Table] = {
        "validation": validation_table(results),
        "focus": focus_table(results),
        "focus_test": focus_table(results, "test"),
        "segmentation": segmentation_table(results),
        "test_wrong": test_wrong_table(results),
    }
    if simulation is not None and len(simulation) == 2 and isinstance(simulation[0], str):
        simulation = [(simulation[0], "", simulation[1])]  # type: ignore[list-item]
    sims: list[Simulation] = list(simulation or [])  # type: ignore[arg-type]
    if sims:
        tables["simulation"] = simulations_table(sims)
        rules = rules_tables(sims)
        if rules is not None:
            tables["rules"] = rules
    tables.update(extra or {})
    return {
        stem: (*write_table(table, folder, stem), table)
        for stem, table in tables.items()
        if table.records
    }


def _rule_entries(summary: dict[str, Any]) -> dict[str, dict[str, Any]]:
    """A summary's ``by_rule``; an older summary without it gives its simulated rule alone."""
    by_rule = summary.get("by_rule")
    if by_rule:
        return dict(by_rule)
    entry = {k: summary.get(k) for k in ("ia", "wia", "ip", "cip", "within_window", "missed")}
    entry.update(
        params=summary.get("rule_params"),
        acc=summary.get("acc_post"),
        within_budget=summary.get("within_budget"),
        false_switches_per_trial=summary.get("false_switches_per_trial"),
        delays=summary.get("delays") or {},
    )
    return {summary.get("rule") or "paper": entry}


SPEEDS = ("0.5", "0.7", "1")


def _beyond_rows(
    simulations: Sequence[tuple[str, dict[str, Any]]],
) -> list[tuple[str, str, bool, dict[str, Any], float | None]]:
    """(cell, rule, live, entry, frame mAP) for every cell's rules, then the kinematic ceiling's
    rules once (from the first summary that has one: synthetic data only)."""
    out = []
    for cell, summary in simulations:
        live = summary.get("rule") or "paper"
        for name, r in _rule_entries(summary).items():
            out.append((cell, name, name == live, r, r.get("frame_map", summary.get("frame_map"))))
    ceiling = next((s["ceiling"] for _, s in simulations if s.get("ceiling")), None)
    if ceiling:
        live = simulations[0][1].get("rule") or "paper"
        for name, r in (ceiling.get("by_rule") or {}).items():
            out.append(("kinematic ceiling (synthetic only)", name, name == live, r,
                        r.get("frame_map")))  # fmt: skip
    return out


def beyond_table(simulations: Sequence[tuple[str, dict[str, Any]]]) -> Table:
    """Beyond the paper: each simulated cell (the paper's best cell first, then the approach-4
    cells) per decision rule, from its summary's ``by_rule``, against JOY and the true onsets
    and per speed, then the kinematic ceiling (synthetic data) per rule."""
    budget = float(simulations[0][1].get("budget_s", 0.64)) if simulations else 0.64
    columns = ["Cell", "Rule", "ACC (%)", "IA (%)", f"Within ±{budget:g} s (%)", "Missed"]
    columns += [
        "False switches/trial",
        *[f"Median delay, {t} (s)" for t in TRANSITION_LABELS.values()],
        "Frame mAP (%)",
        f"Within ±{budget:g} s of the true onsets (%)",
        *[f"Within ±{budget:g} s at {v} m/s (%)" for v in SPEEDS],
    ]
    rows, records = [], []
    for cell, name, live, r, frame_map in _beyond_rows(simulations):
        delays = r.get("delays") or {}
        medians = [(delays.get(t) or {}).get("median_s") for t in TRANSITION_LABELS]
        missed = r.get("missed")
        onsets = r.get("onsets") or {}
        speeds = [((r.get("by_speed") or {}).get(v) or {}).get("within_window") for v in SPEEDS]
        rows.append(
            [
                cell,
                f"{name} *" if live else name,
                pct(r.get("acc")),
                pct(r.get("ia")),
                pct(r.get("within_window")),
                MISSING if missed is None else str(missed),
                _number(r.get("false_switches_per_trial")),
                *[MISSING if m is None else f"{m:+.2f}" for m in medians],
                pct(frame_map),
                pct(onsets.get("within_window")),
                *[pct(v) for v in speeds],
            ]
        )
        record: dict[str, Any] = {
            "cell": cell,
            "rule": name,
            "live": live,
            "params": json.dumps(r.get("params") or {}),
        }
        for key in ("acc", "ia", "wia", "ip", "cip", "within_window", "within_budget"):
            record[key] = r.get(key)
        record["missed"] = missed
        record["false_switches_per_trial"] = r.get("false_switches_per_trial")
        for t, m in zip(TRANSITION_LABELS, medians, strict=True):
            record[f"{t}_median_s"] = m
            record[f"{t}_within_window"] = (delays.get(t) or {}).get("within_window")
        record["frame_map"] = frame_map
        for key in ("acc", "ia", "within_window", "missed", "false_switches_per_trial"):
            record[f"onset_{key}"] = onsets.get(key)
        for v, w in zip(SPEEDS, speeds, strict=True):
            record[f"within_window_{v}"] = w
            onset_group = (((r.get("by_speed") or {}).get(v) or {}).get("onsets")) or {}
            record[f"onset_within_window_{v}"] = onset_group.get("within_window")
        records.append(record)
    notes = [
        "Each cell replayed on every test trial; each decision rule re-applied to that cell's "
        "own per-window probabilities (none: the raw argmax; paper: the paper's "
        "post-processing; filter: the probabilistic online filter). * marks the rule of the "
        "cell's config (`online.rule`), the one its simulation ran live. ACC: whole-trial "
        f"accuracy of the accepted decisions; within ±{budget:g} s: transitions detected at "
        f"most {budget:g} s early or late; missed: transitions never detected; false switches: "
        "accepted changes to a class the ground truth does not have there that detect no "
        "transition; median delays over the detected transitions (negative = early). Frame "
        "mAP: per-frame average precision of the probabilities, the same for every rule of a "
        "cell. Figures are against JOY snapped to the foot contacts unless the column says the "
        "true onsets (synthetic data only); per speed: the trials walked at that speed. The "
        "kinematic ceiling (synthetic data only, absent on real recordings) is a causal "
        "decoder trained on the generator's true kinematics of the same train split, replayed "
        "with the same rules and scoring: the gap to it is what perception loses. The rules' "
        "parameters, per-type shares and the onset figures per speed are in the CSV."
    ]
    title = "Beyond the paper: approach 4 beside the paper's best cell"
    return Table(title, columns, rows, records, notes)


def beyond_windows_table(results: Sequence[CellResult]) -> Table:
    """The approach-4 cells' window-level val/test ACC and F1 (over whole trials)."""
    rows, records = [], []
    for r in results:
        temporal = r.metrics.get("temporal") or {}
        val, test = r.metrics.get("val") or {}, r.metrics.get("test") or {}
        head = f"{temporal.get('head', MISSING)}, loss {temporal.get('loss', MISSING)}"
        rows.append(
            [
                r.cell.name,
                r.cell.model_label,
                head,
                *[pct(split.get(k)) for split in (val, test) for k in ("acc", "f1")],
                duration(r.metrics.get("train_time_s")),
            ]
        )
        record: dict[str, Any] = {**_ident(r.cell)}
        for part, figures in (("val", val), ("test", test)):
            for key in ("acc", "f1", "macro_f1", "precision", "recall"):
                record[f"{part}_{key}"] = figures.get(key)
        for key in ("head", "loss", "anticipation_s", "receptive_field", "init_from"):
            record[key] = temporal.get(key)
        record["evaluated_on"] = r.metrics.get("evaluated_on")
        record["train_time_s"] = r.metrics.get("train_time_s")
        records.append(record)
    columns = ["Cell", "Encoder", "Temporal head", "Val ACC (%)", "Val F1 (%)"]
    columns += ["Test ACC (%)", "Test F1 (%)", "Training time"]
    notes = [
        "Window-level figures of each approach-4 run's best checkpoint over every window of "
        "the whole validation and test trials (transitions included; the stop class dominates). "
        "They do not compare with the paper's offline tables (approaches 1-3 on balanced "
        "40-frame sequences); the trial simulations above are the common ground."
    ]
    title = "Approach 4: window-level results over whole trials"
    return Table(title, columns, rows, records, notes)


def write_beyond_tables(
    results: Sequence[CellResult],
    folder: Path,
    simulations: Sequence[tuple[str, dict[str, Any]]] = (),
) -> dict[str, tuple[Path, Path, Table]]:
    """Write ``beyond`` (``simulations``: the paper's best cell first, then the approach-4
    cells) and ``beyond_windows`` (``results``: the finished approach-4 cells) when they have
    rows; returns ``stem -> (md path, csv path, table)``."""
    tables = {"beyond": beyond_table(simulations), "beyond_windows": beyond_windows_table(results)}
    return {
        stem: (*write_table(table, folder, stem), table)
        for stem, table in tables.items()
        if table.records
    }
