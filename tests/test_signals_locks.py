"""Runs under a scheduler: SIGTERM / SIGINT end a fit interrupted and resumable, a run folder
is locked for the whole fit, and every command ends with the documented exit status.

The signals are real: the fit runs in a subprocess (the CLI, as a scheduler starts it) that
pauses at a chosen point and writes a marker file; the test then sends the signal.
"""

from __future__ import annotations

import errno
import json
import os
import shutil
import signal
import socket
import subprocess
import sys
import time
import warnings
from pathlib import Path
from typing import Any

import pytest
import torch
import typer
from conftest import tiny_fit_options
from typer.testing import CliRunner
from walkintent_cli.errors import user_errors
from walkintent_cli.main import app

from walkintent.errors import ConfigError, WalkIntentError
from walkintent.interrupt import Interrupted, signals_raise
from walkintent.run_lock import LOCK_NAME, RunLockedError, StaleLockWarning, hold_run_lock

TESTS = Path(__file__).resolve().parent

#: A tiny CLI fit: 2 epochs of 2 batches of 32x32 images.
FIT = ["fit", *tiny_fit_options(max_epochs=2)]

#: The CLI in a fresh interpreter; ``pause_epoch``: stop at the first batch of that epoch
#: (after the previous epoch's checkpoints), ``pause_in_lock``: right after taking the run
#: folder's lock, before anything is written; either writes ``marker`` and sleeps.
CHILD = r"""
import json, os, sys, time
args = json.loads(sys.argv[1])

def pause():
    with open(args["marker"] + ".tmp", "w") as handle:
        handle.write(str(os.getpid()))
    os.replace(args["marker"] + ".tmp", args["marker"])
    time.sleep(300)

if args.get("pause_epoch") is not None:
    import lightning.pytorch as L
    import walkintent.run.fit as training

    class Pause(L.Callback):
        def on_train_batch_start(self, trainer, pl_module, batch, batch_idx):
            if trainer.current_epoch == args["pause_epoch"] and batch_idx == 0:
                pause()

    training.focus_callbacks = lambda *a, **k: [Pause()]
if args.get("pause_in_lock"):
    import walkintent.run.fit as training

    open_run = training._open_run

    def paused(*a, **k):
        pause()
        return open_run(*a, **k)

    training._open_run = paused
from walkintent_cli.main import app
app(args["argv"], prog_name="walkintent")
"""


def _child(argv: list[str], **pause: Any) -> subprocess.Popen[str]:
    # warnings as a user has them: --quiet, not the environment, keeps stderr to our lines
    env = {k: v for k, v in os.environ.items() if k != "PYTHONWARNINGS"}
    return subprocess.Popen(
        [sys.executable, "-c", CHILD, json.dumps({"argv": argv, **pause})],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=env,
    )


def _wait_for(marker: Path, child: subprocess.Popen[str], timeout: float = 600) -> None:
    deadline = time.monotonic() + timeout
    while not marker.is_file():
        if child.poll() is not None:
            out, err = child.communicate()
            raise AssertionError(f"the child ended ({child.returncode}) before pausing: {err}")
        assert time.monotonic() < deadline, "the child never paused"
        time.sleep(0.2)


def _finish(child: subprocess.Popen[str]) -> tuple[int, str, str]:
    out, err = child.communicate(timeout=600)
    return child.returncode, out, err


def _run(argv: list[str]) -> tuple[int, str, str]:
    return _finish(_child(argv))


def _lines(text: str) -> list[str]:
    return [line for line in text.splitlines() if line.strip()]


def _last(run: Path) -> dict[str, Any]:
    return torch.load(run / "checkpoints" / "last.ckpt", map_location="cpu", weights_only=True)


def _dead_pid() -> int:
    done = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"],
                          capture_output=True, text=True, check=True)  # fmt: skip
    return int(done.stdout)


# --------------------------------------------------------------------------- signals


def test_a_signal_becomes_interrupted_with_the_shells_exit_status() -> None:
    before = signal.getsignal(signal.SIGTERM)
    for signum, code in ((signal.SIGTERM, 143), (signal.SIGINT, 130)):
        with pytest.raises(Interrupted) as caught, signals_raise():
            os.kill(os.getpid(), signum)
            time.sleep(5)  # the handler raises at the next instruction
        assert caught.value.signum == signum and caught.value.exit_code == code
        assert str(caught.value) == f"interrupted by {signal.Signals(signum).name}"
    assert signal.getsignal(signal.SIGTERM) is before


def test_only_the_first_signal_raises_while_it_is_handled() -> None:
    cleaned = False
    with pytest.raises(Interrupted), signals_raise():
        try:
            os.kill(os.getpid(), signal.SIGTERM)
            time.sleep(5)
        finally:
            os.kill(os.getpid(), signal.SIGTERM)  # a second one, during the clean-up
            time.sleep(0.1)
            cleaned = True
    assert cleaned


def _signalled_app(action: str) -> typer.Typer:
    one = typer.Typer()

    @one.command()
    @user_errors
    def command() -> None:
        if action == "sigterm":
            os.kill(os.getpid(), signal.SIGTERM)
            time.sleep(5)
        elif action == "sigint":
            os.kill(os.getpid(), signal.SIGINT)
            time.sleep(5)
        elif action == "keyboard":
            raise KeyboardInterrupt
        elif action == "user":
            raise WalkIntentError("data/: something the user can fix")
        elif action == "os":
            raise IsADirectoryError(errno.EISDIR, os.strerror(errno.EISDIR), "runs/a")
        elif action == "full":
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC), "runs/a/last.ckpt")

    return one


@pytest.mark.parametrize(
    ("action", "code", "line"),
    [
        ("sigterm", 143, "interrupted by SIGTERM"),
        ("sigint", 130, "interrupted by SIGINT"),
        ("keyboard", 130, "interrupted by SIGINT"),
        ("user", 2, "error: data/: something the user can fix"),
        ("os", 2, "error: runs/a: Is a directory"),
        ("full", 2, "error: runs/a/last.ckpt: No space left on device"),
    ],
)
def test_exit_status_follows_the_documented_table(action: str, code: int, line: str) -> None:
    result = CliRunner().invoke(_signalled_app(action), [])
    assert result.exit_code == code, result.output
    assert _lines(result.output) == [line]


def test_each_interruption_detail_belongs_to_a_command() -> None:
    from walkintent_cli.errors import INTERRUPTED_DETAIL

    def callbacks(group: Any) -> set[str]:
        names = set()
        for command in group.commands.values():
            if hasattr(command, "commands"):
                names |= callbacks(command)
            else:
                names.add(command.callback.__name__)
        return names

    known = callbacks(typer.main.get_command(app))
    assert set(INTERRUPTED_DETAIL) <= known, set(INTERRUPTED_DETAIL) - known
    assert {"simulate_trials", "study", "bag", "video"} <= set(INTERRUPTED_DETAIL)


# --------------------------------------------------------------------------- the run lock


HOLD = r"""
import sys, time
from walkintent.run_lock import hold_run_lock
with hold_run_lock(sys.argv[1]):
    print("locked", flush=True)
    time.sleep(300)
"""


def _holder(folder: Path) -> subprocess.Popen[str]:
    holder = subprocess.Popen([sys.executable, "-c", HOLD, str(folder)], stdout=subprocess.PIPE,
                              text=True)  # fmt: skip
    assert holder.stdout is not None and holder.stdout.readline().strip() == "locked"
    return holder


def test_a_held_lock_refuses_a_second_holder_naming_its_pid(tmp_path: Path) -> None:
    holder = _holder(tmp_path / "run")
    try:
        with pytest.raises(RunLockedError, match=f"another walkintent fit \\(pid {holder.pid}"):
            with hold_run_lock(tmp_path / "run"):
                pass
    finally:
        holder.send_signal(signal.SIGTERM)
        holder.wait(timeout=60)
    # the kernel released it with the process: the lock is free, with a note on the dead pid
    with pytest.warns(StaleLockWarning, match=f"taking over the lock of pid {holder.pid}"):
        with hold_run_lock(tmp_path / "run") as lock:
            assert json.loads(lock.read_text())["pid"] == os.getpid()
    assert not (tmp_path / "run" / LOCK_NAME).exists()  # removed at the end of a clean run


def test_a_lock_of_a_killed_process_is_taken_over(tmp_path: Path) -> None:
    holder = _holder(tmp_path / "run")
    holder.kill()  # kill -9: no clean-up runs, run.lock stays with its pid
    holder.wait(timeout=60)
    assert str(holder.pid) in (tmp_path / "run" / LOCK_NAME).read_text()
    with pytest.warns(StaleLockWarning, match=f"pid {holder.pid}, which is no longer running"):
        with hold_run_lock(tmp_path / "run"):
            pass


def test_the_other_ranks_of_a_distributed_fit_take_no_lock(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    with hold_run_lock(tmp_path / "run"):  # rank 0
        monkeypatch.setenv("LOCAL_RANK", "1")  # what Lightning's DDP launcher gives rank 1
        with hold_run_lock(tmp_path / "run"):
            pass
        monkeypatch.setenv("LOCAL_RANK", "0")
        with pytest.raises(RunLockedError):
            with hold_run_lock(tmp_path / "run"):
                pass


def test_a_clean_lock_gives_no_note(tmp_path: Path) -> None:
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        for _ in range(2):
            with hold_run_lock(tmp_path / "run"):
                pass


def test_a_fit_into_a_locked_folder_is_refused_before_anything_is_written(
    tiny_synthetic: Path, tmp_path: Path
) -> None:
    run = tmp_path / "run"
    holder = _holder(run)
    try:
        for extra in ([], ["--force"], ["--resume"]):
            args = [*FIT, "--data", str(tiny_synthetic), "--out", str(run), *extra]
            result = CliRunner().invoke(app, args)
            assert result.exit_code == 2, result.output
            if extra == ["--resume"]:  # nothing to resume is said before the lock is tried
                assert _lines(result.output) == [
                    f"error: {run}: nothing to resume (no config.yaml there)"
                ]
                continue
            assert _lines(result.output) == [
                f"error: {run}: another walkintent fit (pid {holder.pid}, since "
                f"{json.loads((run / LOCK_NAME).read_text())['started']}) is writing into this "
                "run folder; wait for it to end or choose another --out"
            ]
        assert [p.name for p in run.iterdir()] == [LOCK_NAME]
    finally:
        holder.send_signal(signal.SIGTERM)
        holder.wait(timeout=60)


def _interrupted_run_without_checkpoint(data: Path, run: Path) -> None:
    """A run folder as a fit stopped before its first checkpoint leaves it."""
    from test_training import tiny_config

    from walkintent.config import experiment_config
    from walkintent.run.folder import RunFolder
    from walkintent.run.recipe import config_split, open_recordings

    config = experiment_config(tiny_config())
    recordings = open_recordings(data)
    folder = RunFolder(run)
    folder.begin(config, recordings=recordings, split=config_split(config.split, recordings),
                 resume=False)  # fmt: skip
    folder.interrupt("SIGTERM")


def test_resume_without_a_checkpoint_is_an_error_and_a_stale_lock_a_note(
    tiny_synthetic: Path, tmp_path: Path
) -> None:
    run = tmp_path / "run"
    _interrupted_run_without_checkpoint(tiny_synthetic, run)
    assert json.loads((run / "run.json").read_text())["state"] == "interrupted"
    dead = _dead_pid()
    (run / LOCK_NAME).write_text(json.dumps({"pid": dead, "host": socket.gethostname()}))
    result = CliRunner().invoke(app, ["fit", "--resume", "--out", str(run), "--quiet"])
    assert result.exit_code == 2, result.output
    assert _lines(result.output) == [
        f"warning: {run / LOCK_NAME}: taking over the lock of pid {dead}, which is no longer "
        "running (it was killed before it could remove the lock)",
        f"error: {run}: nothing to resume: the run has no checkpoint (it was stopped before its "
        "first epoch ended); run it again without --resume",
    ]
    assert not (run / LOCK_NAME).exists()
    assert (run / "config.yaml").is_file()  # the refusal removed nothing


def test_out_naming_a_file_is_bad_input(tiny_synthetic: Path, tmp_path: Path) -> None:
    file = tmp_path / "notes.txt"
    file.write_text("mine")
    result = CliRunner().invoke(app, [*FIT, "--data", str(tiny_synthetic), "--out", str(file)])
    assert result.exit_code == 2
    assert _lines(result.output) == [
        f"error: {file}: the run folder (--out) is a file, not a folder"
    ]
    result = CliRunner().invoke(app, ["synth", str(file), "--participants", "1", "--quiet"])
    assert result.exit_code == 2, result.output
    assert len(_lines(result.output)) == 1 and result.output.startswith(f"error: {file}")
    assert file.read_text() == "mine"


# --------------------------------------------------------------------------- YAML errors


def test_a_broken_config_yaml_names_file_line_and_column(tmp_path: Path) -> None:
    config = tmp_path / "mine.yaml"
    config.write_text("approach: 2\ntrainer:\n  max_epochs: [1, 2\n  lr: 3\n")
    result = CliRunner().invoke(app, ["fit", "--config", str(config), "--quiet"])
    assert result.exit_code == 2
    assert _lines(result.output) == [
        f"error: {config}: not valid YAML: line 4, column 5: did not find expected ',' or ']' "
        "(while parsing a flow sequence)"
    ]
    result = CliRunner().invoke(app, ["fit", "--set", "trainer.max_epochs=[1,", "--quiet"])
    assert result.exit_code == 2
    assert _lines(result.output) == [
        "error: override 'trainer.max_epochs=[1,': value is not valid YAML: did not find "
        "expected node content (while parsing a flow node)"
    ]


def test_a_broken_map_yaml_names_file_line_and_column(tmp_path: Path) -> None:
    from walkintent.importers.errors import MapError
    from walkintent.importers.mapping import load_map

    broken = tmp_path / "walker.yaml"
    broken.write_text("topics:\n  color: /camera/color\n   depth: /camera/depth\n")
    with pytest.raises(MapError) as caught:
        load_map(broken)
    assert str(broken) in str(caught.value)
    assert "line 3, column 9: mapping values are not allowed" in str(caught.value)


def test_a_config_error_is_a_config_error() -> None:
    from walkintent.config import parse_override

    with pytest.raises(ConfigError, match="value is not valid YAML"):
        parse_override("a.b={x: ")


# --------------------------------------------------------------------------- fits, signalled


@pytest.fixture(scope="module")
def signalled(tiny_synthetic: Path, tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    """An uninterrupted fit; the same fit stopped by SIGTERM in epoch 1 (a second fit tried
    into its folder meanwhile), resumed; and stopped by SIGINT, resumed."""
    root = tmp_path_factory.mktemp("signals")
    data = ["--data", str(tiny_synthetic)]
    seen: dict[str, Any] = {"root": root}
    seen["reference"] = _run([*FIT, *data, "--out", str(root / "reference")])
    for name, signum in (("sigterm", signal.SIGTERM), ("sigint", signal.SIGINT)):
        run, marker = root / name, root / f"{name}.paused"
        child = _child([*FIT, *data, "--out", str(run)], pause_epoch=1, marker=str(marker))
        _wait_for(marker, child)
        if name == "sigterm":  # a second fit into the folder while the first one trains
            seen["second"] = CliRunner().invoke(app, [*FIT, *data, "--out", str(run)])
            seen["second_resume"] = CliRunner().invoke(app, ["fit", "--resume", "--out", str(run)])
            seen["first_pid"] = child.pid
        child.send_signal(signum)
        seen[name] = _finish(child)
        seen[f"{name}_record"] = json.loads((run / "run.json").read_text())
        seen[f"{name}_epoch"] = _last(run)["epoch"]
        seen[f"{name}_files"] = sorted(p.name for p in run.iterdir())
        if name == "sigterm":  # a lock file as a kill -9 leaves it: the resume takes it over
            seen["dead"] = _dead_pid()
            (run / LOCK_NAME).write_text(json.dumps({"pid": seen["dead"]}))
        seen[f"{name}_resumed"] = _run(["fit", "--resume", "--out", str(run), "--quiet"])
    return seen


@pytest.mark.slow
@pytest.mark.parametrize(("name", "code"), [("sigterm", 143), ("sigint", 130)])
def test_a_signalled_fit_exits_interrupted_with_its_checkpoint(
    signalled: dict[str, Any], name: str, code: int
) -> None:
    run = signalled["root"] / name
    rc, out, err = signalled[name]
    assert rc == code, err
    assert out == ""
    assert _lines(err) == [
        f"interrupted by {name.upper()}: {run} keeps checkpoints/last.ckpt (end of epoch 0); "
        f"continue with: walkintent fit --resume --out {run}"
    ]
    record = signalled[f"{name}_record"]
    assert record["state"] == "interrupted" and record["signal"] == name.upper()
    assert record["resume_from"] == str(run / "checkpoints" / "last.ckpt")
    assert signalled[f"{name}_epoch"] == 0  # epoch 1 was under way: epoch 0's end is kept
    assert "metrics.json" not in signalled[f"{name}_files"]
    assert LOCK_NAME not in signalled[f"{name}_files"]  # the lock went with a clean exit


@pytest.mark.slow
@pytest.mark.parametrize("name", ["sigterm", "sigint"])
def test_a_signalled_fit_resumes_to_the_uninterrupted_weights(
    signalled: dict[str, Any], name: str
) -> None:
    assert signalled["reference"][0] == 0, signalled["reference"][2]
    rc, out, err = signalled[f"{name}_resumed"]
    assert rc == 0, err
    run = signalled["root"] / name
    assert json.loads((run / "run.json").read_text())["state"] == "finished"
    want, got = _last(signalled["root"] / "reference"), _last(run)
    assert got["epoch"] == want["epoch"] == 1
    differ = [k for k, v in want["state_dict"].items() if not torch.equal(v, got["state_dict"][k])]
    assert not differ, f"{len(differ)} of {len(want['state_dict'])} tensors differ"
    assert got["lr_schedulers"] == want["lr_schedulers"]
    if name == "sigterm":  # the stale lock file the test left was taken over with a note
        assert _lines(err) == [
            f"warning: {run / LOCK_NAME}: taking over the lock of pid {signalled['dead']}, "
            "which is no longer running (it was killed before it could remove the lock)"
        ]
    else:
        assert err == ""


@pytest.mark.slow
def test_a_second_fit_into_a_training_run_is_refused(signalled: dict[str, Any]) -> None:
    run, pid = signalled["root"] / "sigterm", signalled["first_pid"]
    for result in (signalled["second"], signalled["second_resume"]):
        assert result.exit_code == 2, result.output
        (line,) = _lines(result.output)
        assert line.startswith(f"error: {run}: another walkintent fit (pid {pid}, since ")


@pytest.mark.slow
def test_two_fits_started_together_one_is_refused_before_run_json_exists(
    tiny_synthetic: Path, tmp_path: Path
) -> None:
    run, marker = tmp_path / "run", tmp_path / "paused"
    argv = [*FIT, "--data", str(tiny_synthetic), "--out", str(run)]
    first = _child(argv, pause_in_lock=True, marker=str(marker))
    _wait_for(marker, first)
    assert not (run / "run.json").exists()  # the moment the old check came too early
    rc, out, err = _run(argv)
    assert rc == 2 and out == ""
    (line,) = _lines(err)
    assert line.startswith(f"error: {run}: another walkintent fit (pid {first.pid}, since ")
    first.send_signal(signal.SIGTERM)
    rc, out, err = _finish(first)
    assert rc == 143 and _lines(err) == ["interrupted by SIGTERM"]
    assert list(run.iterdir()) == []


# --------------------------------------------------------------------------- --quiet, contract


@pytest.fixture(scope="module")
def quiet_fit(tiny_synthetic: Path, tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    """A tiny fit with --quiet exporting ONNX, in a fresh interpreter with warnings on."""
    pytest.importorskip("onnxruntime")
    run = tmp_path_factory.mktemp("quiet") / "run"
    argv = [a if a != "export.formats=[torchscript]" else "export.formats=[torchscript,onnx]"
            for a in FIT]  # fmt: skip
    done = subprocess.run(
        [sys.executable, "-c", "from walkintent_cli.main import app; app()", *argv[0:],
         "--data", str(tiny_synthetic), "--out", str(run)],
        capture_output=True, text=True, timeout=900,
        env={k: v for k, v in os.environ.items() if k != "PYTHONWARNINGS"},
    )  # fmt: skip
    return {"run": run, "done": done}


@pytest.mark.slow
def test_quiet_fit_prints_its_result_line_only(quiet_fit: dict[str, Any]) -> None:
    done, run = quiet_fit["done"], quiet_fit["run"]
    assert done.returncode == 0, done.stderr
    assert done.stderr == ""  # no Lightning lines or tips, no warnings, no torch.onnx progress
    (line,) = _lines(done.stdout)
    assert line.startswith(f"{run}: test acc ")


@pytest.mark.slow
def test_an_exported_model_carries_its_split_and_dataset(
    quiet_fit: dict[str, Any], tiny_synthetic: Path
) -> None:
    from walkintent.data.format import open_dataset
    from walkintent.export import read_contract

    run = quiet_fit["run"]
    assert quiet_fit["done"].returncode == 0, quiet_fit["done"].stderr
    fingerprint = open_dataset(tiny_synthetic).fingerprint()
    for model in ("model.onnx", "model.ts"):
        contract = read_contract(run / model)  # from the file itself (ONNX: its metadata)
        assert contract.split == {"train": [1], "val": [2], "test": [3]}
        assert contract.dataset == {"name": contract.dataset["name"], "fingerprint": fingerprint}
    on_disk = json.loads((run / "contract.json").read_text())["contract"]
    assert on_disk["split"]["test"] == [3] and on_disk["dataset"]["fingerprint"] == fingerprint


@pytest.mark.slow
def test_simulate_trials_on_a_model_file_uses_the_split_of_its_contract(
    quiet_fit: dict[str, Any], tiny_synthetic: Path, tmp_path: Path
) -> None:
    model = tmp_path / "model.onnx"  # the file alone, away from its run folder
    shutil.copy(quiet_fit["run"] / "model.onnx", model)
    args = ["simulate-trials", str(model), "--data", str(tiny_synthetic), "--no-plots", "--quiet"]
    args += ["--no-ceiling"]
    result = CliRunner().invoke(app, [*args, "--out", str(tmp_path / "sim")])
    assert result.exit_code == 0, result.output
    assert _lines(result.output)[0] == "participants 3 (the test split in the model's contract)"
    summary = json.loads((tmp_path / "sim" / "summary.json").read_text())
    assert summary["participants"] == [3]
    assert summary["participants_from"] == "the test split in the model's contract"

    # another dataset (here: the same, one trial's frames touched): a note, the same split
    other = tmp_path / "other"
    shutil.copytree(tiny_synthetic, other)
    trial = sorted((other / "trials").iterdir())[0]
    frames = next(p for p in trial.iterdir() if p.name.startswith("rgb"))
    os.utime(frames, ns=(1, 1))
    result = CliRunner().invoke(app, [*args[:3], str(other), *args[4:], "--out",
                                      str(tmp_path / "sim-other")])  # fmt: skip
    assert result.exit_code == 0, result.output
    warned = [line for line in _lines(result.output) if line.startswith("warning:")]
    assert len(warned) == 1 and f"{other} is not the dataset the model was trained on" in warned[0]
    assert "simulating the test participants of its contract (3) anyway" in warned[0]
