"""Every vocabulary has one owner: the config accepts exactly the names their modules handle."""

from __future__ import annotations

from collections.abc import Iterable

import numpy as np
import pytest

from walkintent import vocab
from walkintent.config import resolve
from walkintent.errors import ConfigError


def accepts(key: str, value: object, approach: int = 2) -> bool:
    """Whether the config takes ``key=value`` (a list for ``export.formats``)."""
    try:
        resolve([({"approach": approach}, "test")], {key: value})
    except ConfigError as exc:
        assert key in str(exc)
        return False
    return True


def owners() -> list[tuple[str, int, Iterable[str], Iterable[str]]]:
    """(config key, approach, the owner's names, the vocabulary the config checks against)."""
    from walkintent.data import inputs, labels, sequences
    from walkintent.export import ALL_FILE_NAMES
    from walkintent.kinematics import clips as kinematic_clips
    from walkintent.masks.registry import MASK_SOURCES
    from walkintent.online.rules import list_rules
    from walkintent.tasks.losses import FORGIVE, LOSSES

    return [
        ("data.input_form", 2, inputs.INPUT_FORMS, vocab.INPUT_FORMS),
        ("data.mask_rejection", 2, sequences.MASK_REJECTION_RULES, vocab.MASK_REJECTION_RULES),
        ("temporal.label_source", 4, labels.LABEL_SOURCES, vocab.LABEL_SOURCES),
        ("temporal.loss", 4, LOSSES, vocab.TEMPORAL_LOSSES),
        ("temporal.forgive", 4, FORGIVE, vocab.ANTICIPATION_FORGIVE),
        ("temporal.kinematics", 4, kinematic_clips.KINEMATIC_SOURCES, vocab.KINEMATIC_SOURCES),
        ("temporal.head", 4, vocab.TEMPORAL_HEADS, vocab.TEMPORAL_HEADS),
        ("export.formats", 2, ALL_FILE_NAMES, (*vocab.EXPORT_FORMATS, vocab.INT8_FORMAT)),
        ("online.rule", 2, list_rules(), vocab.RULES),
        ("focus.masks", 2, MASK_SOURCES, vocab.MASK_SOURCES),
        ("segmentation.masks", 3, MASK_SOURCES, vocab.MASK_SOURCES),
    ]


@pytest.mark.parametrize("index", range(len(owners())))
def test_the_config_accepts_exactly_what_the_owner_offers(index: int) -> None:
    key, approach, offered, checked = owners()[index]
    assert sorted(offered) == sorted(checked)
    for name in offered:
        value = [name] if key == "export.formats" else name
        assert accepts(key, value, approach), (key, name)
    unknown = ["not-a-name"] if key == "export.formats" else "not-a-name"
    assert not accepts(key, unknown, approach)


def test_every_temporal_head_builds() -> None:
    """The heads the config accepts are the ones :func:`temporal_decoder` builds."""
    from walkintent.models.temporal import temporal_decoder

    for head in vocab.TEMPORAL_HEADS:
        assert temporal_decoder("resnet18", head=head, hidden=4, layers=1) is not None
    with pytest.raises(ConfigError, match="unknown temporal head"):
        temporal_decoder("resnet18", head="not-a-name", hidden=4, layers=1)


def test_a_mask_source_registered_at_run_time_is_accepted(monkeypatch: pytest.MonkeyPatch) -> None:
    from walkintent.masks import registry

    monkeypatch.setattr(registry, "MASK_SOURCES", dict(registry.MASK_SOURCES))
    monkeypatch.setattr(vocab.MASK_SOURCES, "_names", dict.fromkeys(vocab.MASK_SOURCES))
    assert not accepts("focus.masks", "ones")

    def ones(trial: object, frames: np.ndarray) -> np.ndarray:
        return np.ones((len(frames), 4, 4), dtype=bool)

    registry.register_mask_source(registry.MaskSource("ones", ones, "has no ones"))
    assert accepts("focus.masks", "ones") and accepts("segmentation.masks", "ones", 3)
    assert registry.get_mask_source("ones").name == "ones"


def test_a_rule_registered_at_run_time_is_accepted(monkeypatch: pytest.MonkeyPatch) -> None:
    from walkintent.online import rules

    monkeypatch.setattr(rules, "_RULES", dict(rules._RULES))
    monkeypatch.setattr(vocab.RULES, "_names", dict.fromkeys(vocab.RULES))
    assert not accepts("online.rule", "always-stop")

    @rules.register_rule("always-stop")
    def always_stop() -> rules.RawArgmax:
        return rules.RawArgmax()

    assert accepts("online.rule", "always-stop") and "always-stop" in rules.list_rules()
    assert isinstance(rules.decision_rule("always-stop"), rules.RawArgmax)
    name, params = rules.resolve_rule(None, {"rule": "always-stop"})
    assert name == "always-stop" and params == {}
    with pytest.raises(ValueError, match="already registered"):
        rules.register_rule("always-stop")(always_stop)
