"""Recordings as labs make them (issue 21): bags with 5 % dropped frames keep every class from
import to fit, an interrupted batch import is resumed, and the first-import error lines."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from bagmaker import TOPICS, content, write_bag, write_map
from typer.testing import CliRunner
from walkintent_cli.main import app

from walkintent.data.format import open_dataset

runner = CliRunner()
PHASE = 96  # camera frames per circuit phase: 48 ticks at 15 Hz, enough for 40-frame sequences


def _drop_bag(folder: Path, name: str, turn: int, seed: int, drop: float = 0.05) -> Path:
    """A 5-phase circuit bag (stop, walk, turn, walk, stop) of 16x16 frames whose colour
    stream lost ``drop`` of its frames at random (depth keeps all of them)."""
    n = 5 * PHASE
    c = content(n=n, size=16, seed=seed)
    classes = np.repeat([0, 1, turn, 1, 0], PHASE)
    c.joy, c.vel = classes.copy(), np.concatenate([classes[:2], classes[:-2]])
    rng = np.random.default_rng(seed)
    gone = rng.choice(np.arange(1, n - 1), size=round(drop * n), replace=False)
    keep = np.setdiff1d(np.arange(n), gone)
    c.rgb, c.rgb_t, c.joy, c.vel = c.rgb[keep], c.rgb_t[keep], c.joy[keep], c.vel[keep]
    return write_bag(folder / name, c, ros=1)


def _map(folder: Path) -> Path:
    imap = write_map(folder / "walker.yaml")
    text = imap.read_text().replace(
        "  defaults: {participant: 1, turn: right, radius: wide, speed_mps: 0.7, light: indoor}",
        "  pattern: '^P(?P<participant>\\d+)_(?P<turn>right|left)_(?P<radius>wide|tight)_"
        "(?P<speed_mps>[0-9.]+)'\n  defaults: {}",
    )
    imap.write_text(text)
    return imap


@pytest.fixture(scope="module")
def drop_bags(tmp_path_factory: pytest.TempPathFactory) -> tuple[list[Path], Path]:
    """3 participants x 4 trials (right, left, right, left): every class in every split."""
    folder = tmp_path_factory.mktemp("drop-bags")
    bags = []
    for p in (1, 2, 3):
        for k, turn in enumerate(("right", "left", "right", "left")):
            bags.append(
                _drop_bag(
                    folder,
                    f"P0{p}_{turn}_wide_0.{5 + k}.bag",
                    2 if turn == "right" else 3,
                    seed=10 * p + k,
                )  # fmt: skip
            )
    return bags, _map(folder)


@pytest.mark.slow
def test_five_percent_drops_keep_every_class_from_import_to_fit(
    drop_bags: tuple[list[Path], Path], tmp_path: Path
) -> None:
    bags, imap = drop_bags
    out = tmp_path / "data"
    result = runner.invoke(
        app, ["import", "bag", *map(str, bags), str(out), "--map", str(imap), "--quiet", "--json"]
    )
    assert result.exit_code == 0, result.output
    rows = json.loads(result.output)["trials"]
    assert all(r["dropped"] == round(0.05 * 5 * PHASE) and r["unmatched"] == 0 for r in rows)

    check = runner.invoke(app, ["data", "check", str(out), "--json"])
    assert check.exit_code == 0, check.output
    report = json.loads(check.output)
    assert sum(t["rgb_dropped"] for t in report["timestamps"]) == 12 * round(0.05 * 5 * PHASE)
    assert report["lost_to_gaps"] == {"stop": 0, "walk": 0, "turn_right": 0, "turn_left": 0}

    summary = runner.invoke(
        app, ["data", "summary", str(out), "--val", "2", "--test", "3", "--masks", "none",
              "--json"],
    )  # fmt: skip
    assert summary.exit_code == 0, summary.output
    counts = json.loads(summary.output)
    for part in ("train", "val", "test"):
        for name in ("stop", "walk", "turn_right", "turn_left"):
            assert counts["classification"][part][name] > 0, (part, name, counts)
    assert not counts["missing_classes"]
    # the same bags without drops give the same sequences per class
    clean = tmp_path / "clean-bags"
    clean.mkdir()
    clean_bags = [
        _drop_bag(clean, b.name, 2 if "_right_" in b.name else 3, seed=0, drop=0.0) for b in bags
    ]
    clean_out = tmp_path / "clean"
    assert runner.invoke(
        app, ["import", "bag", *map(str, clean_bags), str(clean_out), "--map", str(imap),
              "--quiet"],
    ).exit_code == 0  # fmt: skip
    clean_counts = json.loads(
        runner.invoke(
            app,
            [
                "data",
                "summary",
                str(clean_out),
                "--val",
                "2",
                "--test",
                "3",
                "--masks",
                "none",
                "--json",
            ],
        ).output  # fmt: skip
    )
    for part in ("train", "val", "test"):
        for name in ("stop", "walk", "turn_right", "turn_left"):
            kept = counts["classification"][part][name]
            assert kept >= 0.9 * clean_counts["classification"][part][name], (part, name)

    fit = [
        "fit", "--approach", "2", "--model", "resnet18_ca", "--accelerator", "cpu",
        "--data", str(out), "--val", "2", "--test", "3", "--seed", "1",
        "--set", "data.image_size=32", "--set", "data.batch_size=16",
        "--set", "data.num_workers=0", "--set", "trainer.max_epochs=1",
        "--set", "trainer.limit_train_batches=2", "--set", "trainer.limit_val_batches=1",
        "--set", "callbacks.precise_bn_batches=1", "--set", "export.formats=[torchscript]",
        "--out", str(tmp_path / "run"), "--quiet",
    ]  # fmt: skip
    result = runner.invoke(app, fit, env={"WALKINTENT_CACHE": str(tmp_path / "cache")})
    assert result.exit_code == 0, result.output
    metrics = json.loads((tmp_path / "run" / "metrics.json").read_text())
    confusion = np.asarray(metrics["test"]["confusion"])
    assert confusion.shape == (4, 4) and (confusion.sum(axis=1) > 0).all()  # 4 classes tested


def test_a_class_lost_to_gaps_is_an_error_unless_allowed(tmp_path: Path) -> None:
    """Without bridging and with the old half-period tolerance, the drops take the walk
    sequences away: fit's DataModule names the class, the trials and the cause."""
    from walkintent.data.datamodule import WalkIntentDataModule
    from walkintent.data.splits import Split
    from walkintent.errors import ConfigError

    folder = tmp_path / "bags"
    folder.mkdir()
    bags = [_drop_bag(folder, f"P0{p}_right_wide_0.5.bag", 2, seed=p, drop=0.3) for p in (1, 2, 3)]
    bags += [_drop_bag(folder, "P01_left_wide_0.6.bag", 3, seed=7, drop=0.3)]
    out = tmp_path / "data"
    assert runner.invoke(
        app, ["import", "bag", *map(str, bags), str(out), "--map", str(_map(folder)), "--quiet"]
    ).exit_code == 0  # fmt: skip
    args = dict(data_dir=out, split=Split((1,), (2,), (3,)), image_size=32, batch_size=4,
                num_workers=0, cache_dir=tmp_path / "c", timestamp_tolerance_s=1 / 60,
                bridge_ticks=0)  # fmt: skip
    with pytest.raises(ConfigError) as error:
        WalkIntentDataModule(**args).setup("fit")
    message = str(error.value)
    assert "the train split (participants 1) has no" in message
    assert "lost to gaps (longest gap-free stretch" in message and "P01_" in message
    assert "data.allow_missing_classes=true" in message and "data.bridge_ticks" in message
    dm = WalkIntentDataModule(**args, allow_missing_classes=True)
    dm.setup("fit")
    assert "train" in dm.datasets  # allowed: a warning, no error
    from walkintent.data.cache import PrepParams
    from walkintent.data.summary import summarize

    old_rule = PrepParams(tolerance_s=1 / 60, bridge_ticks=0)
    counted = summarize(open_dataset(out), Split((1,), (2,), (3,)), old_rule)
    assert counted["skipped_by_cause"]["gaps"] == sum(
        n for part in counted["lost_to_gaps"].values() for n in part.values()
    ) > 0  # fmt: skip
    assert "lost to gaps" in counted["missing_classes"]["train"]
    shown = runner.invoke(
        app, ["data", "summary", str(out), "--val", "2", "--test", "3", "--masks", "none",
              "--tolerance-s", str(1 / 60), "--bridge-ticks", "0"], env={"COLUMNS": "400"},
    )  # fmt: skip
    assert shown.exit_code == 0, shown.output
    lost = [line for line in shown.output.splitlines() if "lost to gaps:" in line]
    assert lost and lost[0].startswith(f"{counted['skipped_by_cause']['gaps']} candidate")
    assert "train: " in lost[0]
    assert any(line.startswith("the train split (participants 1) has no") for line in
               shown.output.splitlines())  # fmt: skip
    default = runner.invoke(app, ["data", "summary", str(out), "--val", "2", "--test", "3",
                                  "--masks", "none", "--json"])  # fmt: skip
    assert json.loads(default.output)["timestamps"]["bridge_ticks"] == 2


def test_fit_refuses_a_split_without_a_class_in_one_line(tmp_path: Path) -> None:
    from conftest import make_dataset

    root = make_dataset(tmp_path / "d", (1, 2, 3), 2, short=("P01_T01",))
    fit = [
        "fit", "--approach", "2", "--model", "resnet18_ca", "--accelerator", "cpu",
        "--data", str(root), "--val", "2", "--test", "3", "--set", "data.image_size=32",
        "--set", "data.num_workers=0", "--set", "trainer.max_epochs=1",
        "--out", str(tmp_path / "run"), "--quiet",
    ]  # fmt: skip
    result = runner.invoke(app, fit, env={"WALKINTENT_CACHE": str(tmp_path / "cache")})
    assert result.exit_code == 2, result.output
    errors = [line for line in result.output.splitlines() if line.startswith("error:")]
    assert errors == [
        "error: the train split (participants 1) has no turn_right sequence (P01_T01 turn "
        "segment too short (12 of 40 frames)); allow it with --set "
        "data.allow_missing_classes=true"
    ]
    assert not (tmp_path / "run" / "checkpoints").exists() or not any(
        (tmp_path / "run" / "checkpoints").iterdir()
    )


# --------------------------------------------------------------------------- resume


def _small_bags(folder: Path, n: int = 3) -> list[Path]:
    folder.mkdir(exist_ok=True)
    return [
        write_bag(folder / f"P0{k + 1}_right_wide_0.7.bag", content(n=30, size=16, seed=k), ros=1)
        for k in range(n)
    ]


def test_an_interrupted_batch_import_is_resumed(tmp_path: Path) -> None:
    bags = _small_bags(tmp_path / "bags")
    imap = _map(tmp_path / "bags")
    out = tmp_path / "data"
    broken = tmp_path / "bags" / "P03_right_wide_0.7.bag"
    good = broken.read_bytes()
    broken.write_bytes(good[:200])  # the last bag fails: the batch stops there
    first = runner.invoke(app, ["import", "bag", *map(str, bags), str(out), "--map", str(imap),
                                "--quiet"])  # fmt: skip
    assert first.exit_code != 0 and "P03_right_wide_0.7.bag" in first.output
    assert not (out / "dataset.json").exists()
    done = sorted(p.name for p in (out / "trials").iterdir() if not p.name.startswith("."))
    assert done == ["P01_right_wide_0.7", "P02_right_wide_0.7"]
    stamp = (out / "trials" / "P01_right_wide_0.7" / "trial.json").stat().st_mtime_ns

    broken.write_bytes(good)  # fixed: the rerun (same sources and map) resumes by default
    again = runner.invoke(app, ["import", "bag", *map(str, bags), str(out), "--map", str(imap),
                                "--quiet", "--json"])  # fmt: skip
    assert again.exit_code == 0, again.output
    report = json.loads(again.output)
    assert report["kept"] == 2 and [t["kept"] for t in report["trials"]] == [True, True, False]
    assert (out / "trials" / "P01_right_wide_0.7" / "trial.json").stat().st_mtime_ns == stamp
    data = open_dataset(out)
    assert [t.meta.trial_id for t in data.trials] == [
        "P01_right_wide_0.7", "P02_right_wide_0.7", "P03_right_wide_0.7",
    ]  # fmt: skip

    # an edited bag no longer matches its record and is imported again with --resume
    bags[0].write_bytes(write_bag(tmp_path / "x.bag", content(n=40, size=16, seed=9)).read_bytes())
    third = runner.invoke(app, ["import", "bag", *map(str, bags), str(out), "--map", str(imap),
                                "--quiet", "--json", "--resume"])  # fmt: skip
    assert third.exit_code == 0, third.output
    assert [t["kept"] for t in json.loads(third.output)["trials"]] == [False, True, True]
    assert open_dataset(out).trials[0].meta.n_frames == 40

    # another map: not resumed by default
    other = tmp_path / "other.yaml"
    other.write_text(imap.read_text().replace("name: test-walker", "name: other"))
    refused = runner.invoke(app, ["import", "bag", *map(str, bags), str(out), "--map",
                                  str(other), "--quiet"])  # fmt: skip
    assert refused.exit_code != 0 and "--resume" in refused.output and "--force" in refused.output


def test_a_killed_import_is_resumed(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """Killed while writing its second trial (a half-written hidden folder left behind), and a
    trial whose record was never written (killed between the rename and the record): the
    rerun keeps only the first trial, removes the leftover and imports the rest."""
    import walkintent.importers.pipeline as pipeline  # the importer's own name for write_trial

    bags = _small_bags(tmp_path / "bags")
    imap = _map(tmp_path / "bags")
    out = tmp_path / "data"
    real = pipeline.write_trial
    calls = []

    def killed_on_the_second(root: Path, trial, **kw):  # type: ignore[no-untyped-def]
        calls.append(trial.meta.trial_id)
        if len(calls) == 2:
            (root / "trials" / f".{trial.meta.trial_id}.partial-x").mkdir(parents=True)
            raise KeyboardInterrupt
        return real(root, trial, **kw)

    monkeypatch.setattr(pipeline, "write_trial", killed_on_the_second)
    args = ["import", "bag", *map(str, bags), str(out), "--map", str(imap), "--quiet"]
    runner.invoke(app, args)
    monkeypatch.setattr(pipeline, "write_trial", real)
    assert calls == ["P01_right_wide_0.7", "P02_right_wide_0.7"]
    assert not (out / "dataset.json").exists()
    result = runner.invoke(app, [*args, "--json"])
    assert result.exit_code == 0, result.output
    assert [t["kept"] for t in json.loads(result.output)["trials"]] == [True, False, False]
    assert not [p for p in (out / "trials").iterdir() if ".partial-" in p.name]
    assert len(open_dataset(out).trials) == 3
    (out / ".walkintent-import" / "trials" / "P03_right_wide_0.7.json").unlink()
    again = runner.invoke(app, [*args, "--json"])
    assert [t["kept"] for t in json.loads(again.output)["trials"]] == [True, True, False]


def test_a_folder_that_is_no_import_is_refused_and_force_replaces(tmp_path: Path) -> None:
    bags = _small_bags(tmp_path / "bags", 1)
    imap = _map(tmp_path / "bags")
    out = tmp_path / "data"
    out.mkdir()
    (out / "notes.txt").write_text("mine")
    result = runner.invoke(app, ["import", "bag", str(bags[0]), str(out), "--map", str(imap)])
    assert result.exit_code != 0 and "holds no earlier import" in result.output
    assert (out / "notes.txt").exists()
    result = runner.invoke(app, ["import", "bag", str(bags[0]), str(out), "--map", str(imap),
                                 "--force", "--quiet"])  # fmt: skip
    assert result.exit_code == 0 and not (out / "notes.txt").exists()


# --------------------------------------------------------------------------- error lines


def _one_line(result, *needles: str) -> str:  # type: ignore[no-untyped-def]
    assert result.exit_code != 0, result.output
    lines = result.output.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error:"), result.output
    for needle in needles:
        assert needle in lines[0], lines[0]
    return lines[0]


def test_errors_name_the_map_as_given(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.chdir(tmp_path)
    bag = write_bag(tmp_path / "session.bag", content(n=12, size=16), ros=1)
    line = _one_line(
        runner.invoke(app, ["import", "bag", str(bag), "out"]),
        "session.bag", "the shipped map realsense_ros", "trials.csv",
    )  # fmt: skip
    assert str(tmp_path / "realsense_ros.yaml") not in line
    (tmp_path / "maps").mkdir()
    bad = tmp_path / "maps" / "walker.yaml"
    bad.write_text("labels:\n  joy: {dead_zone: 1.5}\n")
    _one_line(runner.invoke(app, ["import", "bag", str(bag), "out", "--map", "maps/walker.yaml"]),
              "error: maps/walker.yaml: labels.joy.dead_zone")  # fmt: skip


def test_the_shipped_pattern_takes_p_id_t_n_and_asks_for_the_rest(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    from walkintent.importers.mapping import load_map
    from walkintent.importers.trials import trial_specs

    monkeypatch.chdir(tmp_path)
    bag = write_bag(tmp_path / "P101_T01.bag", content(n=12, size=16), ros=1)
    line = _one_line(runner.invoke(app, ["import", "bag", str(bag), "out"]),
                     "P101_T01.bag", "no turn, radius, speed_mps", "trials CSV")  # fmt: skip
    assert "participant" not in line.split("no ")[1].split(" for")[0]  # the name gave it
    (tmp_path / "trials.csv").write_text(
        "source,participant,turn,radius,speed_mps\nP101_T01.bag,101,left,tight,0.5\n"
    )
    imap = load_map("realsense_ros")
    from dataclasses import replace

    imap = replace(imap, trials=replace(imap.trials, csv=tmp_path / "trials.csv"))
    (spec,) = trial_specs([bag], imap)
    assert (spec.trial_id, spec.participant, spec.turn) == ("P101_T01", 101, "left")


def test_drop_columns_add_up_with_unpaired_frames(tmp_path: Path) -> None:
    n = 60
    c = content(n=n, size=16, seed=4)
    gone = np.array([10, 11, 30])  # the camera never delivered these colour frames
    keep = np.setdiff1d(np.arange(n), gone)
    c.rgb, c.rgb_t, c.joy, c.vel = c.rgb[keep], c.rgb_t[keep], c.joy[keep], c.vel[keep]
    no_depth = [20, 40]  # delivered, but their depth frames are missing
    c.depth = np.delete(c.depth, no_depth, axis=0)
    c.depth_t = np.delete(c.depth_t, no_depth)
    bag = write_bag(tmp_path / "a.bag", c, ros=1)
    result = runner.invoke(app, ["import", "bag", str(bag), str(tmp_path / "d"), "--map",
                                 str(write_map(tmp_path / "m.yaml")), "--json"])  # fmt: skip
    assert result.exit_code == 0, result.output
    (row,) = json.loads(result.output)["trials"]
    assert (row["dropped"], row["unmatched"]) == (3, 2)
    assert row["frames"] + row["unmatched"] + row["dropped"] == n


def test_print_topics_never_cuts_a_topic_name(tmp_path: Path) -> None:
    long = "/camera/aligned_depth_to_color/image_raw_with_a_long_namespace/of_this_walker"
    c = content(n=8, size=16, topics={**TOPICS, "depth": long})
    bag = write_bag(tmp_path / "a.bag", c, ros=1)
    result = runner.invoke(app, ["import", "bag", str(bag), "--print-topics"],
                           env={"COLUMNS": "80"})  # fmt: skip
    assert result.exit_code == 0, result.output
    assert long in result.output and "sensor_msgs/msg/CameraInfo" in result.output
    assert "--json" in result.output
