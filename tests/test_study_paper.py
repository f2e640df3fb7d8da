"""The paper's published figures shipped with the package, the side-by-side comparison with a
study's, the representative trials A and B and the Grad-CAM spans around their transitions.

All from hand-made inputs (no training): the study machinery that produces these files from
real runs is tested in tests/test_study.py.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml
from typer.testing import CliRunner
from walkintent_cli.main import app

from walkintent.errors import ConfigError
from walkintent.focus.spans import TrialDecisions, span_labels, transition_spans
from walkintent.study.compare import (
    cell_comparisons,
    headline_table,
    online_comparisons,
    paper_tables,
    trial_comparisons,
)
from walkintent.study.grid import Cell, study_grid
from walkintent.study.paper import (
    PAPER_FILE,
    load_paper_results,
    paper_cell,
    parse_paper_results,
)
from walkintent.study.results import CellResult, logged_at_best
from walkintent.study.tables import trial_delays_table
from walkintent.study.trials import TrialSpec, choose_trials, paper_trials, parse_trial_spec

PAPER_GRID = [c.name for c in study_grid("paper")]
SELECTED = "a2-resnet50_ca-add-crop"


def _shipped_text() -> str:
    from importlib.resources import files

    return (files("walkintent.study") / PAPER_FILE).read_text(encoding="utf-8")


# --------------------------------------------------------------------------- the shipped data


def test_shipped_data_loads_and_has_every_cell_of_the_grid() -> None:
    paper = load_paper_results()
    assert list(paper.tables["validation"]) == PAPER_GRID  # the paper's table order
    assert list(paper.tables["focus_val"]) == PAPER_GRID
    assert set(paper.tables["focus_test"]) == {n for n in PAPER_GRID if n[:2] in ("a1", "a2")}
    a3 = {n for n in PAPER_GRID if n.startswith("a3-")}
    assert set(paper.tables["segmentation_val"]) == set(paper.tables["segmentation_test"]) == a3
    assert set(paper.tables["test_wrong"]) == {n for n in PAPER_GRID if n.startswith("a2-")}
    assert {n for n, f in paper.tables["validation"].items() if "loss" in f} == a3
    assert paper.online["cell"] == SELECTED
    assert [(t.label, t.participant, t.turn, t.speed_mps) for t in paper.trials.values()] == [
        ("A", 11, "left", 0.5),
        ("B", 15, "right", 1.0),
    ]
    assert [(s.label, s.participant) for s in paper_trials()] == [("A", 11), ("B", 15)]


def test_shipped_validation_rows_are_consistent_as_the_papers_are() -> None:
    """A transcription check: in every row of the paper's validation tables P >= ACC >= R and
    F1 is close to the harmonic mean of that row's P and R. Not to the rounding (0.005): the
    paper's own rows are up to 0.061 off (approach 3, ADD without crop), so its F1 was
    probably averaged over batches; a slipped digit would be further off."""
    worst = 0.0
    for cell, f in load_paper_results().tables["validation"].items():
        assert f["precision"] >= f["acc"] >= f["recall"], cell
        harmonic = 2 * f["precision"] * f["recall"] / (f["precision"] + f["recall"])
        assert harmonic == pytest.approx(f["f1"], abs=0.07), cell
        worst = max(worst, abs(harmonic - f["f1"]))
    assert worst == pytest.approx(0.061, abs=0.001)


def test_shipped_focus_test_of_approach_2_is_the_papers_second_test_table() -> None:
    """The appendix's test focus table and the approach-2 test table print the same numbers."""
    test = load_paper_results().tables["focus_test"]
    assert test[SELECTED] == {"dice": 32.30, "dice_std": 8.83, "iou": 19.60, "iou_std": 6.37}
    for cell, f in test.items():
        assert f["iou"] < f["dice"], cell  # IoU <= Dice for every image


@pytest.mark.parametrize(
    ("edit", "message"),
    [
        (lambda d: d["validation"]["a1-vgg16_bn-dif-crop"].update(acc="94.76"), "acc must be a"),
        (lambda d: d["focus_val"].pop("a2-resnet50_ca-add-crop"), "focus_val has cells missing"),
        (lambda d: d["test_wrong"]["a2-resnet50_ca-add-crop"].update(wrong=1.0), "unknown"),
        (lambda d: d["trials"]["A"].update(turn="TL"), "left or right"),
        (lambda d: d["online"].update(cell="a9-x"), "online.cell"),
    ],
)
def test_bad_paper_data_is_an_error_naming_the_field(edit: Any, message: str) -> None:
    data = yaml.safe_load(_shipped_text())
    edit(data)
    with pytest.raises(ConfigError, match=message):
        parse_paper_results(yaml.safe_dump(data))


def test_paper_cell_maps_every_preset_onto_the_papers_grid() -> None:
    quick = study_grid("quick")
    assert [paper_cell(c).name for c in quick] == PAPER_GRID
    assert paper_cell(Cell(1, "mobilenet", "dif", False)) is None
    assert paper_cell(Cell(4, "resnet18_ca", "dif", False)) is None


# --------------------------------------------------------------------------- side by side


def _result(cell: str, **val: float) -> CellResult:
    approach, model, form, crop = cell.split("-")
    c = Cell(int(approach[1]), model, form, crop == "crop")
    metrics: dict[str, Any] = {"val": dict(val), "test": {"wrong_pct": 1.5}, "train_time_s": 7200.0}
    focus = {"dice_mean": 0.30, "dice_std": 0.10, "iou_mean": 0.18, "iou_std": 0.05}
    focus_test = {"dice_mean": 0.25, "dice_std": 0.1, "iou_mean": 0.15, "iou_std": 0.05}
    return CellResult(c, Path(cell), metrics, focus, focus_test)


def _find(comparisons: list, section: str, cell: str, measure: str):  # type: ignore[no-untyped-def]
    (found,) = [c for c in comparisons if (c.section, c.cell, c.measure) == (section, cell,
                                                                              measure)]  # fmt: skip
    return found


def test_side_by_side_differences_from_a_fake_finished_study() -> None:
    paper = load_paper_results()
    new = _result(SELECTED, acc=0.99, f1=0.98, precision=0.985, recall=0.975,
                  f1_keras=0.97, precision_keras=0.992, recall_keras=0.95)  # fmt: skip
    old = _result("a1-vgg16_bn-dif-nocrop", acc=0.9, f1=0.9, precision=0.9, recall=0.9)
    comparisons = cell_comparisons(study_grid("paper"), [new, old], paper)
    acc = _find(comparisons, "validation", SELECTED, "ACC")
    assert (acc.paper, acc.comparable) == (99.61, True)
    assert acc.ours == pytest.approx(99.0) and acc.difference == pytest.approx(99.0 - 99.61)
    keras = _find(comparisons, "validation", SELECTED, "Precision (Keras)")
    assert keras.comparable and keras.difference == pytest.approx(99.2 - 99.61)
    macro = _find(comparisons, "validation", SELECTED, "Precision (macro)")
    assert not macro.comparable and "Keras" in macro.why
    assert macro.difference == pytest.approx(98.5 - 99.61)
    assert not _find(comparisons, "validation", SELECTED, "Training time").comparable
    hours = _find(comparisons, "validation", SELECTED, "Training time")
    assert hours.ours == pytest.approx(2.0) and hours.difference == pytest.approx(2.0 - 4.17)
    # a metrics.json from before the Keras keys: no value, no difference, nothing invented
    predates = _find(comparisons, "validation", "a1-vgg16_bn-dif-nocrop", "F1 (Keras)")
    assert predates.ours is None and predates.difference is None and predates.paper == 96.80
    dice = _find(comparisons, "focus_test", SELECTED, "Dice")
    assert dice.difference == pytest.approx(25.0 - 32.30) and dice.comparable
    wrong = _find(comparisons, "test_wrong", SELECTED, "Wrong predictions")
    assert wrong.difference == pytest.approx(1.5 - 0.64)
    # a cell not run: the paper's value, no study value; the loss exists for approach 3 only
    unrun = _find(comparisons, "validation", "a3-unet_classifier-add-crop", "Loss")
    assert (unrun.paper, unrun.ours) == (0.27, None)
    assert not [c for c in comparisons if c.cell == SELECTED and c.measure == "Loss"]
    tables = paper_tables(comparisons)
    assert list(tables)[:2] == ["paper_validation", "paper_focus_val"]
    row = next(r for r in tables["paper_validation"].rows if r[:2] == [SELECTED, "ACC (%)"])
    assert row[2:6] == ["99.61", "99.00", "-0.61", "yes"]
    record = next(r for r in tables["paper_test_wrong"].records if r["cell"] == SELECTED)
    assert record["difference"] == pytest.approx(0.86) and record["comparable"] is True


def test_another_network_never_compares() -> None:
    quick = _result("a2-resnet18_ca-add-crop", acc=0.99, f1_keras=0.99)
    comparisons = cell_comparisons(study_grid("quick"), [quick])
    acc = _find(comparisons, "validation", "a2-resnet18_ca-add-crop", "ACC")
    assert acc.paper_cell == SELECTED and acc.difference == pytest.approx(-0.61)
    assert not acc.comparable and "ResNet-18 + attention" in acc.why


def test_online_figures_compare_only_with_the_per_class_w() -> None:
    summary = {"ia": 0.95, "wia": 0.92, "ip": 0.97, "cip": 0.99, "acc_post": 0.94,
               "w_reading": "per_class"}  # fmt: skip
    cell = Cell(2, "resnet50_ca", "add", True)
    low, high, acc = online_comparisons(SELECTED, summary, cell_obj=cell)
    assert (low.paper, high.paper) == (91.72, 98.65)
    assert low.ours == pytest.approx(92.0) and high.ours == pytest.approx(99.0)
    assert low.difference == pytest.approx(92.0 - 91.72) and low.comparable
    assert acc.ours == pytest.approx(94.0) and acc.paper == 93.0
    older = {k: v for k, v in summary.items() if k != "w_reading"}
    assert not any(c.comparable for c in online_comparisons(SELECTED, older, cell_obj=cell))
    micro = {**summary, "w_reading": "micro"}
    assert "always 3" in online_comparisons(SELECTED, micro, cell_obj=cell)[0].why
    other = online_comparisons("x", summary, cell_obj=Cell(1, "resnet50", "add", True))
    assert not other[0].comparable and "the paper's a2-resnet50_ca-add-crop" in other[0].why


# --------------------------------------------------------------------------- trials A and B


def _row(trial: str, participant: int, way: str, speed: float, **delays: str) -> dict[str, str]:
    row = {"trial_id": trial, "participant": str(participant), "circuit": f"{way}-wide",
           "speed_mps": f"{speed:g}"}  # fmt: skip
    row.update({f"delay_{k}_s": v for k, v in delays.items()})
    return row


def test_trials_are_found_as_the_paper_chose_them_or_the_nearest_with_a_note() -> None:
    rows = [
        _row("P15_T02", 15, "right", 1.0),
        _row("P11_T09", 11, "left", 0.5),
        _row("P11_T03", 11, "left", 0.5),
        _row("P08_T01", 8, "right", 1.0),
    ]
    a, b = choose_trials(rows, paper_trials())
    assert (a.trial_id, a.exact, b.trial_id, b.exact) == ("P11_T03", True, "P15_T02", True)
    assert "2 trials match, the first by id is shown (also: P11_T09)" in a.note
    # another dataset: the nearest (same turn, then the closest speed), never the same twice
    other = [_row("P03_T01", 3, "left", 1.0), _row("P03_T02", 3, "left", 0.5),
             _row("P03_T04", 3, "right", 0.7)]  # fmt: skip
    a, b = choose_trials(other, paper_trials())
    assert (a.trial_id, a.exact, b.trial_id, b.exact) == ("P03_T02", False, "P03_T04", False)
    assert "have no participant 11, turn left at 0.5 m/s" in a.note and "P03_T02" in a.note
    assert choose_trials([], paper_trials()) == []
    one = choose_trials([other[0]], paper_trials())
    assert [c.trial_id for c in one] == ["P03_T01", "P03_T01"]  # one trial: shown for both


def test_trial_spec_text() -> None:
    assert parse_trial_spec("A=11,left,0.5") == TrialSpec("A", 11, "left", 0.5)
    assert parse_trial_spec(" C = 3 , right , 1 ") == TrialSpec("C", 3, "right", 1.0)
    bad_specs = (("A=11,left", "expected"), ("A=x,left,0.5", "integer"),
                 ("A=11,TL,0.5", "left or right"), ("11,left,0.5", "expected"))  # fmt: skip
    for bad, message in bad_specs:
        with pytest.raises(ConfigError, match=message):
            parse_trial_spec(bad)


def test_bad_trial_option_is_a_one_line_error(tmp_path: Path) -> None:
    result = CliRunner().invoke(
        app, ["study", "--preset", "quick", "--out", str(tmp_path), "--trial", "A=11,TL,0.5"]
    )
    assert result.exit_code == 2
    lines = result.output.strip().splitlines()
    assert len(lines) == 1 and "--trial" in lines[0] and "left or right" in lines[0]
    assert not any(tmp_path.iterdir())


def test_delays_table_in_the_papers_layout_and_beside_the_papers() -> None:
    rows = [_row("P11_T03", 11, "left", 0.5, walk="1.5", turn="0.8", walk_after_turn="",
                 stop="-0.5"),
            _row("P08_T01", 8, "right", 1.0, walk="0.2", turn="-0.1", walk_after_turn="0.3",
                 stop="0.25")]  # fmt: skip
    chosen = choose_trials(rows, paper_trials())
    table = trial_delays_table(SELECTED, chosen, list(load_paper_results().trials.values()))
    assert table.columns[3:] == ["Walk (s)", "Turn (s)", "Walk (s)", "Stop (s)"]
    assert table.rows[0] == ["A", "paper", "participant 11, turn left, 0.5 m/s", "+1.80", "+0.80",
                             "+0.00", "-0.67"]  # fmt: skip
    assert table.rows[1][:2] == ["A", f"study ({SELECTED})"]
    assert table.rows[1][3:] == ["+1.50", "+0.80", "—", "-0.50"]
    assert table.records[0]["walk_after_turn_delay_s"] is None
    assert table.records[0]["exact"] is True and table.records[1]["exact"] is False
    assert "have no participant 15" in table.notes[0]
    comparisons = trial_comparisons(SELECTED, chosen, cell_obj=Cell(2, "resnet50_ca", "add", True))
    walk = comparisons[0]
    assert walk.paper == 1.80 and walk.difference == pytest.approx(-0.3) and walk.comparable
    assert comparisons[2].ours is None and comparisons[2].difference is None
    assert not any(c.comparable for c in comparisons[4:])  # trial B is not the paper's
    headline = headline_table(comparisons)
    assert len(headline.rows) == 8 and headline.records[0]["section"] == "trials"
    assert headline.rows[0][1] == "Trials: Trial A (P11_T03) delay, stop → walk (s)"


# --------------------------------------------------------------------------- Grad-CAM spans


def _decisions(target: list[int], post: list[int], raw: list[int] | None = None) -> TrialDecisions:
    n = len(target)
    return TrialDecisions("T", np.arange(n) / 10.0, np.array(target), np.array(raw or post),
                          np.array(post))  # fmt: skip


def test_spans_late_early_and_missed_with_two_preceding_decisions() -> None:
    # stop x6, walk x8, turn-left x8, walk x8, stop x6 (ground truth)
    target = [0] * 6 + [1] * 8 + [3] * 8 + [1] * 8 + [0] * 6
    post = list(target)
    post[6:9] = [0, 0, 0]  # walk detected 3 decisions late (index 9)
    post[21] = 1  # walk after the turn detected 1 early (index 21)
    post[22:30] = [1] * 8
    post[28:30] = [0, 0]  # stop detected 2 early (index 28)
    raw = list(post)
    raw[7] = 1  # a raw walk the rule did not accept
    spans = transition_spans(_decisions(target, post, raw))
    assert [s.name for s in spans] == ["walk", "turn", "walk_after_turn", "stop"]
    walk, turn, after, stop = spans
    assert (walk.ground_truth, walk.detection, walk.delay_decisions) == (6, 9, 3)
    assert walk.indices == (4, 5, 6, 7, 8, 9)  # two before the first ground-truth frame
    assert (turn.ground_truth, turn.detection, turn.indices) == (14, 14, (12, 13, 14))
    assert (after.ground_truth, after.detection) == (22, 21)
    assert after.indices == (19, 20, 21, 22)  # early: from the first correct prediction
    assert (stop.ground_truth, stop.detection, stop.indices) == (30, 28, (26, 27, 28, 29, 30))
    decisions = _decisions(target, post, raw)
    assert span_labels(walk, decisions) == ["", "", "gt", "noise", "", "first"]


def test_long_spans_are_thinned_keeping_both_ends_and_missed_ones_are_shown() -> None:
    target = [0] * 5 + [1] * 30 + [2] * 5 + [1] * 5 + [0] * 5
    post = [0] * 30 + [1] * 5 + [2] * 5 + [1] * 10  # the walk 25 decisions late, no stop
    walk, turn, after, stop = transition_spans(_decisions(target, post), max_frames=6)
    assert walk.indices[:2] == (3, 4) and walk.indices[2] == 5 and walk.indices[-1] == 30
    assert len(walk.indices) == 2 + 6 and walk.detection == 30
    assert (turn.detection, after.detection) == (35, 40)
    assert stop.detection is None and stop.indices == (43, 44, 45, 46, 47, 48, 49)
    with pytest.raises(ValueError, match="max_frames"):
        transition_spans(_decisions(target, post), max_frames=1)


def test_logged_at_best_takes_the_first_best_epoch(tmp_path: Path) -> None:
    log = tmp_path / "metrics.csv"
    log.write_text("epoch,step,val/f1,val/loss,train/loss\n0,1,0.5,0.9,\n0,1,,,1.2\n"
                   "1,3,0.8,0.4,\n2,5,0.8,0.3,\n3,7,0.7,0.2,\n")  # fmt: skip
    assert logged_at_best(log, "val/loss", "val/f1", "max") == 0.4
    assert logged_at_best(log, "val/loss", "val/loss", "min") == 0.2
    assert logged_at_best(tmp_path / "none.csv", "val/loss", "val/f1", "max") is None
    assert math.isclose(logged_at_best(log, "val/f1", "val/loss", "min") or 0.0, 0.7)


def test_trial_figures_say_why_a_sequence_is_missing_instead_of_failing(tmp_path: Path) -> None:
    import csv

    from walkintent.study.figures import trial_figures

    sim = tmp_path / "simulation"
    sim.mkdir()
    (sim / "summary.json").write_text("{}")
    rows = [_row("P11_T03", 11, "left", 0.5, walk="1.0"), _row("P15_T01", 15, "right", 1.0)]
    with (sim / "trials.csv").open("w", newline="") as handle:
        writer = csv.DictWriter(handle, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)
    best = _result(SELECTED)
    assert trial_figures(tmp_path, None, sim, paper_trials()).chosen == []  # nothing selected
    found = trial_figures(tmp_path, best, sim, paper_trials(), say=lambda line: None)
    assert [c.trial_id for c in found.chosen] == ["P11_T03", "P15_T01"] and found.cams == {}
    assert "decisions.csv has no decision of P11_T03" in found.notes[2]
    assert not (tmp_path / "figures").exists()
