"""The run folder owns its state and records its data: commands reuse the run's dataset."""

from __future__ import annotations

import json
import os
import shutil
import socket
from pathlib import Path

import pytest
import torch
from test_training import tiny_config

from walkintent.errors import ConfigError, OutputExistsError, WalkIntentError
from walkintent.replay.folder import replay_folder
from walkintent.replay.run import run_replay
from walkintent.run.fit import evaluate_run, fit
from walkintent.run.folder import RunFolder
from walkintent.run.recipe import load_classifier


@pytest.fixture(scope="module")
def own_data(tiny_synthetic: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A private copy of the tiny dataset, so this module may change it."""
    copy = tmp_path_factory.mktemp("own") / "data"
    shutil.copytree(tiny_synthetic, copy)
    return copy


@pytest.fixture(scope="module")
def run(own_data: Path, tmp_path_factory: pytest.TempPathFactory) -> RunFolder:
    out = tmp_path_factory.mktemp("runs") / "a2"
    fit(tiny_config(**{"trainer.max_epochs": 1}), data_dir=own_data, out=out, progress=False)
    return RunFolder(out)


def _default_dataset_was_generated() -> bool:
    home = Path(os.environ["WALKINTENT_HOME"])
    return any(home.glob("synthetic-*"))


@pytest.mark.slow
def test_a_finished_run_records_what_it_was_made_from(run: RunFolder, own_data: Path) -> None:
    assert run.state() == "finished"
    record = run.record()
    assert record["state"] == "finished"
    assert record["dataset"]["path"] == str(own_data.resolve())
    from walkintent.data.format import open_dataset

    assert record["dataset"]["fingerprint"] == open_dataset(own_data).fingerprint()
    assert record["split"] == {"train": [1], "val": [2], "test": [3]}
    assert record["seed"] == 3
    assert set(record["versions"]) == {"walkintent", "torch", "lightning"}
    assert record["versions"]["torch"] == torch.__version__
    assert run.config()["trainer"]["max_epochs"] == 1


@pytest.mark.slow
def test_test_uses_the_runs_dataset_without_data(run: RunFolder) -> None:
    again = evaluate_run(run.path, progress=False)
    assert again["confusion"] == run.metrics()["test"]["confusion"]
    assert not _default_dataset_was_generated()


@pytest.mark.slow
def test_a_changed_or_missing_dataset_is_a_clear_error(run: RunFolder, own_data: Path) -> None:
    info = own_data / "dataset.json"
    original = info.read_text()
    data = json.loads(original)
    data["camera"]["depth_scale_mm"] = 2.0 * data["camera"]["depth_scale_mm"]
    info.write_text(json.dumps(data))
    try:
        with pytest.raises(ConfigError, match="has changed since"):
            evaluate_run(run.path, progress=False)
    finally:
        info.write_text(original)
    assert run.dataset() == own_data.resolve()  # the same content again: accepted
    moved = own_data.with_name("moved")
    own_data.rename(moved)
    try:
        with pytest.raises(ConfigError, match="missing now; pass --data"):
            evaluate_run(run.path, progress=False)
        # --data wins over the record, without any check against it
        assert run.dataset(moved) == moved
    finally:
        moved.rename(own_data)


@pytest.mark.slow
def test_a_run_that_failed_before_its_first_checkpoint_does_not_block(
    own_data: Path, tmp_path: Path
) -> None:
    out = tmp_path / "run"
    with pytest.raises(WalkIntentError, match="unknown model"):
        fit(tiny_config(**{"model.name": "nope"}), data_dir=own_data, out=out, progress=False)
    folder = RunFolder(out)
    assert folder.state() == "failed"
    assert "unknown model" in folder.record()["error"]
    assert folder.replaceable()
    # the corrected command runs without --force
    fit(tiny_config(**{"trainer.max_epochs": 1}), data_dir=own_data, out=out, progress=False)
    assert folder.state() == "finished"


def test_bad_data_leaves_nothing_behind(tmp_path: Path) -> None:
    out = tmp_path / "run"
    with pytest.raises(WalkIntentError, match="does not exist"):
        fit(tiny_config(), data_dir=tmp_path / "nowhere", out=out, progress=False)
    assert not out.exists()


def test_state_follows_the_files(tmp_path: Path) -> None:
    folder = RunFolder(tmp_path / "r")
    assert folder.state() == "new" and folder.replaceable()
    folder.path.mkdir()
    folder.config_file.write_text("name: r\n")
    assert folder.state() == "interrupted"  # a run of an older walkintent, without run.json
    alive = {"state": "running", "pid": os.getppid(), "host": socket.gethostname()}
    folder.record_file.write_text(json.dumps(alive))
    assert folder.state() == "running"
    dead = {**alive, "pid": 2**22 + 17}  # above the default pid_max: no such process
    folder.record_file.write_text(json.dumps(dead))
    assert folder.state() == "interrupted"
    (folder.checkpoints_dir).mkdir()
    (folder.checkpoints_dir / "last.ckpt").write_bytes(b"x")
    assert not folder.replaceable()  # an interrupted run with a checkpoint is worth keeping
    folder.metrics_file.write_text("{}")
    assert folder.state() == "finished"


def test_an_unfinished_run_cannot_be_read_as_finished(tmp_path: Path) -> None:
    folder = RunFolder(tmp_path)
    (tmp_path / "config.yaml").write_text("name: x\n")
    with pytest.raises(ConfigError, match="has not finished"):
        load_classifier(folder)
    with pytest.raises(ConfigError, match="not a run folder"):
        RunFolder(tmp_path / "nothing").metrics()


def test_a_replay_folder_of_the_old_name_is_still_found(tmp_path: Path) -> None:
    """simulate-trials writes <run>/replay; a run (or study) folder that holds only the older
    simulation/ is read there, by RunFolder, by replay_folder and by the command itself."""
    run = RunFolder(tmp_path)
    assert run.replay_dir == tmp_path / "replay"
    assert replay_folder(tmp_path, "-a2") == tmp_path / "replay-a2"
    (tmp_path / "simulation").mkdir()
    (tmp_path / "simulation-a2").mkdir()
    (tmp_path / "simulation" / "summary.json").write_text("{}")
    assert run.replay_dir == tmp_path / "simulation"
    assert replay_folder(tmp_path, "-a2") == tmp_path / "simulation-a2"
    with pytest.raises(OutputExistsError, match="simulation"):
        run_replay(tmp_path)  # found: a finished replay is not overwritten without force
    (tmp_path / "replay").mkdir()
    assert run.replay_dir == tmp_path / "replay"  # both: the current name wins
