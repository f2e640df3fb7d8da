"""Give a synthetic dataset made before ``truth/kinematics.npz`` existed its truth, from its seed.

:func:`backfill_truth` (``walkintent data truth DIR --seed N``) replays the generator's
randomness exactly without rendering a frame (the simulation draws all of its random numbers
before the renderer draws any) and checks every replayed trial against its files before it
writes the truth (:mod:`walkintent.synthetic.truth`).  It replays the generator, which itself
writes the truth, so it lives apart from the file's format.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from walkintent import atomic
from walkintent.data.format import open_dataset
from walkintent.errors import WalkIntentError
from walkintent.synthetic.circuits import CIRCUITS, SPEEDS_MPS, schedule
from walkintent.synthetic.generator import simulate, simulated_meta, trial_seed
from walkintent.synthetic.participants import sample_participants
from walkintent.synthetic.truth import TrialTruth, truth_bytes, truth_from_simulation, truth_path

__all__ = ["BackfillReport", "backfill_truth", "replay_truth"]


@dataclass(frozen=True)
class BackfillReport:
    written: int
    kept: int  # already there and equal to the replay


def _schedules(participants: int, trials_per_circuit: int, seed: int) -> dict[str, Any]:
    people = sample_participants(participants, seed)
    specs = {}
    for person in people:
        for spec in schedule(person.info.id, trials_per_circuit, seed):
            specs[spec.trial_id] = (person, spec)
    return specs


def replay_truth(root: Path | str, seed: int) -> Iterable[tuple[Path, TrialTruth]]:
    """Replay every trial of the synthetic dataset at ``root`` from ``seed``: its truth.

    The number of participants and of trials per circuit come from the dataset itself; each
    trial's replayed metadata and labels must equal the ones on disk (else the seed, or the
    generator version, is not the one that made the dataset: WalkIntentError naming the trial).
    """
    recordings = open_dataset(root)
    info = recordings.info
    if not info.synthetic:
        raise WalkIntentError(
            f"{recordings.root / 'dataset.json'}: not a synthetic dataset (no truth to replay)"
        )
    per_person = {}
    for trial in recordings.trials:
        per_person[trial.meta.participant] = per_person.get(trial.meta.participant, 0) + 1
    most = max(per_person.values())
    per_circuit = max(1, -(-most // (len(CIRCUITS) * len(SPEEDS_MPS))))
    specs = _schedules(len(info.participants), per_circuit, seed)
    for trial in recordings.trials:
        found = specs.get(trial.meta.trial_id)
        if found is None:
            raise WalkIntentError(
                f"{trial.path}: trial {trial.meta.trial_id} is not in the schedule of seed {seed}"
            )
        person, spec = found
        rng = np.random.default_rng(trial_seed(seed, spec.participant, spec.index))
        sim = simulate(person, spec, rng)
        meta = simulated_meta(spec, sim)
        if meta != trial.meta or not (
            np.array_equal(sim.joy, trial.joy) and np.array_equal(sim.vel, trial.vel)
        ):
            raise WalkIntentError(
                f"{trial.path}: seed {seed} does not replay this trial (its trial.json or "
                "labels.csv differ from the replay): give the seed the dataset was made with"
            )
        yield trial.path, truth_from_simulation(sim, info.camera)


def backfill_truth(
    root: Path | str,
    seed: int,
    progress: Callable[[Iterable[Any]], Iterable[Any]] | None = None,
) -> BackfillReport:
    """Add ``truth/kinematics.npz`` to every trial of a synthetic dataset that lacks it.

    Only adds files: a trial whose truth is already there is compared with the replay and kept
    (WalkIntentError when it differs); no other file is touched, so no fingerprint or cache key
    changes.  Each trial is replayed and checked against its files before its truth is
    written, so an interruption or a wrong seed leaves only correct truth files behind.
    """
    written = kept = 0
    replay = replay_truth(root, seed)
    for folder, truth in replay if progress is None else progress(replay):
        path = truth_path(folder)
        data = truth_bytes(truth)
        if path.exists():
            if path.read_bytes() != data:
                raise WalkIntentError(
                    f"{path}: differs from the replay of seed {seed} (left as it is)"
                )
            kept += 1
            continue
        path.parent.mkdir(parents=True, exist_ok=True)
        atomic.write_bytes(path, data)
        written += 1
    return BackfillReport(written=written, kept=kept)
