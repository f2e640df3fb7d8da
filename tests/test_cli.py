"""The command line: help, version, and one-line errors for bad input."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from typer.testing import CliRunner
from walkintent_cli.main import app

runner = CliRunner()


def _command_paths(command, prefix=()):  # type: ignore[no-untyped-def]
    """Every command and sub-command of the Typer app, as argv prefixes."""
    for name, sub in sorted(getattr(command, "commands", {}).items()):
        yield (*prefix, name), sub
        yield from _command_paths(sub, (*prefix, name))


def test_help_lists_every_command() -> None:
    import typer.main

    group = typer.main.get_command(app)
    paths = list(_command_paths(group))
    assert len([p for p, _ in paths if len(p) == 1]) >= 13  # the top-level commands of the README
    for path, command in [((), group), *paths]:
        result = runner.invoke(app, [*path, "--help"], terminal_width=200)
        assert result.exit_code == 0, f"walkintent {' '.join(path)} --help: {result.output}"
        for name in getattr(command, "commands", {}):
            assert name in result.output, f"walkintent {' '.join(path)} --help omits {name}"


def test_every_option_has_help() -> None:
    import typer.main

    group = typer.main.get_command(app)

    def walk(command):  # type: ignore[no-untyped-def]
        yield command
        for sub in getattr(command, "commands", {}).values():
            yield from walk(sub)

    for command in walk(group):
        assert command.help, f"{command.name} has no help"
        for param in command.params:
            if param.param_type_name == "option":
                assert param.help, f"{command.name} {param.name} has no help text"


def test_version() -> None:
    from walkintent import __version__

    result = runner.invoke(app, ["--version"])
    assert result.exit_code == 0
    assert __version__ in result.output


def test_summary_of_missing_folder_is_one_line(tmp_path: Path) -> None:
    result = runner.invoke(app, ["data", "summary", str(tmp_path / "missing")])
    assert result.exit_code != 0
    lines = result.output.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error:") and "missing" in lines[0]


def test_synth_refuses_non_empty_folder(tmp_path: Path) -> None:
    (tmp_path / "keep.txt").write_text("precious")
    result = runner.invoke(app, ["synth", str(tmp_path), "--participants", "1", "--size", "32"])
    assert result.exit_code != 0
    assert result.output.strip().startswith("error:") and str(tmp_path) in result.output
    assert (tmp_path / "keep.txt").read_text() == "precious"


@pytest.mark.slow  # 20-170 s measured in the quick loop (2026-12-22, load 3-4)
def test_synth_then_summary_json(tmp_path: Path) -> None:
    out = tmp_path / "d"
    args = ["synth", str(out), "--participants", "3", "--trials-per-circuit", "1", "--size", "32"]
    result = runner.invoke(app, [*args, "--quiet"])
    assert result.exit_code == 0, result.output
    result = runner.invoke(
        app, ["data", "summary", str(out), "--json", "--val", "2", "--test", "3"]
    )
    assert result.exit_code == 0, result.output
    summary = json.loads(result.stdout)
    # 12 trials per participant, each giving its turn and one stop/walk sequence of 37 windows.
    for part in ("train", "val", "test"):
        counts = summary["classification"][part]
        assert counts["total"] == 12 * 2 * 37
        assert counts["turn_right"] == counts["turn_left"] == 6 * 37
        assert counts["stop"] + counts["walk"] == 12 * 37
        assert summary["trials"][part] == 12
        seg = summary["segmentation"][part]  # depth masks by default
        assert seg["total"] + seg["rejected_windows"] == counts["total"]
        assert 0 < seg["total"] <= counts["total"]
    assert summary["mask_source"] == "depth"
    result = runner.invoke(app, ["data", "summary", str(out), "--json", "--val", "2",
                                 "--test", "3", "--masks", "none"])  # fmt: skip
    assert "segmentation" not in json.loads(result.stdout)


@pytest.mark.slow  # 20-170 s measured in the quick loop (2026-12-22, load 3-4)
def test_summary_paper_split_needs_its_participants(tmp_path: Path) -> None:
    out = tmp_path / "d"
    runner.invoke(
        app,
        [
            "synth",
            str(out),
            "--participants",
            "3",
            "--trials-per-circuit",
            "1",
            "--size",
            "32",
            "--quiet",
        ],
    )
    result = runner.invoke(app, ["data", "summary", str(out)])
    assert result.exit_code != 0
    assert "--val and --test" in result.output


@pytest.mark.slow  # 20-170 s measured in the quick loop (2026-12-22, load 3-4)
def test_fit_test_export_from_the_command_line(tiny_synthetic: Path, tmp_path: Path) -> None:
    run_dir = tmp_path / "run"
    tiny = [
        "--set", "data.image_size=32", "--set", "data.batch_size=16",
        "--set", "data.num_workers=0", "--set", "trainer.max_epochs=1",
        "--set", "trainer.limit_train_batches=2", "--set", "callbacks.precise_bn_batches=1",
        "--set", "export.formats=[torchscript]",
    ]  # fmt: skip
    args = ["fit", "--approach", "1", "--model", "resnet18", "--preset", "quick"]
    args += ["--data", str(tiny_synthetic), "--val", "2", "--test", "3", "--accelerator", "cpu"]
    result = runner.invoke(app, [*args, *tiny, "--out", str(run_dir), "--quiet"])
    assert result.exit_code == 0, result.output
    assert "test acc" in result.output and (run_dir / "model.ts").is_file()
    config = (run_dir / "config.yaml").read_text()
    assert "resnet18" in config and "image_size: 32" in config

    result = runner.invoke(app, ["test", str(run_dir), "--data", str(tiny_synthetic), "--quiet"])
    assert result.exit_code == 0, result.output
    saved = json.loads((run_dir / "metrics.json").read_text())["test"]
    assert json.loads(result.stdout)["confusion"] == saved["confusion"]

    (run_dir / "model.ts").unlink()
    result = runner.invoke(app, ["export", str(run_dir), "--formats", "torchscript"])
    assert result.exit_code == 0, result.output
    assert "max abs diff" in result.output and (run_dir / "model.ts").is_file()


def test_fit_rejects_unknown_override_in_one_line(tiny_synthetic: Path, tmp_path: Path) -> None:
    result = runner.invoke(
        app,
        ["fit", "--data", str(tiny_synthetic), "--set", "trainer.max_epoch=3", "--out",
         str(tmp_path / "r")],
    )  # fmt: skip
    assert result.exit_code != 0
    lines = result.output.strip().splitlines()
    assert len(lines) == 1 and "trainer.max_epoch" in lines[0]
    assert not (tmp_path / "r").exists()
