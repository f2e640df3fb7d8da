"""``walkintent study`` and ``walkintent cv`` on the tiny synthetic dataset: the grid, the
selection rule, tables and report, skipping and resuming, cross-validation figures, errors.

The study's simulation step is replaced by a stand-in that writes the files ``run_replay``
writes: replaying every test trial window by window costs minutes even on the tiny dataset, and
``run_replay`` itself is tested in tests/test_simulate_trials.py.
"""

from __future__ import annotations

import csv
import json
from collections.abc import Iterator
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import lightning as L
import numpy as np
import pytest
from typer.testing import CliRunner
from walkintent_cli.main import app

from walkintent.errors import ConfigError
from walkintent.run.options import FitOptions
from walkintent.study import Candidate, run_cv, run_study, select_best, select_cells, study_grid
from walkintent.study.grid import Cell, beyond_cells, cell_config, encoder_cell, override_scope
from walkintent.study.results import CellResult, best_cell
from walkintent.study.runner import make_report
from walkintent.study.tables import (
    beyond_table,
    focus_table,
    rules_table,
    segmentation_table,
    simulation_table,
    simulations_table,
    write_beyond_tables,
    write_study_tables,
)

# tests/test_training.py's TINY, at one epoch of two batches and two validation batches.
TINY = [
    "seed=3",
    "split.val=[2]",
    "split.test=[3]",
    "data.image_size=32",
    "data.batch_size=16",
    "data.num_workers=0",
    "trainer.max_epochs=1",
    "trainer.limit_train_batches=2",
    "trainer.limit_val_batches=2",
    "trainer.accelerator=cpu",
    "trainer.devices=1",
    "trainer.log_every_n_steps=1",
    "callbacks.precise_bn_batches=0",
    "export.formats=[torchscript]",
    "segmentation.max_epochs=1",  # approach 3 only: shows the override scope
]
CELLS = ("a1-resnet18-dif-nocrop", "a2-resnet18_ca-dif-nocrop")  # the two cheapest cells


# --------------------------------------------------------------------------- grid and rule


def test_grid_has_the_papers_16_cells() -> None:
    paper = [c.name for c in study_grid("paper")]
    forms = ("dif-nocrop", "dif-crop", "add-nocrop", "add-crop")
    models = ("a1-vgg16_bn", "a1-resnet50", "a2-resnet50_ca", "a3-unet_classifier")
    assert paper == [f"{m}-{f}" for m in models for f in forms]
    quick = [c.name for c in study_grid("quick")]
    assert len(quick) == len(set(quick)) == 16
    assert {n.rsplit("-", 2)[0] for n in quick} == {
        "a1-vgg16_bn",
        "a1-resnet18",
        "a2-resnet18_ca",
        "a3-unet_classifier",
    }


def test_only_selects_by_glob_and_refuses_a_pattern_that_matches_nothing() -> None:
    grid = study_grid("quick")
    assert [c.name for c in select_cells(grid, ["a2-*"])][0] == "a2-resnet18_ca-dif-nocrop"
    assert len(select_cells(grid, ["a2-*", "a3-*-add-crop"])) == 5
    assert len(select_cells(grid, ["a1-*-dif-*,a3-*"])) == 8
    with pytest.raises(ConfigError, match="matches no cell"):
        select_cells(grid, ["a2-*", "a4-*"])


def test_bad_only_pattern_is_a_one_line_error(tmp_path: Path) -> None:
    result = CliRunner().invoke(
        app, ["study", "--preset", "quick", "--out", str(tmp_path), "--only", "nothing-*"]
    )
    assert result.exit_code == 2
    lines = result.output.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error:") and "nothing-*" in lines[0]
    assert not any(tmp_path.iterdir())  # refused before anything was written


def test_overrides_reach_the_approaches_whose_config_has_the_key() -> None:
    scope = override_scope("quick", ["trainer.max_epochs=1", "segmentation.max_epochs=1"])
    assert scope == {"trainer.max_epochs=1": (1, 2, 3), "segmentation.max_epochs=1": (3,)}
    a1 = cell_config(Cell(1, "vgg16_bn", "add", True), "quick", ["segmentation.max_epochs=1"])
    assert "segmentation" not in a1
    assert a1["model"]["name"] == "vgg16_bn" and a1["data"]["input_form"] == "add"
    assert a1["data"]["crop"] is True
    assert a1["name"] == "a1-vgg16_bn-add-crop"
    a3 = cell_config(
        Cell(3, "unet_classifier", "dif", False), "quick", ["segmentation.max_epochs=1"]
    )
    assert a3["segmentation"]["max_epochs"] == 1
    with pytest.raises(ConfigError, match="no approach accepts"):
        override_scope("quick", ["trainer.max_epoch=1"])


def test_best_cell_rule() -> None:
    a, b, c = (
        Candidate("a", 0.90, 0.20),
        Candidate("b", 0.95, 0.10),
        Candidate("c", 0.95 - 5e-5, 0.30),
    )
    assert select_best([a, b]).name == "b"  # higher validation F1
    assert select_best([a, b, c]).name == "c"  # F1 tied within 0.01 %: the better focus wins
    assert select_best([a, Candidate("d", 0.95 - 2e-4, 0.9), b]).name == "b"  # not a tie
    assert select_best([b, Candidate("e", 0.95, 0.10)]).name == "b"  # full tie: grid order
    assert select_best([Candidate("f", 0.95, None), b]).name == "b"  # no focus loses a tie
    assert select_best([]) is None


def _result(cell: Cell, seg: bool = False) -> CellResult:
    metrics: dict[str, Any] = {"val": {"f1": 0.5}, "test": {"wrong_pct": 50.0}}
    if seg:
        figures = {"iou": 0.9, "iou_std": 0.02, "dice": 0.95, "dice_std": 0.01}
        metrics["segmentation"] = {"val": figures, "test": figures, "train_time_s": 4000.0}
    focus = {"dice_mean": 0.3291, "dice_std": 0.0913, "iou_mean": 0.2, "iou_std": 0.06}
    return CellResult(cell, Path(cell.name), metrics, focus)


def test_tables_keep_the_papers_layout() -> None:
    a2 = _result(Cell(2, "resnet50_ca", "add", True))
    a3 = [
        _result(Cell(3, "unet_classifier", f, c), seg=True)
        for f, c in (("dif", False), ("add", True))
    ]
    seg = segmentation_table([a2, *a3])
    assert [row[:2] for row in seg.rows] == [["DIF", "False"], ["ADD", "True"]]
    assert seg.rows[0][2:4] == ["—", "—"]  # pixel accuracy and loss: not in this metrics.json
    assert seg.rows[0][4:6] == ["90.00 (± 2.00)", "95.00 (± 1.00)"]
    assert seg.rows[0][-1] == "1.11 h"
    focus = focus_table([a2, *a3])  # input forms x models, "—" where a cell was not run
    assert focus.columns[2] == "ResNet-50 + attention (approach 2) Dice (± std)"
    assert [row[:2] for row in focus.rows] == [["DIF", "False"], ["ADD", "True"]]
    assert focus.rows[0][2] == "—" and focus.rows[1][2] == "32.91 (± 9.13)"
    assert len(focus.records) == 3


def _summary(rule: str, params: dict[str, Any], **extra: Any) -> dict[str, Any]:
    """A simulation summary as run_replay writes it, with made-up figures."""
    delay = {"median_s": 0.2, "mean_s": 0.25, "detected": 2, "missed": 0, "within_budget": 1.0,
             "within_window": 0.5}  # fmt: skip
    return {
        "participants": [3],
        "trials": 2,
        "budget_s": 0.64,
        "rule": rule,
        "rule_params": params,
        "min_duration_s": params.get("min_duration_s") if rule == "paper" else None,
        **{k: 0.9 for k in ("ia", "wia", "ip", "cip", "acc_raw", "acc_post")},
        "delays": {t: delay for t in ("walk", "turn", "walk_after_turn", "stop")},
        "within_budget": 1.0,
        **extra,
    }


def _by_rule() -> dict[str, Any]:
    def entry(acc: float, missed: int, switches: float, turn: float | None) -> dict[str, Any]:
        delays = {t: {"median_s": 0.1, "detected": 2, "missed": 0} for t in ("walk", "stop")}
        delays["turn"] = {"median_s": turn, "detected": 0 if turn is None else 2, "missed": 0}
        figures = {"within_window": 0.75, "within_budget": 0.875, "missed": missed}
        return {"acc": acc, "ia": acc, **figures, "false_switches_per_trial": switches,
                "delays": delays}  # fmt: skip

    return {
        "none": {"params": {}, **entry(0.93, 0, 3.5, -0.4)},
        "paper": {
            "params": {"min_duration_s": 2.0, "forbidden": [[2, 3], [3, 2]]},
            **entry(0.86, 3, 0.5, None),
        },  # fmt: skip
        "filter": {
            "params": {"dwell_s": 2.0, "emission_floor": 0.1, "class_prior": None},
            **entry(0.95, 1, 0.25, 0.3),
        },  # fmt: skip
    }


def test_simulation_table_names_the_rule_and_its_parameters() -> None:
    filt = simulation_table("c", _summary("filter", {"dwell_s": 1.5, "class_prior": [0.4, 0.6]}))
    note = filt.notes[0]
    assert "probabilistic filter (dwell_s 1.5, class_prior [0.4, 0.6])" in note
    assert "None" not in note and "minimum action duration" not in note
    assert filt.records[0]["rule"] == "filter" and filt.records[0]["min_duration_s"] is None
    assert json.loads(filt.records[0]["rule_params"])["dwell_s"] == 1.5
    paper = simulation_table("c", _summary("paper", {"min_duration_s": 1.0, "forbidden": [[2, 3]]}))
    assert (
        "paper's post-processing (minimum action duration 1 s, TR↔TL forbidden)" in (paper.notes[0])
    )
    raw = simulation_table("c", _summary("none", {}))
    assert "raw argmax" in raw.notes[0] and "None" not in raw.notes[0]
    # a summary from before the rule was recorded: the paper's rule and its min_duration_s
    old = _summary("paper", {"min_duration_s": 2.0})
    del old["rule"], old["rule_params"]
    assert "minimum action duration 2 s" in simulation_table("c", old).notes[0]
    # the new figures, when the summary has them
    new = _summary("paper", {"min_duration_s": 2.0}, within_window=0.5,
                   false_switches_per_trial=0.25, frame_map=0.8125)  # fmt: skip
    rows = dict(simulation_table("c", new).rows)
    assert rows["Within ±0.64 s, all transitions (%)"] == "50.00"
    assert rows["False switches per trial"] == "0.25" and rows["Per-frame mAP (%)"] == "81.25"
    assert "Per-frame mAP (%)" not in dict(paper.rows)


def test_rules_table_side_by_side_and_written_only_with_by_rule(tmp_path: Path) -> None:
    summary = _summary("paper", {"min_duration_s": 2.0}, by_rule=_by_rule())
    table = rules_table("c", summary)
    assert table.title == "Online results per decision rule (c)"
    assert table.columns[:6] == ["Rule", "ACC (%)", "IA (%)", "Within ±0.64 s (%)", "Missed",
                                 "False switches/trial"]  # fmt: skip
    assert [row[0] for row in table.rows] == ["none", "paper", "filter"]
    assert table.rows[1][1:6] == ["86.00", "86.00", "75.00", "3", "0.50"]
    turn = table.columns.index("Median delay, walk → turn (s)")
    assert [row[turn] for row in table.rows] == ["-0.40", "—", "+0.30"]
    assert [r["turn_median_s"] for r in table.records] == [-0.4, None, 0.3]
    assert "filter: the probabilistic filter (dwell_s 2, emission_floor 0.1" in table.notes[0]
    results = [_result(Cell(1, "resnet18", "dif", False))]
    written = write_study_tables(results, tmp_path / "a", ("c", summary))
    assert "rules" in written and (tmp_path / "a" / "rules.csv").is_file()
    with (tmp_path / "a" / "rules.csv").open() as handle:
        assert [r["rule"] for r in csv.DictReader(handle)] == ["none", "paper", "filter"]
    older = _summary("paper", {"min_duration_s": 2.0})  # no by_rule: no rules table
    assert "rules" not in write_study_tables(results, tmp_path / "b", ("c", older))


# --------------------------------------------------------------------------- the study


class _CrashAfterTraining(L.Callback):
    """Interrupts one run after its last epoch, before fit writes metrics.json."""

    def __init__(self, run_name: str) -> None:
        self.run_name = run_name

    def on_train_end(self, trainer: L.Trainer, pl_module: L.LightningModule) -> None:
        if Path(trainer.default_root_dir).name == self.run_name:
            raise RuntimeError("simulated interruption")


#: Two trials of the tiny data's test participant: turning left at 0.5 m/s (the nearest to the
#: paper's trial A) and turning right at 1 m/s (the nearest to trial B).
FAKE_TRIALS = ("P03_T02", "P03_T04")


def _fake_decisions(source: Path, out: Path) -> None:
    """``trials.csv`` and ``decisions.csv`` of :data:`FAKE_TRIALS` as a simulation would write
    them: the real windows' ground truth and times, decisions three windows late with one raw
    flicker, and the delays these give."""
    from walkintent.data.schema import TRANSITIONS
    from walkintent.focus.sequences import trial_stream
    from walkintent.replay.delays import ground_truth_transitions, transition_delays

    trial_rows, decision_rows = [], []
    for trial_id in FAKE_TRIALS:
        stream = trial_stream(source, trial_id)
        target, times = np.asarray(stream.labels), np.asarray(stream.times_s)
        post = np.concatenate([target[:3], target[:-3]])
        raw = post.copy()
        raw[len(raw) // 2] = (raw[len(raw) // 2] + 1) % 4
        delays = transition_delays(post, times, ground_truth_transitions(target, times))
        m = stream.meta
        row = {
            "trial_id": trial_id,
            "participant": m.participant,
            "circuit": f"{m.circuit.turn}-{m.circuit.radius}",
            "speed_mps": m.speed_mps,
        }
        row.update({f"delay_{n}_s": "" if delays.get(n) is None else delays[n]
                    for n in TRANSITIONS})  # fmt: skip
        trial_rows.append(row)
        decision_rows += [
            {"trial_id": trial_id, "time_s": t, "target": g, "raw": r, "post": p}
            for t, g, r, p in zip(times, target, raw, post, strict=True)
        ]
    for name, rows in (("trials.csv", trial_rows), ("decisions.csv", decision_rows)):
        with (out / name).open("w", newline="") as handle:
            writer = csv.DictWriter(handle, fieldnames=list(rows[0]))
            writer.writeheader()
            writer.writerows(rows)


def _fake_simulation(source: Path, *, out: Path, **_: Any) -> dict[str, Any]:
    """Writes what run_replay writes (summary.json last), with made-up figures."""
    out = Path(out)
    (out / "trials").mkdir(parents=True, exist_ok=True)
    rows = ["trial_id,speed_mps", "P03_T01,0.5", "P03_T02,1.0"]
    (out / "trials.csv").write_text("\n".join(rows) + "\n")
    for name in ("delays.png", "trials/P03_T01.png", "trials/P03_T02.png"):
        (out / name).write_bytes(b"png")
    delay = {"median_s": 0.2, "mean_s": 0.25, "detected": 2, "missed": 0, "within_budget": 1.0}
    summary = {
        "source": str(source),
        "participants": [3],
        "trials": 2,
        "budget_s": 0.64,
        "min_duration_s": 2.0,
        **{k: 0.9 for k in ("ia", "wia", "ip", "cip", "acc_raw", "acc_post")},
        "raw": {k: 0.8 for k in ("ia", "wia", "ip", "cip")},
        "delays": {t: delay for t in ("walk", "turn", "walk_after_turn", "stop")},
        "within_budget": 1.0,
    }
    (out / "summary.json").write_text(json.dumps(summary))
    return summary


def _fake_simulation_with_decisions(source: Path, *, out: Path, **kwargs: Any) -> dict[str, Any]:
    """``_fake_simulation`` with the real trials' decisions (:func:`_fake_decisions`)."""
    summary = _fake_simulation(source, out=out, **kwargs)
    _fake_decisions(Path(source), Path(out))
    for trial_id in FAKE_TRIALS:
        (Path(out) / "trials" / f"{trial_id}.png").write_bytes(b"png")
    summary.update(w_reading="per_class")
    (Path(out) / "summary.json").write_text(json.dumps(summary))  # last, as run_replay
    return summary


def _study(out: Path, data: Path, lines: list[str], **kwargs: Any):  # type: ignore[no-untyped-def]
    return run_study(
        data_dir=data,
        preset="quick",
        out=out,
        overrides=TINY,
        only=list(CELLS),
        focus_max_images=32,
        progress=False,
        echo=lines.append,
        **kwargs,
    )


def _mtimes(run_dir: Path) -> dict[str, float]:
    return {p.name: p.stat().st_mtime_ns for p in (run_dir / "checkpoints").glob("*.ckpt")}


@pytest.fixture(scope="module")
def study(tiny_synthetic: Path, tmp_path_factory: pytest.TempPathFactory) -> Iterator[dict]:
    """A study of the two cheap cells whose second cell was interrupted, then rerun."""
    out = tmp_path_factory.mktemp("study")
    first: list[str] = []
    second: list[str] = []
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr("walkintent.study.runner.run_replay", _fake_simulation_with_decisions)
        with pytest.raises(RuntimeError, match="simulated interruption"):
            _study(out, tiny_synthetic, first, callbacks=[_CrashAfterTraining(CELLS[1])])
        interrupted = out / "runs" / CELLS[1]
        was_interrupted = (interrupted / "config.yaml").is_file() and not (
            interrupted / "metrics.json"
        ).exists()
        before = _mtimes(out / "runs" / CELLS[0])
        result = _study(out, tiny_synthetic, second)
    yield {
        "out": out,
        "data": tiny_synthetic,
        "first": first,
        "second": second,
        "was_interrupted": was_interrupted,
        "mtimes_before_rerun": before,
        "result": result,
    }


@pytest.mark.slow
def test_interrupted_cell_is_completed_on_rerun(study: dict) -> None:
    out = study["out"]
    assert study["was_interrupted"]
    assert study["first"][-1] == f"[2/2] {CELLS[1]}: started"
    assert study["second"][0].startswith("--set segmentation.max_epochs=1: approach 3 only")
    assert any(line.startswith(f"[1/2] {CELLS[0]}: skipped") for line in study["second"])
    # the crash was an exception: the run is recorded as failed and resumed from its checkpoint
    assert f"[2/2] {CELLS[1]}: resuming a run that failed" in study["second"]
    assert any(line.startswith(f"[2/2] {CELLS[1]}: finished: val F1") for line in study["second"])
    assert _mtimes(out / "runs" / CELLS[0]) == study["mtimes_before_rerun"]
    for cell in CELLS:
        run = out / "runs" / cell
        for name in ("metrics.json", "focus.json", "focus.png", "curves.png", "confusion.png"):
            assert (run / name).is_file(), (cell, name)
    # the resumed cell's training log still holds its epoch (curves.png needs it)
    with (out / "runs" / CELLS[1] / "logs" / "metrics.csv").open() as handle:
        assert any(row.get("train/loss") for row in csv.DictReader(handle))


@pytest.mark.slow
def test_study_writes_the_papers_tables_and_a_report(study: dict) -> None:
    out, result = study["out"], study["result"]
    assert [r.cell.name for r in result.results] == list(CELLS)
    assert result.best is not None and result.best.cell.name in CELLS
    tables = out / "tables"
    for stem in ("validation", "focus", "test_wrong", "simulation"):
        assert (tables / f"{stem}.md").is_file() and (tables / f"{stem}.csv").is_file(), stem
    assert not (tables / "segmentation.md").exists()  # no approach-3 cell was run
    with (tables / "validation.csv").open() as handle:
        rows = list(csv.DictReader(handle))
    assert [r["cell"] for r in rows] == list(CELLS)
    for row, r in zip(rows, result.results, strict=True):
        assert float(row["val_f1"]) == r.metrics["val"]["f1"]
        assert float(row["train_time_s"]) > 0
    validation_md = (tables / "validation.md").read_text()
    assert "ResNet-18 (approach 1) | DIF | False |" in validation_md
    assert "ResNet-18 + attention (approach 2) | DIF | False |" in validation_md
    focus_md = (tables / "focus.md").read_text().splitlines()
    assert sum(line.startswith("| DIF | False |") for line in focus_md) == 1
    with (tables / "simulation.csv").open() as handle:
        (sim,) = list(csv.DictReader(handle))
    assert sim["cell"] == result.best.cell.name and float(sim["turn_median_s"]) == 0.2
    record = json.loads((out / "study.json").read_text())
    assert record["best"] == result.best.cell.name and record["split"]["test"] == [3]
    report = (out / "report.md").read_text()
    assert "quick" in report and result.best.cell.name in report
    links = [part.split(")")[0] for part in report.split("](")[1:]]
    assert "replay/delays.png" in links and "replay/trials/P03_T02.png" in links
    assert f"runs/{CELLS[1]}/focus.png" in links and "tables/validation.csv" in links
    assert f"runs/{CELLS[1]}/focus-test/focus.png" in links
    for link in links:
        assert (out / link).is_file(), link
    # the test split's focus, beside the validation's
    for cell in CELLS:
        test_focus = json.loads((out / "runs" / cell / "focus-test" / "focus.json").read_text())
        assert test_focus["split"] == "test" and 0.0 <= test_focus["dice_mean"] <= 1.0
    with (tables / "focus_test.csv").open() as handle:
        assert [r["split"] for r in csv.DictReader(handle)] == ["test", "test"]
    # trials A and B: not in the tiny data, so the nearest, said so; their delays and Grad-CAMs
    assert "the simulated trials have no participant 11, turn left at 0.5 m/s" in report
    assert "figures/gradcam-trial-A.png" in links and "figures/gradcam-trial-B.png" in links
    assert "replay/trials/P03_T04.png" in links
    with (tables / "trials.csv").open() as handle:
        trials = list(csv.DictReader(handle))
    assert [(r["label"], r["trial_id"], r["exact"]) for r in trials] == [
        ("A", "P03_T02", "false"), ("B", "P03_T04", "false")]  # fmt: skip
    with (out / "replay" / "trials.csv").open() as handle:
        simulated = {r["trial_id"]: r for r in csv.DictReader(handle)}
    for r in trials:
        for name in ("walk", "turn", "walk_after_turn", "stop"):
            assert r[f"{name}_delay_s"] == simulated[r["trial_id"]][f"delay_{name}_s"]
    # the paper's figures beside the study's: every cell of the grid, this study's where run
    with (tables / "paper_validation.csv").open() as handle:
        compared = list(csv.DictReader(handle))
    assert {r["paper_cell"] for r in compared} == {c.name for c in study_grid("paper")}
    acc = next(r for r in compared if r["cell"] == CELLS[0] and r["measure"] == "ACC")
    ours = 100 * result.results[0].metrics["val"]["acc"]
    assert float(acc["ours"]) == pytest.approx(ours)
    assert float(acc["difference"]) == pytest.approx(ours - float(acc["paper"]))
    assert acc["comparable"] == "false" and "ResNet-18" in acc["why"]  # quick: another network
    assert "## The paper beside the study" in report and "quick** preset" in report
    assert (tables / "paper_headline.md").is_file() and (tables / "paper_online.csv").is_file()


@pytest.mark.slow
def test_rerunning_a_finished_study_trains_nothing(
    study: dict, monkeypatch: pytest.MonkeyPatch
) -> None:
    def refuse(*args: Any, **kwargs: Any) -> None:
        raise AssertionError("nothing should be trained, evaluated or simulated again")

    for target in ("study.runs.fit", "study.runner.evaluate_focus", "study.runner.run_replay",
                   "focus.sequences.trial_cam_figure"):  # fmt: skip
        monkeypatch.setattr(f"walkintent.{target}", refuse)
    before = {cell: _mtimes(study["out"] / "runs" / cell) for cell in CELLS}
    cams = study["out"] / "figures" / "gradcam-trial-A.png"
    cams_before = cams.stat().st_mtime_ns
    lines: list[str] = []
    result = _study(study["out"], study["data"], lines)
    cell_lines = [line for line in lines if line.startswith("[")]
    assert len(cell_lines) == 2 and all(": skipped (finished: " in line for line in cell_lines)
    assert lines[-1] == f"simulation of {result.best.cell.name}: skipped (done)"
    assert {cell: _mtimes(study["out"] / "runs" / cell) for cell in CELLS} == before
    assert cams.stat().st_mtime_ns == cams_before and set(result.trials.cams) == {"A", "B"}
    # the report stage's files are made again from the finished cells, without training
    for stem in ("trials", "paper_validation", "focus_test"):
        (study["out"] / "tables" / f"{stem}.md").unlink()
    _study(study["out"], study["data"], [])
    for stem in ("trials", "paper_validation", "focus_test"):
        assert (study["out"] / "tables" / f"{stem}.md").is_file(), stem


@pytest.mark.slow
def test_the_report_stage_alone_trains_nothing(
    study: dict, monkeypatch: pytest.MonkeyPatch
) -> None:
    """make_report on a finished study folder: the selection, the reused simulation, the tables
    and report.md, from the cells' folders alone (train_cells is never called)."""

    def refuse(*args: Any, **kwargs: Any) -> None:
        raise AssertionError("the report stage trains, evaluates and simulates nothing here")

    for target in ("study.runs.fit", "study.runner.evaluate_focus", "study.runner.run_replay",
                   "study.runner.train_cells", "focus.sequences.trial_cam_figure"):  # fmt: skip
        monkeypatch.setattr(f"walkintent.{target}", refuse)
    out = study["out"]
    info = json.loads((out / "study.json").read_text())
    (out / "report.md").unlink()
    lines: list[str] = []
    result = make_report(out, "quick", info, data_dir=study["data"], echo=lines.append)
    assert lines == [f"simulation of {result.best.cell.name}: skipped (done)"]
    assert result.report == out / "report.md" and result.report.is_file()
    assert [r.cell.name for r in result.results] == list(CELLS)
    assert json.loads((out / "study.json").read_text())["best"] == result.best.cell.name


@pytest.mark.slow
def test_a_study_folder_of_an_older_version_is_still_read(
    study: dict, monkeypatch: pytest.MonkeyPatch
) -> None:
    """A study folder whose replay is the older simulation/: the report stage finds it, reuses
    it (nothing simulated again) and links to it; no replay/ folder appears."""

    def refuse(*args: Any, **kwargs: Any) -> None:
        raise AssertionError("the old folder's simulation should be reused")

    monkeypatch.setattr("walkintent.study.runner.run_replay", refuse)
    monkeypatch.setattr("walkintent.study.figures.trial_cam_figure", refuse)  # its user's name
    out = study["out"]
    info = json.loads((out / "study.json").read_text())
    (out / "replay").rename(out / "simulation")
    try:
        lines: list[str] = []
        result = make_report(out, "quick", info, data_dir=study["data"], echo=lines.append)
        assert lines == [f"simulation of {result.best.cell.name}: skipped (done)"]
        links = result.report.read_text()
        assert "simulation/delays.png" in links and "replay/" not in links
        assert not (out / "replay").exists() and set(result.trials.cams) == {"A", "B"}
    finally:
        (out / "simulation").rename(out / "replay")


@pytest.mark.slow
def test_a_changed_config_is_refused(study: dict) -> None:
    with pytest.raises(ConfigError, match="another config.*trainer.max_epochs"):
        run_study(
            data_dir=study["data"],
            preset="quick",
            out=study["out"],
            overrides=[*TINY, "trainer.max_epochs=2"],
            only=[CELLS[0]],
            progress=False,
            echo=lambda line: None,
        )


# --------------------------------------------------------------------------- cross-validation


@pytest.mark.slow
def test_cv_writes_every_fold_and_numpys_mean_and_std(
    tiny_synthetic: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    overrides = [o for o in TINY if not o.startswith(("split.", "segmentation."))]
    options = FitOptions(approach=1, preset="quick", model="resnet18", overrides=overrides)
    lines: list[str] = []
    kwargs: dict[str, Any] = dict(
        data_dir=tiny_synthetic, out=tmp_path, progress=False, echo=lines.append
    )
    result = run_cv(options, **kwargs)
    with (tmp_path / "folds.csv").open() as handle:
        rows = list(csv.DictReader(handle))
    assert [(r["test_participant"], r["val_participant"]) for r in rows] == [
        ("1", "2"),
        ("2", "3"),
        ("3", "1"),
    ]
    saved = json.loads((tmp_path / "cv.json").read_text())
    assert saved["folds"] == [1, 2, 3] and saved["missing"] == []
    for key in ("acc", "f1", "precision", "recall"):
        values = np.array([float(r[f"test_{key}"]) for r in rows])
        assert saved["test"][key]["mean"] == pytest.approx(np.mean(values), abs=1e-12)
        assert saved["test"][key]["std"] == pytest.approx(np.std(values), abs=1e-12)
    assert result["test"] == saved["test"]
    assert "**mean ± std**" in (tmp_path / "cv.md").read_text()
    for p, val in ((1, 2), (2, 3), (3, 1)):
        config = (tmp_path / "runs" / f"p{p:02d}" / "config.yaml").read_text()
        assert f"test:\n  - {p}\n" in config and f"val:\n  - {val}\n" in config

    def refuse(*args: Any, **kwargs: Any) -> None:
        raise AssertionError("finished folds must be skipped")

    monkeypatch.setattr("walkintent.study.runs.fit", refuse)
    lines.clear()
    assert run_cv(options, folds="2,3", **kwargs)["test"] == saved["test"]
    assert [line.rsplit(": ", 1)[1] for line in lines] == ["skipped", "skipped"]


def test_cv_refuses_an_unknown_fold(tiny_synthetic: Path, tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="participant.*7.*not in the dataset"):
        run_cv(
            FitOptions(approach=1, preset="quick"),
            data_dir=tiny_synthetic,
            out=tmp_path,
            folds="1,7",
            progress=False,
            echo=lambda line: None,
        )


# --------------------------------------------------------------------------- beyond the paper

A2, A4 = "a2-resnet18_ca-dif-nocrop", "a4-resnet18_ca-dif-nocrop"


def test_beyond_cells_are_named_and_selected_with_the_grid() -> None:
    assert [c.name for c in beyond_cells("quick")] == [A4]
    assert [c.name for c in beyond_cells("paper")] == ["a4-resnet50_ca-dif-nocrop"]
    (a4,) = beyond_cells("quick")
    assert encoder_cell(a4).name == A2
    cells = [*study_grid("quick"), *beyond_cells("quick")]
    assert [c.name for c in select_cells(cells, [f"{A2},a4-*"])] == [A2, A4]
    assert [c.name for c in select_cells(cells, ["a4-*"])] == [A4]
    assert len(select_cells(cells, None)) == 17
    with pytest.raises(ConfigError, match="approach 4's cells are run with --beyond"):
        select_cells(study_grid("quick"), ["a4-*"])


def test_only_a4_without_beyond_is_a_one_line_error(tmp_path: Path) -> None:
    result = CliRunner().invoke(
        app, ["study", "--preset", "quick", "--out", str(tmp_path), "--only", "a4-*"]
    )
    assert result.exit_code == 2
    lines = result.output.strip().splitlines()
    assert len(lines) == 1 and "--beyond" in lines[0]
    listed = CliRunner().invoke(
        app, ["study", "--preset", "quick", "--out", str(tmp_path), "--list", "--beyond"]
    )
    assert listed.exit_code == 0 and listed.output.splitlines()[-1] == f"{A4}  new"


def test_override_scope_takes_approach_4_with_beyond_only() -> None:
    with pytest.raises(ConfigError, match="approach 4's, which runs with --beyond"):
        override_scope("quick", ["temporal.loss=anticipation"])
    texts = ["temporal.loss=anticipation", "trainer.max_epochs=1", "segmentation.max_epochs=1"]
    texts.append("focus.every_n_epochs=1")  # approach 4 computes no focus: never its
    scope = override_scope("quick", texts, (1, 2, 3, 4))
    assert scope == {
        "temporal.loss=anticipation": (4,),
        "trainer.max_epochs=1": (1, 2, 3, 4),
        "segmentation.max_epochs=1": (3,),
        "focus.every_n_epochs=1": (1, 2, 3),
    }
    (a4,) = beyond_cells("quick")
    config = cell_config(a4, "quick", texts, approaches=(1, 2, 3, 4), init_from="/r/a2")
    assert config["approach"] == 4 and config["name"] == A4
    assert config["model"]["name"] == "resnet18_ca" and config["data"]["input_form"] == "dif"
    assert config["data"]["crop"] is False and config["trainer"]["max_epochs"] == 1
    assert config["temporal"]["loss"] == "anticipation"
    assert config["temporal"]["init_from"] == "/r/a2"
    assert config["focus"]["every_n_epochs"] == 0 and config["online"]["rule"] == "filter"
    a2 = cell_config(encoder_cell(a4), "quick", texts, approaches=(1, 2, 3, 4))
    assert "temporal" not in a2 and a2["focus"]["every_n_epochs"] == 1
    with pytest.raises(ConfigError, match="approach 4's"):
        cell_config(encoder_cell(a4), "quick", init_from="/r/a2")


def test_best_cell_selection_ignores_approach_4() -> None:
    (a4,) = beyond_cells("quick")
    paper = _result(encoder_cell(a4))
    beyond = CellResult(a4, Path(A4), {"val": {"f1": 0.99}}, {})
    chosen = best_cell([paper, beyond])
    assert chosen is not None and chosen.cell.name == A2
    assert best_cell([beyond]) is None


def test_beyond_table_from_hand_made_summaries(tmp_path: Path) -> None:
    best = _summary("paper", {"min_duration_s": 2.0}, by_rule=_by_rule(), frame_map=0.8)
    a4 = _summary("filter", {"dwell_s": 2.0}, by_rule=_by_rule(), frame_map=0.9125)
    a4["by_rule"]["filter"]["delays"]["walk_after_turn"] = {"median_s": -0.05}
    table = beyond_table([(A2, best), (A4, a4)])
    assert table.title == "Beyond the paper: approach 4 beside the paper's best cell"
    assert table.columns == [
        "Cell", "Rule", "ACC (%)", "IA (%)", "Within ±0.64 s (%)", "Missed",
        "False switches/trial", "Median delay, stop → walk (s)", "Median delay, walk → turn (s)",
        "Median delay, turn → walk (s)", "Median delay, walk → stop (s)", "Frame mAP (%)",
        "Within ±0.64 s of the true onsets (%)", "Within ±0.64 s at 0.5 m/s (%)",
        "Within ±0.64 s at 0.7 m/s (%)", "Within ±0.64 s at 1 m/s (%)",
    ]  # fmt: skip
    assert [row[:2] for row in table.rows] == [
        [A2, "none"], [A2, "paper *"], [A2, "filter"],
        [A4, "none"], [A4, "paper"], [A4, "filter *"],
    ]  # fmt: skip
    assert table.rows[5][2:12] == [
        "95.00", "95.00", "75.00", "1", "0.25", "+0.10", "+0.30", "-0.05", "+0.10", "91.25"
    ]  # fmt: skip
    assert table.rows[5][12:] == ["—"] * 4  # no onsets, no per-speed figures in these summaries
    assert table.rows[1][7:11] == ["+0.10", "—", "—", "+0.10"]  # not detected / no such type
    assert [r["live"] for r in table.records] == [False, True, False, False, False, True]
    assert table.records[5]["walk_after_turn_median_s"] == -0.05
    assert table.records[0]["frame_map"] == 0.8 and table.records[3]["frame_map"] == 0.9125
    assert json.loads(table.records[5]["params"])["dwell_s"] == 2.0
    # the kinematic ceiling (synthetic data): its rules once, after the cells
    ceiling = {k: dict(v) for k, v in _by_rule().items()}
    ceiling["paper"]["onsets"] = {"within_window": 0.99}
    ceiling["paper"]["by_speed"] = {"0.5": {"within_window": 0.98, "onsets": {}}}
    with_ceiling = beyond_table([(A2, {**best, "ceiling": {"by_rule": ceiling}}), (A4, a4)])
    assert [row[:2] for row in with_ceiling.rows[6:]] == [
        ["kinematic ceiling (synthetic only)", name] for name in ("none", "paper *", "filter")
    ]
    assert with_ceiling.rows[7][12:14] == ["99.00", "98.00"]
    assert "absent on real recordings" in with_ceiling.notes[0]
    # a summary from before by_rule: its own rule's top-level figures, one row
    older = beyond_table([("old", _summary("paper", {"min_duration_s": 2.0}))])
    assert [row[:3] for row in older.rows] == [["old", "paper *", "90.00"]]
    # the window-level table and the files
    metrics = {
        "val": {"acc": 0.9, "f1": 0.8}, "test": {"acc": 0.85, "f1": 0.75},
        "temporal": {"head": "tcn", "loss": "ce", "receptive_field": 7},
        "evaluated_on": "every window of the val/test trials", "train_time_s": 600.0,
    }  # fmt: skip
    results = [CellResult(beyond_cells("quick")[0], Path(A4), metrics, {})]
    written = write_beyond_tables(results, tmp_path, [(A2, best), (A4, a4)])
    assert set(written) == {"beyond", "beyond_windows"}
    windows = written["beyond_windows"][2]
    assert windows.rows == [[A4, "ResNet-18 + attention", "tcn, loss ce", "90.00", "80.00",
                             "85.00", "75.00", "10.0 min"]]  # fmt: skip
    assert "do not compare with the paper's offline tables" in windows.notes[0]
    with (tmp_path / "beyond.csv").open() as handle:
        rows = list(csv.DictReader(handle))
    assert [(r["cell"], r["rule"]) for r in rows][-1] == (A4, "filter")
    assert float(rows[-1]["within_window"]) == 0.75 and rows[1]["turn_median_s"] == ""
    assert write_beyond_tables([], tmp_path / "none") == {}


def _fake_fit(calls: list[dict[str, Any]]):  # type: ignore[no-untyped-def]
    """Stands in for ``fit``: writes config.yaml and metrics.json (approach 4: the highest val
    F1, which the paper's selection must still ignore)."""
    from walkintent.config import dump

    def fit(config: dict[str, Any], *, out: Path, **_: Any) -> SimpleNamespace:
        calls.append(config)
        out = Path(out)
        out.mkdir(parents=True, exist_ok=True)
        (out / "config.yaml").write_text(dump(config))
        f1 = 0.99 if config["approach"] == 4 else 0.5
        figures = {"acc": f1, "f1": f1, "precision": f1, "recall": f1, "wrong_pct": 10.0}
        metrics: dict[str, Any] = {"val": figures, "test": figures, "train_time_s": 60.0}
        if config["approach"] == 4:
            metrics.update(temporal=dict(config["temporal"]), evaluated_on="every window")
        (out / "metrics.json").write_text(json.dumps(metrics))
        return SimpleNamespace(metrics=metrics)

    return fit


def _fake_focus(run_dir: Path, out: Path | None = None, **_: Any) -> dict[str, Any]:
    focus = {"dice_mean": 0.3, "dice_std": 0.1, "iou_mean": 0.2, "iou_std": 0.1}
    folder = Path(out) if out is not None else Path(run_dir)
    folder.mkdir(parents=True, exist_ok=True)
    (folder / "focus.json").write_text(json.dumps(focus))
    return focus


def _fake_simulation_by_rule(source: Path, *, out: Path, **kwargs: Any) -> dict[str, Any]:
    """``_fake_simulation`` with the run config's rule and the per-rule figures."""
    from walkintent.run.folder import RunFolder

    summary = _fake_simulation(source, out=out, **kwargs)
    rule = RunFolder(source).config()["online"]["rule"]
    summary.update(rule=rule, rule_params={}, by_rule=_by_rule(), frame_map=0.75)
    (Path(out) / "summary.json").write_text(json.dumps(summary))
    return summary


@pytest.mark.slow  # 20-170 s measured in the quick loop (2026-12-22, load 3-4)
def test_study_beyond_runs_approach_4_from_the_studys_own_approach_2(
    tiny_synthetic: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    calls: list[dict[str, Any]] = []
    monkeypatch.setattr("walkintent.study.runs.fit", _fake_fit(calls))
    monkeypatch.setattr("walkintent.study.runner.evaluate_focus", _fake_focus)
    monkeypatch.setattr("walkintent.study.runner.run_replay", _fake_simulation_by_rule)
    overrides = [*TINY, "temporal.loss=anticipation"]

    def study(only: list[str], lines: list[str], beyond: bool = True):  # type: ignore[no-untyped-def]
        return run_study(data_dir=tiny_synthetic, preset="quick", out=tmp_path,
                         overrides=overrides, only=only, progress=False, echo=lines.append,
                         beyond=beyond)  # fmt: skip

    # approach 4 alone, before its approach-2 cell has finished: refused, nothing written
    with pytest.raises(ConfigError, match=f"{A4} starts from this study's {A2} run") as error:
        study(["a4-*"], [])
    assert "\n" not in str(error.value) and f"--only '{A2},{A4}'" in str(error.value)
    assert not (tmp_path / "study.json").exists() and calls == []
    # without --beyond, an approach-4 override names the flag
    with pytest.raises(ConfigError, match="--beyond"):
        study([A2], [], beyond=False)

    lines: list[str] = []
    result = study([f"{A2},a4-*"], lines)
    assert [c["name"] for c in calls] == [A2, A4]
    a2_config, a4_config = calls
    assert "temporal" not in a2_config
    assert a4_config["temporal"]["init_from"] == str((tmp_path / "runs" / A2).resolve())
    assert a4_config["temporal"]["loss"] == "anticipation"
    assert "--set temporal.loss=anticipation: approach 4 only" in lines
    assert "--set segmentation.max_epochs=1: approach 3 only" in lines
    assert f"[2/2] {A4}: started" in lines
    assert not (tmp_path / "runs" / A4 / "focus.json").exists()  # no focus for approach 4
    assert result.best is not None and result.best.cell.name == A2  # despite its lower F1
    assert [r.cell.name for r in result.results] == [A2]
    assert [r.cell.name for r in result.beyond] == [A4]
    assert result.beyond_simulations[A4]["rule"] == "filter"
    assert (tmp_path / "replay" / "summary.json").is_file()
    assert (tmp_path / f"replay-{A4}" / "summary.json").is_file()
    tables = tmp_path / "tables"
    with (tables / "validation.csv").open() as handle:
        assert [r["cell"] for r in csv.DictReader(handle)] == [A2]  # not in the paper's tables
    with (tables / "beyond.csv").open() as handle:
        rows = [(r["cell"], r["rule"], r["live"]) for r in csv.DictReader(handle)]
    # "live": each simulation's rule is its config's (the paper's for a2, the filter for a4)
    assert rows == [
        (A2, "none", "false"), (A2, "paper", "true"), (A2, "filter", "false"),
        (A4, "none", "false"), (A4, "paper", "false"), (A4, "filter", "true"),
    ]  # fmt: skip
    assert (tables / "beyond_windows.csv").is_file()
    record = json.loads((tmp_path / "study.json").read_text())
    assert record["best"] == A2 and record["beyond"] == [A4]
    report = (tmp_path / "report.md").read_text()
    beyond_part = report.split("## Beyond the paper", 1)[1]
    assert "Beyond the paper: approach 4 beside the paper's best cell" in beyond_part
    assert "Approach 4: window-level results over whole trials" in beyond_part
    assert "Beyond the paper: approach 4" not in report.split("## Beyond the paper", 1)[0]
    links = [part.split(")")[0] for part in report.split("](")[1:]]
    assert "tables/beyond.csv" in links and f"replay-{A4}/summary.json" in links
    for link in links:
        assert (tmp_path / link).is_file(), link

    # rerunning trains and simulates nothing; without --beyond the section stays
    def refuse(*args: Any, **kwargs: Any) -> None:
        raise AssertionError("nothing should be trained, evaluated or simulated again")

    for target in ("study.runs.fit", "study.runner.evaluate_focus", "study.runner.run_replay"):
        monkeypatch.setattr(f"walkintent.{target}", refuse)
    lines.clear()
    study([f"{A2},{A4}"], lines)
    skipped = f"[2/2] {A4}: skipped (finished: window-level val F1"
    assert any(line.startswith(skipped) for line in lines)
    assert f"simulation of {A4}: skipped (done)" in lines
    overrides = TINY
    lines.clear()
    again = study([A2], lines, beyond=False)
    assert [r.cell.name for r in again.beyond] == [A4] and "beyond" in again.tables
    assert "## Beyond the paper" in (tmp_path / "report.md").read_text()


@pytest.mark.slow
def test_a_cell_finished_before_the_test_focus_gets_it_without_training(
    tiny_synthetic: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    calls: list[dict[str, Any]] = []
    focus_splits: list[str] = []

    def focus(run_dir: Path, split: str = "val", **kwargs: Any) -> dict[str, Any]:
        focus_splits.append(split)
        return _fake_focus(run_dir, **kwargs)

    monkeypatch.setattr("walkintent.study.runs.fit", _fake_fit(calls))
    monkeypatch.setattr("walkintent.study.runner.evaluate_focus", focus)
    monkeypatch.setattr("walkintent.study.runner.run_replay", _fake_simulation_by_rule)
    kwargs: dict[str, Any] = dict(data_dir=tiny_synthetic, preset="quick", out=tmp_path,
                                  overrides=TINY, only=[A2], progress=False)  # fmt: skip
    run_study(echo=lambda line: None, **kwargs)
    assert focus_splits == ["val", "test"] and len(calls) == 1
    (tmp_path / "runs" / A2 / "focus-test" / "focus.json").unlink()  # as a cell from before
    lines: list[str] = []
    result = run_study(echo=lines.append, **kwargs)
    assert focus_splits == ["val", "test", "test"] and len(calls) == 1  # nothing trained
    assert any(line.startswith(f"[1/1] {A2}: skipped training (finished:") for line in lines)
    assert result.results[0].focus_test["dice_mean"] == 0.3
    assert (tmp_path / "tables" / "focus_test.md").is_file()


PAPERS = "a2-resnet18_ca-add-crop"  # quick's cell at the place of the paper's selected one


@pytest.mark.slow  # 20-170 s measured in the quick loop (2026-12-22, load 3-4)
def test_the_papers_cell_is_simulated_beside_the_best_and_alone_compared_with_the_paper(
    tiny_synthetic: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    calls: list[dict[str, Any]] = []
    fit = _fake_fit(calls)

    def fit_dif_best(config: dict[str, Any], **kwargs: Any) -> SimpleNamespace:
        result = fit(config, **kwargs)  # DIF: val F1 0.9, ADD: 0.5, so DIF is selected
        f1 = 0.9 if config["data"]["input_form"] == "dif" else 0.5
        result.metrics["val"] = {**result.metrics["val"], "f1": f1}
        (Path(kwargs["out"]) / "metrics.json").write_text(json.dumps(result.metrics))
        return result

    simulated: list[str] = []

    def simulation(source: Path, *, out: Path, **kwargs: Any) -> dict[str, Any]:
        simulated.append(Path(source).name)
        summary = _fake_simulation(source, out=out, **kwargs)
        ia = 0.95 if Path(source).name == PAPERS else 0.9  # tells the two apart
        summary.update(w_reading="per_class", ia=ia, wia=ia, ip=ia, cip=ia, acc_post=ia,
                       by_rule=_by_rule())  # fmt: skip
        (Path(out) / "summary.json").write_text(json.dumps(summary))
        return summary

    monkeypatch.setattr("walkintent.study.runs.fit", fit_dif_best)
    monkeypatch.setattr("walkintent.study.runner.evaluate_focus", _fake_focus)
    monkeypatch.setattr("walkintent.study.runner.run_replay", simulation)
    lines: list[str] = []
    result = run_study(data_dir=tiny_synthetic, preset="quick", out=tmp_path, overrides=TINY,
                       only=[CELLS[0], PAPERS], progress=False, echo=lines.append)  # fmt: skip
    assert result.best is not None and result.best.cell.name == CELLS[0]
    assert result.papers is not None and result.papers.cell.name == PAPERS
    assert simulated == [CELLS[0], PAPERS]
    assert (tmp_path / "replay" / "summary.json").is_file()
    assert (tmp_path / f"replay-{PAPERS}" / "summary.json").is_file()
    tables = tmp_path / "tables"
    # both cells in the online tables, each with its role
    with (tables / "simulation.csv").open() as handle:
        rows = list(csv.DictReader(handle))
    assert [(r["cell"], r["role"]) for r in rows] == [
        (CELLS[0], "the study's selected cell"), (PAPERS, "the paper's selected cell")]  # fmt: skip
    assert [float(r["ia"]) for r in rows] == [0.9, 0.95]
    simulation_md = (tables / "simulation.md").read_text()
    assert f"{CELLS[0]} (the study's selected cell)" in simulation_md and PAPERS in simulation_md
    with (tables / "rules.csv").open() as handle:
        assert {r["cell"] for r in csv.DictReader(handle)} == {CELLS[0], PAPERS}
    # only the paper's cell beside the paper's online range and trials A and B
    with (tables / "paper_online.csv").open() as handle:
        online = list(csv.DictReader(handle))
    assert {r["cell"] for r in online} == {PAPERS}
    lowest = next(r for r in online if r["measure"] == "Lowest of IA/wIA/IP/cIP")
    assert float(lowest["ours"]) == pytest.approx(95.0)
    assert "the simulated cell is" not in lowest["why"]  # the same cell as the paper's
    with (tables / "trials.csv").open() as handle:
        assert {r["cell"] for r in csv.DictReader(handle)} == {PAPERS}
    with (tables / "paper_headline.csv").open() as handle:
        headline = [r for r in csv.DictReader(handle) if r["section"] in ("online", "trials")]
    assert headline and {r["cell"] for r in headline} == {PAPERS}
    record = json.loads((tmp_path / "study.json").read_text())
    assert record["best"] == CELLS[0] and record["beside_paper"] == PAPERS
    report = (tmp_path / "report.md").read_text()
    assert f"Simulated as well: **{PAPERS}**" in report
    assert "walkintent data inputs" in report and "3 of its 8" in report
    links = [part.split(")")[0] for part in report.split("](")[1:]]
    assert f"replay-{PAPERS}/delays.png" in links and "replay/delays.png" in links
    for link in links:
        assert (tmp_path / link).is_file(), link
    # rerun: both simulations are reused
    lines.clear()
    run_study(data_dir=tiny_synthetic, preset="quick", out=tmp_path, overrides=TINY,
              only=[CELLS[0], PAPERS], progress=False, echo=lines.append)  # fmt: skip
    assert f"simulation of {CELLS[0]}: skipped (done)" in lines
    assert f"simulation of {PAPERS}: skipped (done)" in lines
    assert simulated == [CELLS[0], PAPERS]


def test_simulations_table_puts_cells_side_by_side() -> None:
    one = _summary("paper", {"min_duration_s": 2.0})
    two = _summary("paper", {"min_duration_s": 2.0}, frame_map=0.5)
    table = simulations_table([("x", "the study's selected cell", one), ("y", "the paper's", two)])
    assert table.columns == ["Measure", "x (the study's selected cell)", "y (the paper's)"]
    rows = {row[0]: row[1:] for row in table.rows}
    assert rows["Per-frame mAP (%)"] == ["—", "50.00"]
    assert [r["cell"] for r in table.records] == ["x", "y"]
    assert [r["role"] for r in table.records] == ["the study's selected cell", "the paper's"]
