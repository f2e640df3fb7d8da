"""Entry points that commands share: which dataset, which split.

Kept here rather than in the CLI so that notebooks and scripts resolve ``None`` (the synthetic
default) and ``--val``/``--test`` exactly as the commands do.
"""

from __future__ import annotations

from pathlib import Path

from walkintent.data.default import DatasetGenerator, default_dataset_dir
from walkintent.data.format import Recordings, open_dataset
from walkintent.data.splits import PAPER_SPLIT, Split
from walkintent.errors import ConfigError
from walkintent.ids import parse_ids


def load_recordings(
    data_dir: str | Path | None,
    *,
    progress: bool = True,
    generate: DatasetGenerator | None = None,
) -> Recordings:
    """Open ``data_dir``, or the default synthetic dataset if None, generated on first use by
    ``generate`` or the registered generator (:func:`walkintent.data.default.default_dataset_dir`:
    ``data/`` does not import the synthetic generator, importing :mod:`walkintent.synthetic`
    registers it)."""
    if data_dir is None:
        data_dir = default_dataset_dir(generate=generate, progress=progress)
    return open_dataset(data_dir)


def resolve_split(
    recordings: Recordings, *, val: str | None = None, test: str | None = None
) -> Split:
    """The paper's split, or validation/test participants given as ``"5"`` / ``"8,11,15"``.

    Train is every other participant of the dataset.
    """
    available = recordings.participant_ids()
    if val is None and test is None:
        split = PAPER_SPLIT
        missing = [p for part in ("train", "val", "test") for p in split.ids(part)]
        if not set(missing) <= set(available):
            raise ConfigError(
                f"{recordings.root}: the paper's split needs participants 1-15 but the dataset has "
                f"{', '.join(map(str, available))}; choose participants with --val and --test"
            )
        return split
    if val is None or test is None:
        raise ConfigError("give both --val and --test (train is everyone else)")
    val_ids, test_ids = parse_ids(val), parse_ids(test)
    train = tuple(p for p in available if p not in val_ids and p not in test_ids)
    split = Split(train=train, val=val_ids, test=test_ids, name="custom")
    split.check(available)
    return split
