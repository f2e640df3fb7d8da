"""Faults during fit: a kill right after (or during) a checkpoint, a resume from it, unreadable
checkpoints, stale temporary files, a full disk and a read-only run folder.

The kills are real: the fit runs in a subprocess that SIGKILLs itself right after writing
``last.ckpt`` at a chosen epoch (or half-way through writing it), so nothing of Lightning's
exception handling or the loggers' ``finalize`` runs.
"""

from __future__ import annotations

import csv
import errno
import json
import os
import re
import shutil
import signal
import subprocess
import sys
import warnings
from pathlib import Path
from typing import Any

import pytest
import torch
from conftest import tiny_fit_options
from typer.testing import CliRunner
from walkintent_cli.main import app

from walkintent import atomic
from walkintent.callbacks.checkpoint_io import (
    RESUME_KEYS,
    AtomicCheckpointIO,
    ResumeWarning,
    resumable_checkpoint,
)
from walkintent.errors import ConfigError

TESTS = Path(__file__).resolve().parent
EPOCHS = 4
#: A learning rate high enough for the training loss to rise now and then, and no patience:
#: the plateau scheduler halves the learning rate during these few epochs.
OVERRIDES = {
    "trainer.max_epochs": EPOCHS,
    "optim.lr": 0.05,
    "optim.lr_patience": 0,
    "trainer.limit_val_batches": 2,
}

CHILD = r"""
import json, os, signal, sys
sys.path.insert(0, sys.argv[1])
args = json.loads(sys.argv[2])
from test_training import tiny_config
from walkintent import atomic
from walkintent.callbacks.checkpoint_io import AtomicCheckpointIO
from walkintent.run.fit import fit

kill = args["kill"]
if kill is not None:
    save = AtomicCheckpointIO.save_checkpoint

    def save_then_die(self, checkpoint, path, storage_options=None):
        if os.path.basename(path) != "last.ckpt" or checkpoint["epoch"] != kill["epoch"]:
            return save(self, checkpoint, path, storage_options)
        if kill["during"]:
            write_all = atomic._write_all

            def half_then_die(handle, data):
                write_all(handle, data[: len(data) // 2])
                handle.flush()
                os.fsync(handle.fileno())
                os.kill(os.getpid(), signal.SIGKILL)

            atomic._write_all = half_then_die
        save(self, checkpoint, path, storage_options)
        os.kill(os.getpid(), signal.SIGKILL)

    AtomicCheckpointIO.save_checkpoint = save_then_die
fit(tiny_config(**args["overrides"]), data_dir=args["data"], out=args["out"],
    resume=args["resume"], progress=False)
"""


def run_child(child: str, args: dict[str, Any], *, may_die: bool) -> int:
    """Run ``child`` (Python source) in a fresh interpreter with the tests folder and ``args``
    (JSON) as its arguments; its exit code, which must be 0 unless it ``may_die`` (a kill)."""
    done = subprocess.run(
        [sys.executable, "-c", child, str(TESTS), json.dumps(args)],
        capture_output=True,
        text=True,
        timeout=900,
        env={**os.environ, "PYTHONWARNINGS": "ignore"},
    )
    if not may_die:
        assert done.returncode == 0, done.stderr[-4000:]
    return done.returncode


def _fit_in_child(
    data: Path, out: Path, *, resume: bool = False, kill: dict[str, Any] | None = None
) -> int:
    args = {"overrides": OVERRIDES, "data": str(data), "out": str(out), "resume": resume}
    args["kill"] = kill
    return run_child(CHILD, args, may_die=kill is not None)


def _checkpoint(path: Path) -> dict[str, Any]:
    return torch.load(path, map_location="cpu", weights_only=True)


def _rows(log_csv: Path) -> list[dict[str, str]]:
    with log_csv.open(newline="") as handle:
        return [{k: v for k, v in row.items() if v != ""} for row in csv.DictReader(handle)]


def _epoch_lrs(log_csv: Path) -> list[float]:
    """The learning rate of each epoch, as LearningRateMonitor logged it at its start."""
    return [float(r["lr-SGD"]) for r in _rows(log_csv) if "lr-SGD" in r]


def _train_rows(rows: list[dict[str, str]]) -> list[dict[str, str]]:
    return [r for r in rows if "train/loss" in r]


def _stale_temps(folder: Path) -> list[Path]:
    return [p for p in folder.rglob(".*") if atomic.is_temp_name(p.name)]


@pytest.fixture(scope="module")
def killed_twice(tiny_synthetic: Path, tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    """An uninterrupted fit, and the same fit killed twice and resumed to its end.

    The first kill comes right after epoch k's ``last.ckpt`` was written, where k is an epoch
    after which the uninterrupted run halved its learning rate (so a resume that loses that
    scheduler step trains on at another rate); the second comes half-way through writing epoch
    k+1's ``last.ckpt``.
    """
    root = tmp_path_factory.mktemp("faults")
    reference = root / "uninterrupted"
    _fit_in_child(tiny_synthetic, reference)
    lrs = _epoch_lrs(reference / "logs" / "metrics.csv")
    assert len(lrs) == EPOCHS, lrs
    drops = [e for e in range(EPOCHS - 1) if lrs[e + 1] < lrs[e]]
    assert drops, f"the plateau scheduler never fired ({lrs}): the test would test nothing"
    k = drops[0]
    assert k + 1 < EPOCHS

    run = root / "killed"
    seen: dict[str, Any] = {"k": k, "reference": reference, "run": run, "lrs": lrs}
    rc = _fit_in_child(tiny_synthetic, run, kill={"epoch": k, "during": False})
    assert rc == -signal.SIGKILL
    last = run / "checkpoints" / "last.ckpt"
    seen["first_kill_epoch"] = _checkpoint(last)["epoch"]
    seen["rows_at_first_kill"] = _rows(run / "logs" / "metrics.csv")
    snapshot = root / "snapshot"
    shutil.copytree(run, snapshot)

    rc = _fit_in_child(tiny_synthetic, run, resume=True, kill={"epoch": k + 1, "during": True})
    assert rc == -signal.SIGKILL
    seen["second_kill_epoch"] = _checkpoint(last)["epoch"]
    seen["temps_at_second_kill"] = [p.name for p in _stale_temps(run)]

    _fit_in_child(tiny_synthetic, run, resume=True)
    # The finished run moves aside; the folder as the first kill left it takes its path again
    # (a checkpoint records its folder: ModelCheckpoint restores its state only there).
    seen["run"] = run.rename(root / "resumed")
    shutil.copytree(snapshot, run)
    seen["after_first_kill"] = run
    return seen


@pytest.mark.slow
def test_resumed_scheduler_state_equals_the_uninterrupted_run(killed_twice: dict[str, Any]) -> None:
    reference = _checkpoint(killed_twice["reference"] / "checkpoints" / "last.ckpt")
    resumed = _checkpoint(killed_twice["run"] / "checkpoints" / "last.ckpt")
    assert resumed["epoch"] == reference["epoch"] == EPOCHS - 1
    want, got = reference["lr_schedulers"], resumed["lr_schedulers"]
    assert len(want) == len(got) == 1
    for key in ("num_bad_epochs", "best", "last_epoch", "_last_lr", "cooldown_counter"):
        assert got[0][key] == want[0][key], key
    assert got[0] == want[0]
    lrs = [g["lr"] for g in resumed["optimizer_states"][0]["param_groups"]]
    assert lrs == [g["lr"] for g in reference["optimizer_states"][0]["param_groups"]]
    run_lrs = _epoch_lrs(killed_twice["run"] / "logs" / "metrics.csv")
    assert run_lrs == killed_twice["lrs"]


@pytest.mark.slow
def test_resumed_weights_equal_the_uninterrupted_run_bit_for_bit(
    killed_twice: dict[str, Any],
) -> None:
    reference = _checkpoint(killed_twice["reference"] / "checkpoints" / "last.ckpt")
    resumed = _checkpoint(killed_twice["run"] / "checkpoints" / "last.ckpt")
    assert reference["state_dict"].keys() == resumed["state_dict"].keys()
    differ = [
        k
        for k, v in reference["state_dict"].items()
        if not torch.equal(v, resumed["state_dict"][k])
    ]
    assert not differ, f"{len(differ)} of {len(reference['state_dict'])} tensors differ"
    momentum_want = reference["optimizer_states"][0]["state"]
    momentum_got = resumed["optimizer_states"][0]["state"]
    assert momentum_want.keys() == momentum_got.keys()
    for index, state in momentum_want.items():
        assert torch.equal(state["momentum_buffer"], momentum_got[index]["momentum_buffer"])


@pytest.mark.slow
def test_a_kill_right_after_a_checkpoint_keeps_that_epochs_log_rows(
    killed_twice: dict[str, Any],
) -> None:
    k = killed_twice["k"]
    assert killed_twice["first_kill_epoch"] == k
    # On disk at the kill: the train and validation rows of every epoch up to k.
    at_kill = killed_twice["rows_at_first_kill"]
    assert [r["epoch"] for r in _train_rows(at_kill)] == [str(e) for e in range(k + 1)]
    assert [r["epoch"] for r in at_kill if "val/loss" in r] == [str(e) for e in range(k + 1)]
    # After the resumes, the log is the uninterrupted run's, row for row.
    want = _rows(killed_twice["reference"] / "logs" / "metrics.csv")
    got = _rows(killed_twice["run"] / "logs" / "metrics.csv")
    assert [r["epoch"] for r in _train_rows(got)] == [str(e) for e in range(EPOCHS)]
    assert got == want
    # Each train row has its epoch's last step, as the validation row (and Lightning's rows).
    val_steps = {r["epoch"]: r["step"] for r in got if "val/loss" in r}
    assert {r["epoch"]: r["step"] for r in _train_rows(got)} == val_steps


@pytest.mark.slow
def test_a_kill_during_a_checkpoint_write_keeps_the_previous_one(
    killed_twice: dict[str, Any],
) -> None:
    k = killed_twice["k"]
    # The half-written checkpoint was a temporary file beside last.ckpt, which stayed whole.
    assert killed_twice["second_kill_epoch"] == k
    assert any(n.startswith(".last.ckpt.") for n in killed_twice["temps_at_second_kill"])
    # The next run of the folder removed it.
    assert _stale_temps(killed_twice["run"]) == []
    assert (killed_twice["run"] / "metrics.json").is_file()


@pytest.mark.slow
def test_resume_falls_back_when_last_checkpoint_is_truncated(killed_twice: dict[str, Any]) -> None:
    run = killed_twice["after_first_kill"]
    last = run / "checkpoints" / "last.ckpt"
    data = last.read_bytes()
    last.write_bytes(data[: len(data) // 3])  # what a copy across file systems left
    (run / "checkpoints" / ".last.ckpt.abcd1234.tmp").write_bytes(data[:100])
    best = sorted((run / "checkpoints").glob("best-*.ckpt"))
    assert best
    result = CliRunner().invoke(app, ["fit", "--resume", "--out", str(run), "--quiet"])
    assert result.exit_code == 0, result.output
    warned = [line for line in result.output.splitlines() if line.startswith("warning:")]
    # the folder is a kill -9's: its run.lock names the dead pid, taken over with a note
    stale = [line for line in warned if "taking over the lock of pid" in line]
    assert len(stale) == 1, result.output
    warned = [line for line in warned if line not in stale]
    assert len(warned) == 1, result.output
    assert re.search(r"last\.ckpt does not load \(.*\); resuming from .*/best-\d+\.ckpt", warned[0])
    assert "test acc" in result.output
    assert _stale_temps(run) == []
    assert _checkpoint(last)["epoch"] == EPOCHS - 1
    # The log holds each epoch once: the rows after the older checkpoint were logged again.
    train_rows = _train_rows(_rows(run / "logs" / "metrics.csv"))
    assert [r["epoch"] for r in train_rows] == [str(e) for e in range(EPOCHS)]


# --------------------------------------------------------------------------- the choice


def _fake_checkpoint(path: Path, *, keys: tuple[str, ...] = RESUME_KEYS, mtime: int = 0) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    torch.save({k: [] if k != "state_dict" else {"w": torch.ones(3)} for k in keys}, path)
    if mtime:
        os.utime(path, ns=(mtime, mtime))
    return path


def test_last_checkpoint_is_chosen_when_it_loads(tmp_path: Path) -> None:
    last = _fake_checkpoint(tmp_path / "last.ckpt", mtime=10**18)
    _fake_checkpoint(tmp_path / "best-003.ckpt", mtime=2 * 10**18)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert resumable_checkpoint(tmp_path) == last
        assert resumable_checkpoint(tmp_path / "missing") is None


def test_unreadable_checkpoints_are_skipped_newest_first(tmp_path: Path) -> None:
    (tmp_path / "last.ckpt").write_bytes(b"PK\x03\x04 truncated")
    _fake_checkpoint(tmp_path / "best-001.ckpt", mtime=1 * 10**18)
    newest = _fake_checkpoint(tmp_path / "best-002.ckpt", mtime=3 * 10**18)
    weights_only = _fake_checkpoint(
        tmp_path / "best-004.ckpt", keys=("state_dict",), mtime=4 * 10**18
    )
    with pytest.warns(ResumeWarning) as caught:
        assert resumable_checkpoint(tmp_path) == newest
    message = str(caught[0].message)
    assert f"{tmp_path / 'last.ckpt'} does not load" in message
    assert f"{weights_only} lacks " in message and "optimizer_states" in message
    assert message.endswith(f"resuming from {newest} instead")


def test_no_loadable_checkpoint_is_an_error_naming_each(tmp_path: Path) -> None:
    (tmp_path / "last.ckpt").write_bytes(b"")
    with pytest.raises(ConfigError, match="no checkpoint in .* can be resumed from") as caught:
        resumable_checkpoint(tmp_path)
    assert f"{tmp_path / 'last.ckpt'} does not load" in str(caught.value)


# --------------------------------------------------------------------------- stale temporaries


def test_remove_stale_temps_removes_only_temporary_names(tmp_path: Path) -> None:
    stale = [
        tmp_path / ".last.ckpt.abcd1234.tmp",
        tmp_path / ".model.x1_y2z3w.tmp.ts",
        tmp_path / "logs" / ".metrics.csv.k2j3h4g5.tmp",
        tmp_path / "segmentation" / "checkpoints" / ".best-002.ckpt.0a1b2c3d.tmp",
    ]
    kept = [
        tmp_path / "last.ckpt",
        tmp_path / ".hidden",
        tmp_path / "notes.tmp",
        tmp_path / ".x.tmp",
        tmp_path / ".last.ckpt.short.tmp",
    ]
    for path in stale + kept:
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text("x")
    removed = atomic.remove_stale_temps(tmp_path)
    assert sorted(removed) == sorted(stale)
    assert all(p.exists() for p in kept) and not any(p.exists() for p in stale)


def test_remove_stale_temps_can_keep_to_some_final_names(tmp_path: Path) -> None:
    model, ckpt = tmp_path / ".model.abcd1234.tmp.ts", tmp_path / ".last.ckpt.abcd1234.tmp"
    model.write_text("x")
    ckpt.write_text("x")
    (tmp_path / "sub").mkdir()
    (tmp_path / "sub" / ".model.abcd1234.tmp.ts").write_text("x")
    assert atomic.remove_stale_temps(tmp_path, recursive=False, finals=["model.ts"]) == [model]
    assert ckpt.exists() and (tmp_path / "sub" / ".model.abcd1234.tmp.ts").exists()


def test_export_removes_what_a_killed_export_left(tmp_path: Path) -> None:
    from walkintent.export import export_model

    stale = atomic.temp_beside(tmp_path / "model.ts", keep_suffix=True)
    assert stale.name.startswith(".model.") and stale.name.endswith(".tmp.ts")
    net = torch.nn.Sequential(torch.nn.Conv2d(3, 4, 3), torch.nn.AdaptiveAvgPool2d(1))
    net.append(torch.nn.Flatten())
    export_model(net, torch.rand(2, 3, 16, 16), tmp_path, {"image_size": 16}, ["torchscript"])
    assert not stale.exists() and (tmp_path / "model.ts").is_file()
    assert _stale_temps(tmp_path) == []


# --------------------------------------------------------------------------- OS errors


def test_checkpoint_io_is_atomic_on_a_full_disk(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    final = tmp_path / "last.ckpt"
    final.write_bytes(b"the previous checkpoint")

    def half_then_full(handle: Any, data: Any) -> None:
        handle.write(bytes(data[:10]))
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

    monkeypatch.setattr(atomic, "_write_all", half_then_full)
    with pytest.raises(OSError) as caught:
        AtomicCheckpointIO().save_checkpoint({"w": torch.ones(100)}, final)
    assert caught.value.errno == errno.ENOSPC and caught.value.filename == str(final)
    assert final.read_bytes() == b"the previous checkpoint"
    assert _stale_temps(tmp_path) == []


TINY_FIT = tiny_fit_options(max_epochs=1)


def _one_error_line(output: str) -> str:
    assert "Traceback" not in output, output
    errors = [line for line in output.splitlines() if line.startswith("error:")]
    assert len(errors) == 1, output
    return errors[0]


@pytest.mark.slow
def test_full_disk_during_fit_is_one_error_line(
    tiny_synthetic: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    write_all = atomic._write_all

    def full_for_checkpoints(handle: Any, data: Any) -> None:
        if ".ckpt." not in Path(handle.name).name:
            return write_all(handle, data)
        handle.write(bytes(data[: len(data) // 2]))
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

    monkeypatch.setattr(atomic, "_write_all", full_for_checkpoints)
    run = tmp_path / "run"
    args = ["fit", *TINY_FIT, "--data", str(tiny_synthetic), "--out", str(run)]
    result = CliRunner().invoke(app, args)
    assert result.exit_code == 2  # an OS error is bad input (docs/commands.md's exit table)
    line = _one_error_line(result.output)
    assert line.startswith(f"error: {run / 'checkpoints'}") and line.endswith(
        ".ckpt: " + os.strerror(errno.ENOSPC)
    )
    assert not list((run / "checkpoints").glob("*.ckpt"))  # no half-written checkpoint
    assert _stale_temps(run) == []


def _writable(folder: Path) -> bool:
    probe = folder / ".probe"
    try:
        probe.write_text("x")
    except OSError:
        return False
    probe.unlink()
    return True


@pytest.fixture
def read_only_folder(tmp_path: Path):  # type: ignore[no-untyped-def]
    """An empty folder no one can write into (root ignores the mode: a read-only bind mount)."""
    folder = tmp_path / "read-only"
    folder.mkdir()
    folder.chmod(0o555)
    mounted = False
    if _writable(folder):
        mount = shutil.which("mount")
        commands = [["--bind", str(folder), str(folder)], ["-o", "remount,bind,ro", str(folder)]]
        for command in commands:
            done = subprocess.run([mount or "mount", *command], capture_output=True)
            if done.returncode != 0:
                if mounted:
                    subprocess.run(["umount", str(folder)], check=False)
                folder.chmod(0o755)
                pytest.skip("cannot make a read-only folder here (root, and no mount)")
            mounted = True
    try:
        yield folder
    finally:
        if mounted:
            subprocess.run(["umount", str(folder)], check=False)
        folder.chmod(0o755)


def test_read_only_run_folder_is_one_error_line(
    tiny_synthetic: Path, read_only_folder: Path
) -> None:
    args = ["fit", *TINY_FIT, "--data", str(tiny_synthetic), "--out", str(read_only_folder)]
    result = CliRunner().invoke(app, args)
    assert result.exit_code == 2
    line = _one_error_line(result.output)
    assert line.startswith(f"error: {read_only_folder}")
    assert line.endswith(("Permission denied", "Read-only file system")), line
    assert list(read_only_folder.iterdir()) == []


def test_user_errors_print_one_line_per_os_error_and_walkintent_warnings() -> None:
    import typer
    from walkintent_cli.errors import user_errors

    def failing(error: OSError) -> typer.Typer:
        one = typer.Typer()

        @one.command()
        @user_errors
        def command() -> None:
            message = "last.ckpt does not load; resuming from best-001.ckpt"
            warnings.warn(message, ResumeWarning, stacklevel=1)
            raise error

        return one

    full = OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
    denied = PermissionError(errno.EACCES, os.strerror(errno.EACCES), "/runs/a/config.yaml")
    for error, line in [
        (full, "error: No space left on device"),
        (denied, "error: /runs/a/config.yaml: Permission denied"),
    ]:
        result = CliRunner().invoke(failing(error), [])
        assert result.exit_code == 2  # bad input, as docs/commands.md's table says
        assert result.output.splitlines() == [
            "warning: last.ckpt does not load; resuming from best-001.ckpt",
            line,
        ]
