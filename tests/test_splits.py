"""Participant-wise splits: the paper's default, custom splits, leave-one-participant-out."""

from __future__ import annotations

import pytest

from walkintent.data.splits import PAPER_SPLIT, Split, loso_fold, loso_folds
from walkintent.errors import ConfigError
from walkintent.ids import parse_ids


def _disjoint(split: Split) -> bool:
    parts = [set(split.train), set(split.val), set(split.test)]
    return all(not (a & b) for i, a in enumerate(parts) for b in parts[i + 1 :])


def test_paper_split() -> None:
    assert PAPER_SPLIT.train == (1, 2, 3, 4, 6, 7, 9, 10, 12, 13, 14)
    assert PAPER_SPLIT.val == (5,)
    assert PAPER_SPLIT.test == (8, 11, 15)
    assert _disjoint(PAPER_SPLIT)
    assert PAPER_SPLIT.part_of(11) == "test" and PAPER_SPLIT.part_of(16) is None


@pytest.mark.parametrize(
    ("train", "val", "test", "message"),
    [
        ((1, 2), (2,), (3,), "participant 2 is in both train and val"),
        ((1, 1), (2,), (3,), "participant 1 is twice"),
        ((1,), (), (3,), "the val split has no participants"),
    ],
)
def test_bad_splits_are_config_errors(train, val, test, message) -> None:
    with pytest.raises(ConfigError, match=message):
        Split(train, val, test)


def test_check_against_dataset() -> None:
    Split((1, 2), (3,), (4,)).check([1, 2, 3, 4, 5])
    with pytest.raises(ConfigError, match=r"participant\(s\) 7 are not in the dataset"):
        Split((1, 2), (3,), (7,)).check([1, 2, 3, 4])


def test_parse_and_round_trip() -> None:
    assert parse_ids("1-4, 6,9") == (1, 2, 3, 4, 6, 9)
    assert parse_ids([3, "1"]) == (1, 3)
    with pytest.raises(ConfigError, match="bad participant id"):
        parse_ids("1-x")
    split = Split.from_dict({"train": "1-4", "val": [5], "test": 6, "name": "mine"})
    assert Split.from_dict(split.to_dict()) == split
    with pytest.raises(ConfigError, match="missing test"):
        Split.from_dict({"train": [1], "val": [2]})


def test_leave_one_participant_out() -> None:
    ids = [1, 2, 3, 5]
    folds = loso_folds(ids)
    assert [f.test for f in folds] == [(1,), (2,), (3,), (5,)]
    assert [f.val for f in folds] == [(2,), (3,), (5,), (1,)]  # next, wrapping around
    for fold in folds:
        assert _disjoint(fold)
        assert sorted(fold.train + fold.val + fold.test) == ids
    assert loso_fold(ids, 1, "previous").val == (5,)
    with pytest.raises(ConfigError, match="unknown validation rule"):
        loso_fold(ids, 1, "random")
    with pytest.raises(ConfigError, match="not in the dataset"):
        loso_fold(ids, 4)
