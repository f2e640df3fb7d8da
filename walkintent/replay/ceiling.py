"""The kinematic ceiling: what a decoder reaches from the generator's true kinematics.

A reference for every early-decoding report on synthetic data. A causal kinematic decoder
(approach 4, ``temporal.inputs: kinematics``) is trained on the **truth** of the run's own
train split (:data:`CEILING_OVERRIDES`: the same leg features a walker measures from depth,
from ``truth/kinematics.npz``, perfectly measured; the settings chosen on the validation
participant, never the test trials), its checkpoint chosen on the validation split, then
replayed over the simulated trials with the same rules and scored exactly as the run
(:mod:`walkintent.replay.scoring`).
The gap between the ceiling and a model is what perception loses; a ceiling far below 100 %
within ±0.64 s on the synthetic default means the ceiling itself is wrong.

It is **synthetic-only**: real recordings have no truth, so there is no ceiling (the summary
has no ``ceiling`` key). The trained ceiling is kept in ``<replay>/ceiling`` and reused
while its config is unchanged (it trains in about a minute on 2 cores).
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

from walkintent.config import SplitConfig, load_config, with_overrides
from walkintent.data.format import Recordings, TrialRecording
from walkintent.data.splits import PAPER_SPLIT
from walkintent.errors import ConfigError
from walkintent.run.folder import RunFolder
from walkintent.run.recipe import config_split
from walkintent.synthetic.truth import truth_path

__all__ = [
    "CEILING_DIR",
    "CEILING_LABEL",
    "CEILING_OVERRIDES",
    "ceiling_config",
    "ceiling_train_participants",
    "check_ceiling_run",
    "has_truth",
    "train_ceiling",
]

#: The folder of the trained ceiling inside a simulation's output folder.
CEILING_DIR = "ceiling"
#: How reports name it.
CEILING_LABEL = "kinematic ceiling (synthetic only: a causal decoder on the generator's truth)"
#: The ceiling's recipe on top of approach 4's quick preset (docs/training.md, "The kinematic
#: ceiling"): the legs only. With the pelvis and the walker's odometry added it decided 100 % of
#: the validation participant's transitions in time but 49-66 % of the test participants' (an
#: input that does not generalise across participants), so those are left out.
CEILING_OVERRIDES: dict[str, Any] = {
    "temporal.inputs": "kinematics",
    "temporal.kinematics": "truth",
    "temporal.odometry": False,
    "temporal.pelvis": False,
    "export.formats": ["torchscript"],
    "focus.every_n_epochs": 0,
    "trainer.accelerator": "cpu",
    "trainer.devices": 1,
}


def has_truth(trials: Sequence[TrialRecording]) -> bool:
    """Whether every trial carries the generator's truth (synthetic data made with it)."""
    return bool(trials) and all(truth_path(t.path).is_file() for t in trials)


def _split_without(split: dict[str, Any], simulated: Sequence[int], recordings: Recordings) -> dict[
    str, Any
]:  # fmt: skip
    """The run's split with the simulated participants out of train and val (never train on
    the trials that are scored)."""
    resolved = config_split(SplitConfig(**split), recordings)
    out = set(simulated)
    train = [p for p in resolved.train if p not in out]
    val = [p for p in resolved.val if p not in out]
    return {"train": train, "val": val or list(resolved.val), "test": list(simulated)}


def ceiling_train_participants(
    run_config: dict[str, Any] | None, recordings: Recordings, simulated: Sequence[int]
) -> list[int]:
    """Whom the ceiling would train on: the run's train split without the simulated
    participants (empty: no ceiling can be trained without scoring its own training trials)."""
    split = dict((run_config or {}).get("split") or {})
    return list(_split_without(split, simulated, recordings)["train"])


def ceiling_config(
    run_config: dict[str, Any] | None,
    recordings: Recordings,
    simulated: Sequence[int],
) -> dict[str, Any]:
    """The ceiling's validated config: approach 4's quick preset, :data:`CEILING_OVERRIDES`,
    the run's seed, split (without the simulated participants) and cache settings."""
    config = load_config("approach4", preset="quick")
    run_config = run_config or {}
    split = dict(run_config.get("split") or {})
    overrides: dict[str, Any] = {
        **CEILING_OVERRIDES,
        "name": "ceiling",
        "seed": int(run_config.get("seed", 0)),
        "split": _split_without(split, simulated, recordings),
    }
    for key in ("cache_dir", "timestamp_tolerance_s"):
        value = (run_config.get("data") or {}).get(key)
        if value is not None:
            overrides[f"data.{key}"] = value
    return with_overrides(config, overrides)


def train_ceiling(
    out_dir: Path,
    run_config: dict[str, Any] | None,
    recordings: Recordings,
    simulated: Sequence[int],
) -> Path:
    """The ceiling's run folder in ``out_dir``: reused when finished with the same config,
    else trained (``walkintent fit`` of :func:`ceiling_config`)."""
    # the training stack, only when a ceiling is trained: simulate-trials never loads it
    # otherwise (tests/test_layers.py)
    from walkintent.run.fit import fit

    config = ceiling_config(run_config, recordings, simulated)
    run_dir = Path(out_dir) / CEILING_DIR
    if RunFolder.is_run(run_dir) and RunFolder(run_dir).state() == "finished":
        old = RunFolder(run_dir).config()
        if _comparable(old) == _comparable(config):
            return run_dir
    fit(config, data_dir=recordings.root, out=run_dir, force=True, progress=False)
    return run_dir


def check_ceiling_run(run_dir: Path, simulated: Sequence[int]) -> Path:
    """A given ceiling run: finished, a kinematic decoder on the truth, and none of the
    simulated participants in its train or validation split (one-line errors otherwise)."""
    if not (RunFolder.is_run(run_dir) and RunFolder(run_dir).state() == "finished"):
        raise ConfigError(f"{run_dir}: not a finished run folder (--ceiling-run)")
    config = RunFolder(run_dir).config()
    temporal = config.get("temporal") or {}
    if temporal.get("inputs") != "kinematics" or temporal.get("kinematics") != "truth":
        raise ConfigError(f"{run_dir}: a ceiling run decodes the truth (temporal.inputs: "
                          "kinematics, temporal.kinematics: truth)")  # fmt: skip
    split = config.get("split") or {}
    train = split.get("train") or [p for p in range(1, 100) if p not in
                                   (split.get("val") or PAPER_SPLIT.val) and p not in
                                   (split.get("test") or PAPER_SPLIT.test)]  # fmt: skip
    seen = set(train) | set(split.get("val") or PAPER_SPLIT.val)
    overlap = sorted(seen & set(simulated))
    if overlap:
        raise ConfigError(f"{run_dir}: trained or validated on participant(s) "
                          f"{', '.join(map(str, overlap))}, which are simulated")  # fmt: skip
    return run_dir


def _comparable(config: dict[str, Any]) -> dict[str, Any]:
    """A config without what does not change the trained ceiling (where the data came from)."""
    return {k: v for k, v in config.items() if k not in ("data_dir",)}
