"""The typed config: one schema, YAML files, presets and dotted overrides validated in one place."""

from __future__ import annotations

from pathlib import Path

import pytest
import yaml
from typer.testing import CliRunner

from walkintent.config import (
    ExperimentConfig,
    dump,
    load_config,
    parse_override,
    read_config_file,
    validate,
    with_overrides,
)
from walkintent.errors import ConfigError
from walkintent.resources import config_names


def test_every_shipped_config_and_preset_validates() -> None:
    assert {"base", "approach1", "approach2", "approach3"} <= set(config_names())
    for approach in (1, 2, 3):
        for preset in (None, "quick", "paper"):
            config = load_config(f"approach{approach}", preset=preset)
            assert config["approach"] == approach
            assert config["preset"] == preset
            assert "presets" not in config
            assert ("segmentation" in config) == (approach == 3)


def test_exponent_without_a_dot_is_a_float() -> None:
    # PyYAML (YAML 1.1) reads 1e-3 as the string '1e-3'; the schema's loader must not.
    config = load_config("approach2", overrides=["optim.lr=1e-3", "optim.min_lr=5e-5"])
    assert config["optim"]["lr"] == 0.001 and isinstance(config["optim"]["lr"], float)
    assert config["optim"]["min_lr"] == pytest.approx(5e-5)
    assert parse_override("optim.lr=1e-3") == ("optim.lr", 0.001)


def test_preset_then_overrides_the_command_line_wins() -> None:
    quick = load_config("approach2", preset="quick")
    assert quick["trainer"]["max_epochs"] == 4 and quick["model"]["name"] == "resnet18_ca"
    again = load_config("approach2", preset="quick", overrides=["trainer.max_epochs=7"])
    assert again["trainer"]["max_epochs"] == 7
    assert again["trainer"]["limit_train_batches"] == 150  # an int count stays a count


@pytest.mark.parametrize(
    ("override", "names"),
    [
        ("trainer.max_epochs=abc", "trainer.max_epochs"),
        ("trainer.max_epochs=-3", "trainer.max_epochs"),
        ("trainer.max_epochs=0", "trainer.max_epochs"),
        ("optim.lr=0", "optim.lr"),
        ("optim.lr=fast", "optim.lr"),
        ("optim.momentum=1.5", "optim.momentum"),
        ("optim.learning_rate=0.1", "optim.learning_rate"),
        ("nosuch.key=1", "nosuch"),
        ("data.input_form=rgb", "data.input_form"),
        ("data.crop=maybe", "data.crop"),
        ("data.batch_size=0", "data.batch_size"),
        ("trainer.limit_train_batches=2.5", "trainer.limit_train_batches"),
        ("trainer.limit_train_batches=-1", "trainer.limit_train_batches"),
        ("focus.threshold=2", "focus.threshold"),
        ("focus.masks=paint", "focus.masks"),
        ("export.formats=[tflite]", "export.formats"),
        ("segmentation.lr=0.1", "segmentation"),  # approach 2 has no segmentation stage
        ("split.val=x", "x"),
    ],
)
def test_a_bad_value_is_one_line_naming_the_key(override: str, names: str) -> None:
    with pytest.raises(ConfigError) as caught:
        load_config("approach2", overrides=[override])
    message = str(caught.value)
    assert names in message
    assert "\n" not in message


def test_malformed_overrides_are_refused() -> None:
    for text in ("trainer.max_epochs", "=3", "trainer..max_epochs=3"):
        with pytest.raises(ConfigError, match="section.key=value"):
            parse_override(text)


def test_split_accepts_the_command_lines_forms() -> None:
    config = load_config("approach2", overrides=["split.val=5", "split.test=8,11,15"])
    assert config["split"] == {"train": None, "val": [5], "test": [8, 11, 15]}
    config = with_overrides(config, {"split.train": [1, 2], "split.val": "3-4"})
    assert config["split"]["train"] == [1, 2] and config["split"]["val"] == [3, 4]


def test_none_means_the_default_of_an_optional_field() -> None:
    config = load_config("approach2", overrides=["trainer.limit_train_batches=none"])
    assert config["trainer"]["limit_train_batches"] is None
    config = load_config("approach2", overrides=["model.weights=none"])
    assert config["model"]["weights"] == "none"


def test_the_dumped_config_reads_back_equal_and_typed(tmp_path: Path) -> None:
    config = load_config("approach3", preset="quick", overrides=["optim.lr=1e-3"])
    path = tmp_path / "config.yaml"
    path.write_text(dump(config))
    assert read_config_file(path) == config
    assert isinstance(yaml.safe_load(path.read_text())["optim"]["lr"], float)


def test_a_user_file_extends_a_shipped_config(tmp_path: Path) -> None:
    mine = tmp_path / "mine.yaml"
    mine.write_text(
        "extends: approach2\nname: mine\ndata:\n  image_size: 96\n"
        "presets:\n  tiny:\n    trainer.max_epochs: 1\n"
    )
    config = load_config(mine, preset="tiny")
    assert config["name"] == "mine" and config["data"]["image_size"] == 96
    assert config["model"]["name"] == "resnet50_ca"  # from approach2.yaml
    assert config["trainer"]["max_epochs"] == 1
    assert load_config(mine, preset="quick")["trainer"]["max_epochs"] == 4  # parent's preset


def test_a_bad_key_in_a_user_file_names_the_key(tmp_path: Path) -> None:
    mine = tmp_path / "mine.yaml"
    mine.write_text("extends: approach2\ndata:\n  imagesize: 96\n")
    with pytest.raises(ConfigError, match=r"data\.imagesize"):
        load_config(mine)
    cycle = tmp_path / "cycle.yaml"
    cycle.write_text(f"extends: {cycle}\n")
    with pytest.raises(ConfigError, match="cycle"):
        load_config(cycle)
    with pytest.raises(ConfigError, match="unknown config 'approach9'"):
        load_config("approach9")


def test_sections_map_onto_the_constructors() -> None:
    """The data section is WalkIntentDataModule's keyword arguments, optim the classifier's."""
    import inspect

    from walkintent.data.datamodule import WalkIntentDataModule
    from walkintent.tasks import IntentClassifier

    config = load_config("approach2")
    for section, target in (
        ("data", WalkIntentDataModule.__init__),
        ("optim", IntentClassifier.__init__),
    ):
        parameters = inspect.signature(target).parameters
        assert set(config[section]) <= set(parameters), section
    import lightning as L

    trainer_parameters = inspect.signature(L.Trainer.__init__).parameters
    assert set(config["trainer"]) <= set(trainer_parameters)


def test_validate_is_idempotent_and_typed() -> None:
    config = load_config("approach1", preset="quick")
    assert validate(config) == config
    assert ExperimentConfig().approach == 2  # the schema's defaults stand alone


def test_fit_with_a_bad_override_is_one_error_line(tmp_path: Path) -> None:
    from walkintent_cli.main import app

    for override in ("optim.lr=abc", "trainer.max_epochs=-3", "optim.nope=1"):
        result = CliRunner().invoke(
            app, ["fit", "--out", str(tmp_path / "run"), "--set", override, "--quiet"]
        )
        assert result.exit_code != 0
        assert "Traceback" not in result.output
        lines = [line for line in result.output.splitlines() if line.strip()]
        assert len(lines) == 1 and lines[0].startswith("error: "), result.output
        assert override.split("=")[0] in lines[0]
        assert not (tmp_path / "run").exists()  # nothing written for a refused config
