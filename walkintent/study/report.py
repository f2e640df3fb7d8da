"""``<out>/report.md``: one page that says how the study was produced and links everything.

It embeds the tables (each also linked as Markdown and CSV), puts the paper's headline figures
beside the study's (and links every ``paper_*`` comparison table), links each finished cell's
figures (``curves.png``, ``confusion.png``, ``focus.png`` on validation and test, approach 3's
segmentation curves) and shows the simulation's ``delays.png`` with the paper's trials A and B:
their trial plots and Grad-CAM sequences (:mod:`walkintent.study.figures`), with a note when
the dataset has no such trial. With approach-4 cells (``--beyond``) a last section, "Beyond the
paper", holds their tables, figures and simulations, apart from the paper's.
"""

from __future__ import annotations

import datetime as dt
import os
import platform
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from walkintent import __version__, atomic
from walkintent.replay.folder import replay_folder
from walkintent.study.figures import TrialFigures
from walkintent.study.grid import Cell
from walkintent.study.markdown import MISSING, Table
from walkintent.study.results import FOCUS_TEST, CellResult
from walkintent.study.selection import F1_TIE

__all__ = ["environment", "write_report"]

TABLE_TITLES = {
    "validation": "Validation results per model and input form",
    "focus": "Focus evaluation (validation Grad-CAMs vs masks)",
    "focus_test": "Focus evaluation (test Grad-CAMs vs masks)",
    "segmentation": "Approach 3: segmentation",
    "test_wrong": "Wrong predictions on the test set",
    "simulation": "Trial simulations of the selected cell (and of the paper's cell)",
    "rules": "Online results per decision rule (the simulated cells, beyond the paper)",
    "trials": "Delays of trials A and B (the paper's layout)",
    "beyond": "Approach 4 beside the paper's best cell, per decision rule",
    "beyond_windows": "Approach 4: window-level results over whole trials",
}

RULE = (
    f"the highest validation F1; cells within {100 * F1_TIE:g} percentage point of it are tied "
    "and the tie goes to the highest validation focus Dice, then to the grid's order (the paper "
    "chose on classification and focus together)"
)


#: What ADD means, said in every report (docs/fidelity.md §6).
ADD_NOTE = (
    "ADD against DIF: the paper's best cell is approach 2 with cropped ADD (99.61 %), and ADD >= "
    "DIF in 3 of its 8 approach-1/2 cells. An ADD image is four times the last frame's "
    "appearance plus a small motion residue, so it behaves like a still image: where single "
    "frames carry weak static cues of the action, as the synthetic renderer's do (in turns the "
    "pelvis is about 9 degrees and the feet about 3 degrees off the walker's axis), ADD learns "
    "appearance and falls behind DIF, and cropping makes it worse, not better. Measure, per "
    "class, the share of an ADD image that is motion and a single-frame baseline on this "
    "dataset with `walkintent data inputs {data} --crop --quick` (docs/fidelity.md, section 6)."
)


def environment() -> dict[str, str]:
    """Versions and hardware, for the report's "how this was produced"."""
    import lightning
    import torch

    if torch.cuda.is_available():
        device = torch.cuda.get_device_name(0)
    else:
        device = f"CPU ({os.cpu_count()} cores)"
    return {
        "walkintent": __version__,
        "torch": torch.__version__,
        "lightning": lightning.__version__,
        "python": platform.python_version(),
        "device": device,
        "date": dt.date.today().isoformat(),
    }


def _how(info: dict[str, Any]) -> str:
    env = info["environment"]
    split = info.get("split") or {}
    parts = ", ".join(f"{k} {_ids(split.get(k, []))}" for k in ("train", "val", "test"))
    overrides = ", ".join(f"`{o}`" for o in info.get("overrides", [])) or "none"
    return (
        f"Produced by `walkintent study` (walkintent {env['walkintent']}, PyTorch "
        f"{env['torch']}, Lightning {env['lightning']}, Python {env['python']}) on "
        f"{env['device']}, {env['date']}, with the **{info['preset']}** preset of "
        f"`configs/approach{{1,2,3}}.yaml`, seed {info.get('seed')}, on the dataset "
        f"`{info['data']}` (participants: {parts}); `--set` overrides: {overrides}. Each cell "
        "is one `walkintent fit` run in `runs/<cell>/` (config, checkpoints, logs, exported "
        "network), followed by `walkintent focus` on its validation split; the selected cell "
        "was replayed trial by trial with `walkintent simulate-trials` on the test "
        "participants, with the decision rule of its config (`online.rule`: the paper's "
        "post-processing unless the config says otherwise), and the raw, paper and filter "
        "rules were re-applied to the same probabilities for the per-rule table."
    )


def _ids(ids: Sequence[int]) -> str:
    return ",".join(map(str, ids)) or MISSING


def _link(out: Path, path: Path, text: str) -> str:
    return f"[{text}]({path.relative_to(out).as_posix()})" if path.is_file() else MISSING


def _figures(out: Path, results: Sequence[CellResult]) -> list[str]:
    lines = [
        "| Cell | Training curves | Test confusion | Focus (val) | Focus (test) | "
        "Segmentation curves |",
        "| --- | --- | --- | --- | --- | --- |",
    ]
    for r in results:
        d = r.run_dir
        links = [
            _link(out, d / "curves.png", "curves"),
            _link(out, d / "confusion.png", "confusion"),
            _link(out, d / "focus.png", "focus"),
            _link(out, d / FOCUS_TEST / "focus.png", "focus"),
            _link(out, d / "segmentation" / "curves.png", "curves"),
        ]
        lines.append(f"| {r.cell.name} | " + " | ".join(links) + " |")
    return lines


def _trial_png(replay_dir: Path, trial_id: str) -> Path:
    return replay_dir / "trials" / f"{trial_id}.png"


def _one_replay(out: Path, replay_dir: Path, cell: str, role: str) -> list[str]:
    folder = replay_dir.relative_to(out).as_posix()
    lines = [f"Decisions of {cell} ({role}) on every test trial (`{folder}/`)."]
    if (replay_dir / "rules.csv").is_file():
        link = _link(out, replay_dir / "rules.csv", "rules.csv")
        lines += ["", f"The decision rules side by side on the same probabilities: {link}."]
    delays = replay_dir / "delays.png"
    if delays.is_file():
        lines += ["", f"![delays per transition, {cell}]({delays.relative_to(out).as_posix()})"]
    return lines


def _replays_section(
    out: Path,
    replay_dir: Path | None,
    best: CellResult | None,
    trials: TrialFigures,
    papers: CellResult | None = None,
    papers_dir: Path | None = None,
    trials_cell: str | None = None,
) -> list[str]:
    if best is None:
        return ["No cell has finished yet, so nothing was simulated."]
    if replay_dir is None or not (replay_dir / "summary.json").is_file():
        return [f"The selected cell {best.cell.name} was not simulated (`--no-simulate`)."]
    both = papers is not None and papers_dir is not None
    role = "the study's selected cell" + ("" if both else ", the one beside the paper's")
    lines = _one_replay(out, replay_dir, best.cell.name, role)
    if papers is not None and papers_dir is not None:
        lines += [
            "",
            "The paper selected approach 2 with ADD and crop for its trial simulations; the "
            "study's cell at that place is simulated too, and only it stands beside the paper's "
            "online range and trials A and B (the headline and `paper_online` / `paper_trials` "
            "tables):",
            "",
            *_one_replay(out, papers_dir, papers.cell.name, "the paper's selected cell"),
        ]
    trial_dir = replay_dir
    if papers is not None and papers_dir is not None and trials_cell == papers.cell.name:
        trial_dir = papers_dir
    if trials.chosen and trials_cell:
        lines += ["", f"Trials A and B below are {trials_cell}'s decisions."]
    if trials.notes:
        lines += ["", "The representative trials, as the paper chose them:", ""]
        lines += [f"- {note}" for note in trials.notes]
    for c in trials.chosen:
        label = f"Trial {c.spec.label}: {c.trial_id} at {c.row.get('speed_mps')} m/s"
        png = _trial_png(trial_dir, c.trial_id)
        if png.is_file():
            lines += ["", f"{label}:", "", f"![{label}]({png.relative_to(out).as_posix()})"]
        cams = trials.cams.get(c.spec.label)
        if cams is not None and cams.is_file():
            caption = (
                f"Grad-CAM sequences of trial {c.spec.label} around each transition, temporally "
                "ordered: from the first frame of the action (late detection) or the first "
                "correct accepted prediction (early detection) to the other, with the two "
                "preceding decisions; green: first accepted prediction of the action that "
                "begins, blue: its first ground-truth frame, orange: raw predictions the rule "
                "did not accept (P = predicted class)."
            )
            lines += ["", caption, "", f"![{label}: Grad-CAMs]({cams.relative_to(out).as_posix()})"]
    return lines


def _paper(
    out: Path, info: dict[str, Any], tables: dict[str, tuple[Path, Path, Table]]
) -> list[str]:
    """The "paper beside the study" section: the headline table, links to every comparison."""
    lines = [
        "The paper's published figures (shipped as `walkintent/study/paper_results.yaml`) "
        "beside this study's, with the difference (study - paper). *Compares* says whether the "
        "two are the same measure on the same network: the paper's precision, recall and F1 "
        "are Keras' thresholded micro values (compare `*_keras`, not the macro ones), its wIA "
        "and cIP use a per-class dynamic w, training times never compare."
    ]
    if info.get("preset") != "paper":
        lines.append(
            f"This study ran the **{info.get('preset')}** preset (smaller networks or images, "
            "fewer epochs): its figures show the pipeline at work, they are not a reproduction; "
            "only the paper preset on the paper's recordings reproduces the paper's setup."
        )
    lines += ["", ADD_NOTE.format(data=info.get("data", "DATA"))]
    headline = tables.get("paper_headline")
    if headline is not None:
        lines += ["", headline[2].markdown(level=3).rstrip()]
    links = [
        f"- {_link(out, md, table.title)} ({_link(out, csv_path, 'CSV')})"
        for stem, (md, csv_path, table) in tables.items()
        if stem != "paper_headline"
    ]
    if links:
        lines += ["", "Every published figure beside the study's:", "", *links]
    return lines


def _beyond(
    out: Path,
    cells: Sequence[Cell],
    results: Sequence[CellResult],
    best: CellResult | None,
    tables: dict[str, tuple[Path, Path, Table]],
) -> list[str]:
    """The "Beyond the paper" section: the approach-4 cells, their tables and figures."""
    done = {r.cell.name for r in results}
    lines = [
        "Approach 4 (`configs/approach4.yaml`, not in the paper): the approach-2 network as the "
        "per-window encoder of a causal temporal decoder trained on clips of whole trials, its "
        "encoder initialised from this study's own approach-2 run of the same network and input "
        "form (`temporal.init_from`), replayed with its config's decision rule (`online.rule`: "
        "the filter). It takes no part in the selection of the paper's cell nor in the "
        "paper's tables above; no Grad-CAM focus is computed for it.",
        "",
        f"{len(done)} of {len(cells)} approach-4 cells finished.",
    ]
    missing = [c.name for c in cells if c.name not in done]
    if missing:
        lines.append(f"Not run yet: {', '.join(missing)} (`walkintent study --beyond`).")
    if tables:
        lines.append("")
        for stem, (md, csv_path, _table) in tables.items():
            title = TABLE_TITLES.get(stem, stem)
            lines.append(f"- {_link(out, md, title)} ({_link(out, csv_path, 'CSV')})")
        for _md, _csv, table in tables.values():
            lines += ["", table.markdown(level=3).rstrip()]
    elif results:
        lines += ["", "No approach-4 cell was simulated yet (`--no-simulate`)."]
    if "beyond" in tables and best is None:
        lines += ["", "No paper cell has finished, so the comparison has approach 4 alone."]
    if results:
        lines += [
            "",
            "| Cell | Training curves | Window confusion (test) | Simulation | Delays |",
            "| --- | --- | --- | --- | --- |",
        ]
        for r in results:
            sim = replay_folder(out, f"-{r.cell.name}")
            links = [
                _link(out, r.run_dir / "curves.png", "curves"),
                _link(out, r.run_dir / "confusion.png", "confusion"),
                _link(out, sim / "summary.json", "summary.json"),
                _link(out, sim / "delays.png", "delays"),
            ]
            lines.append(f"| {r.cell.name} | " + " | ".join(links) + " |")
    return lines


def write_report(
    out: Path,
    *,
    info: dict[str, Any],
    grid: Sequence[Cell],
    results: Sequence[CellResult],
    best: CellResult | None,
    tables: dict[str, tuple[Path, Path, Table]],
    replay_dir: Path | None,
    beyond_cells: Sequence[Cell] = (),
    beyond: Sequence[CellResult] = (),
    beyond_tables: dict[str, tuple[Path, Path, Table]] | None = None,
    trials: TrialFigures | None = None,
    paper_tables: dict[str, tuple[Path, Path, Table]] | None = None,
    papers: CellResult | None = None,
    papers_dir: Path | None = None,
    trials_cell: str | None = None,
) -> Path:
    """Write ``<out>/report.md`` (atomically) and return its path; the "Beyond the paper"
    section comes when ``beyond_cells`` (the approach-4 cells of the study) is not empty."""
    done = {r.cell.name for r in results}
    missing = [c.name for c in grid if c.name not in done]
    lines = [f"# Study: the paper's grid, {info['preset']} preset", "", "## How this was produced"]
    lines += ["", _how(info), "", "## Cells", ""]
    lines.append(f"{len(done)} of {len(grid)} cells finished.")
    if missing:
        lines.append(
            f"Not run yet: {', '.join(missing)} (run `walkintent study` again, with `--only` for "
            "a part, to add them)."
        )
    if best is not None:
        lines += [
            "",
            f"Selected for the trial simulations: **{best.cell.name}** (validation F1 "
            f"{100 * best.val_f1:.2f} %, focus Dice {_pct(best.focus_dice)}), by this rule: "
            f"{RULE}.",
        ]
        if papers is not None:
            lines.append(
                f"Simulated as well: **{papers.cell.name}**, at the place of the paper's selected "
                "cell (approach 2, ADD, crop), which alone is put beside the paper's online "
                "figures and trials A and B."
            )
    lines += ["", "## Tables", ""]
    for n, (stem, (md, csv_path, _table)) in enumerate(tables.items(), start=1):
        title = TABLE_TITLES.get(stem, stem)
        lines.append(f"{n}. {_link(out, md, title)} ({_link(out, csv_path, 'CSV')})")
    for _md, _csv, table in tables.values():
        lines += ["", table.markdown(level=3).rstrip()]
    if paper_tables:
        lines += ["", "## The paper beside the study", "", *_paper(out, info, paper_tables)]
    lines += ["", "## Figures", "", *_figures(out, results)]
    shown = trials or TrialFigures()
    simulations = _replays_section(out, replay_dir, best, shown, papers, papers_dir, trials_cell)
    lines += ["", "## Trial simulations", "", *simulations]
    if beyond_cells:
        section = _beyond(out, beyond_cells, beyond, best, beyond_tables or {})
        lines += ["", "## Beyond the paper", "", *section]
    path = out / "report.md"
    atomic.write_text(path, "\n".join(lines) + "\n")
    return path


def _pct(value: float | None) -> str:
    return MISSING if value is None else f"{100 * value:.2f} %"
