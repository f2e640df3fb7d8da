"""``walkintent simulate-trials``: from a run folder or an exported model to the simulation's files.

The model is a run folder (its export, else its best checkpoint; its config names the split and
the cache), an export folder, or a model file alone (``model.ts`` / ``model.pt2`` /
``model.onnx``, which carries its preprocessing contract).  The trials are those of the test
participants: ``test`` when given, else the run's test split, else the split a model file's
contract carries (a warning when the dataset's fingerprint is not the contract's), else the
paper's (8, 11, 15); ``summary.json``'s ``participants_from`` says which.

Writes into ``out`` (default ``<run>/replay``, or ``replay/`` beside a model file; a folder that
holds only the older ``simulation/`` is found there, :mod:`walkintent.replay.folder`):
``summary.json``, ``trials.csv``, ``decisions.csv``, ``rules.csv``, ``delays.png`` and
``trials/<id>.png``.

The decision rule (``rule``: ``paper``, ``filter`` or ``none``, or a rule object, see
:mod:`walkintent.online.rules`) turns each window's probabilities into the accepted class.
Without ``rule`` it is the run config's ``online.rule`` (``paper`` for a model file), and its
parameters are that section's (after ``settings``: ``--set online.…=…``), overridden one by
one by ``rule_params`` (and, for the paper rule, ``min_duration_s``); ``summary.json`` records
its name (``rule``) and parameters (``rule_params``). The other two rules are then
re-applied, with the config's parameters, to the same per-window probabilities (``by_rule``
and ``rules.csv``), so the rules compare on the very same network outputs.
"""

from __future__ import annotations

import functools
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

from walkintent.config import OnlineConfig, SplitConfig, online_config
from walkintent.data.api import load_recordings
from walkintent.data.cache import FrameCache, PrepParams
from walkintent.data.datasets import TrialWindowDataset
from walkintent.data.format import Recordings, TrialRecording
from walkintent.data.splits import PAPER_SPLIT
from walkintent.errors import ConfigError, OutputExistsError
from walkintent.export import PreprocessingContract, read_contract
from walkintent.ids import parse_ids
from walkintent.online.decoder import StreamingDecoder, torch_threads
from walkintent.online.rules import (
    DecisionRule,
    decision_rule,
    resolve_rule,
    rule_config,
    rule_defaults,
    rule_name,
)
from walkintent.replay.batched import (
    DEFAULT_BATCH,
    InputCache,
    ReplayTiming,
    Stopwatch,
    recording_seconds,
    replay_trials,
    steps_only,
)
from walkintent.replay.ceiling import (
    CEILING_LABEL,
    ceiling_train_participants,
    check_ceiling_run,
    has_truth,
    train_ceiling,
)
from walkintent.replay.folder import replay_folder
from walkintent.replay.kinematic import (
    KinematicModel,
    is_kinematic_contract,
    load_kinematic_model,
    replay_kinematic_trials,
)
from walkintent.replay.plots import plot_delays, plot_trial
from walkintent.replay.report import (
    rules_text,
    rules_with_ceiling,
    summarize_results,
    write_decisions_csv,
    write_rules_csv,
    write_summary,
    write_trials_csv,
)
from walkintent.replay.scoring import rule_report
from walkintent.replay.streaming import TrialResult, reapply_rule, stream_trials
from walkintent.run.folder import RunFolder
from walkintent.run.recipe import config_split
from walkintent.run.source import is_run_folder, streaming_decoder
from walkintent.timing import DEFAULT_BRIDGE_TICKS

#: A run's ``online`` config section: typed, a mapping, or None (the schema's defaults).
Online = OnlineConfig | Mapping[str, Any] | None

__all__ = [
    "BY_RULE",
    "ReplayCache",
    "replay_decoder",
    "compare_rules",
    "rescore_rules",
    "run_replay",
    "replay_rule",
    "rules_text",
    "rules_with_ceiling",
    "trial_stream",
    "trial_streams",
]
# rules_text and rules_with_ceiling (replay.report) are re-exported: the rules table that
# ``simulate-trials`` prints after run_replay, so the CLI command imports one module.

Progress = Callable[[Sequence[Any]], Iterable[Any]]

#: The rules ``by_rule`` and ``rules.csv`` compare, in their order: raw, the paper's, the filter.
BY_RULE: tuple[str, ...] = ("none", "paper", "filter")


@dataclass
class ReplayCache:
    """What several simulations in one process share (the study replays several cells of the
    same dataset): the loaded recordings, and the prepared network inputs of every trial whose
    contract prepares windows alike (input form, size, crop, window), up to ``inputs.max_bytes``.
    A worker process (``workers`` > 1) prepares its own inputs."""

    inputs: InputCache = field(default_factory=InputCache)
    _recordings: dict[str, Recordings] = field(default_factory=dict)

    def recordings(self, data_dir: str | Path | None, progress: bool) -> Recordings:
        key = str(Path(data_dir).resolve()) if data_dir is not None else ""
        if key not in self._recordings:
            self._recordings[key] = load_recordings(data_dir, progress=progress)
        return self._recordings[key]


def _cache_options(run_config: dict[str, Any] | None) -> tuple[str | None, PrepParams]:
    """The cache folder and the 15 Hz selection a run trained with (defaults for a model file)."""
    data = (run_config or {}).get("data") or {}
    params = PrepParams(
        tolerance_s=data.get("timestamp_tolerance_s"),
        bridge_ticks=int(data.get("bridge_ticks", DEFAULT_BRIDGE_TICKS)),
    )
    return data.get("cache_dir"), params


class OtherDatasetWarning(UserWarning):
    """A model file is simulated on another dataset than the one its contract names."""


def _participants(
    recordings: Recordings,
    test: str | None,
    run_config: dict[str, Any] | None,
    contract: PreprocessingContract | None = None,
) -> tuple[tuple[int, ...], str]:
    """The participants to simulate and where they come from (``summary.json``'s
    ``participants_from``): ``--test``, the run's split, the model's contract, or the paper's."""
    if test is not None:
        ids, origin = parse_ids(test), "--test"
    elif run_config is not None:
        split = config_split(SplitConfig(**run_config["split"]), recordings)
        ids, origin = tuple(split.test), "the run's test split"
    elif contract is not None and (contract.split or {}).get("test"):
        ids, origin = tuple(contract.split["test"]), "the test split in the model's contract"
        _check_contract_dataset(recordings, contract)
    else:
        ids, origin = PAPER_SPLIT.test, "the paper's test split"
    missing = sorted(set(ids) - set(recordings.participant_ids()))
    if missing:
        have = ", ".join(map(str, recordings.participant_ids()))
        raise ConfigError(
            f"{recordings.root}: no participant {', '.join(map(str, missing))} to simulate "
            f"({origin}; the dataset has {have}); choose them with --test"
        )
    return ids, origin


def _check_contract_dataset(recordings: Recordings, contract: PreprocessingContract) -> None:
    """Warn when the model's contract names another dataset than ``recordings``: its test ids
    may then be other people, or people it was trained on."""
    import warnings

    recorded = (contract.dataset or {}).get("fingerprint")
    if not recorded:
        return
    now = recordings.fingerprint()
    if now != recorded:
        ids = ", ".join(map(str, contract.split["test"]))  # type: ignore[index]
        warnings.warn(
            f"{recordings.root} is not the dataset the model was trained on (fingerprint "
            f"{recorded} in its contract, {now} here); simulating the test participants of its "
            f"contract ({ids}) anyway: pass --test to choose others",
            OtherDatasetWarning,
            stacklevel=3,
        )


def trial_streams(
    recordings: Recordings,
    participants: Sequence[int],
    decoder: StreamingDecoder,
    cache: FrameCache,
) -> list[TrialWindowDataset]:
    """Every trial of ``participants`` as a whole-trial window dataset (frames from the cache,
    ground truth = JOY snapped to the foot contacts)."""
    trials = recordings.trials_of(list(participants))
    return [trial_stream(t, decoder.contract, cache) for t in trials]


def trial_stream(
    trial: TrialRecording, contract: PreprocessingContract, cache: FrameCache
) -> TrialWindowDataset:
    """One trial as the simulation streams it: every window of its cached frames, with the
    contract's input form, size, crop and window (ground truth = JOY snapped to the foot
    contacts); the study's Grad-CAM sequences take their windows from here too."""
    roi = contract.crop_roi if contract.crop else None
    return TrialWindowDataset(
        trial, cache.trial_frames(trial), contract.input_form, contract.image_size, roi,
        contract.window,
    )  # fmt: skip


def _kinematic_model(source: Path, run_config: dict[str, Any] | None) -> KinematicModel | None:
    """The source's kinematic decoder, or None when it decodes frames (told by the run's config
    or by the model file's contract, before any network is loaded)."""
    if run_config is not None:
        temporal = run_config.get("temporal") or {}
        if temporal.get("inputs", "frames") != "kinematics":
            return None
    elif source.is_file():
        if not is_kinematic_contract(read_contract(source)):
            return None
    return load_kinematic_model(source)


def _default_out(source: Path) -> Path:
    return replay_folder(source if source.is_dir() else source.parent)


def run_replay(
    source: str | Path,
    *,
    data_dir: str | Path | None = None,
    out: str | Path | None = None,
    test: str | None = None,
    min_duration_s: float | None = None,
    rule: str | DecisionRule | None = None,
    rule_params: dict[str, Any] | None = None,
    settings: Sequence[str] = (),
    plots: bool = True,
    force: bool = False,
    progress: Progress | None = None,
    device: str = "cpu",
    threads: int | None = None,
    stream: bool = False,
    workers: int = 0,
    batch_size: int = DEFAULT_BATCH,
    cache: ReplayCache | None = None,
    ceiling: bool = False,
    ceiling_run: str | Path | None = None,
) -> dict[str, Any]:
    """Simulate every test trial and write the files (see the module doc); returns the summary.

    By default each trial's windows are classified in batches of ``batch_size``
    (:mod:`walkintent.replay.batched`): the streaming decoder's decisions, much faster, without
    per-decision latencies. ``stream``: push the frames one at a time through the
    :class:`~walkintent.online.StreamingDecoder` instead (the reference; it times every
    decision). ``workers`` > 1 replays the trials in that many processes (batched only), each
    with ``threads`` torch threads (default 1). ``cache``: what simulations in one process
    share (:class:`ReplayCache`).

    ``ceiling``: on synthetic data with the generator's truth, train (or reuse) the kinematic
    ceiling in ``<out>/ceiling`` and add its ``ceiling`` entry (:mod:`walkintent.replay.ceiling`;
    ``walkintent simulate-trials`` (by default) and the study turn it on, a library call asks
    for it);
    ``ceiling_run``: a finished ceiling run to score instead (its split must leave the simulated
    participants out).

    ``threads`` sets torch's intra-op threads for the run (restored after): one decision is a
    batch of one, and on a busy CPU torch's default pool thrashed (p95 latency of hundreds of
    ms, measured) where one thread stays steady.

    ``rule`` names the decision rule (``paper``, ``filter``, ``none``; None: the run config's
    ``online.rule``, else ``paper``) or is a rule object used as it is. A named rule's
    parameters are the config's ``online`` section's (the schema's for a model file), then
    ``min_duration_s`` (the paper rule's minimum duration; an error for another rule), then
    ``rule_params`` (values may be ``--rule-param`` strings). ``settings`` (``--set
    online.filter.dwell_s=1.5``) override that ``online`` section first, for every rule.
    """
    with torch_threads(threads):
        return _run_replay(
            source, data_dir, out, test, (rule, rule_params, min_duration_s), plots, force,
            progress, device, _Replay(stream, workers, batch_size, threads, cache),
            ceiling, ceiling_run, settings,
        )  # fmt: skip


def replay_rule(
    rule: str | DecisionRule | None,
    params: dict[str, Any] | None,
    min_duration_s: float | None,
    online: Online,
) -> DecisionRule:
    """The rule of a simulation (see :func:`run_replay`); ``online`` is the run config's
    section (None: the schema's defaults)."""
    if rule is not None and not isinstance(rule, str):
        if params or min_duration_s is not None:
            raise ConfigError("rule parameters apply to a rule given by name, not to a rule object")
        return rule
    name, resolved = resolve_rule(rule, online, params, min_duration_s)
    return decision_rule(name, **resolved)


def rescore_rules(
    results: Sequence[TrialResult],
    live: DecisionRule,
    online: Online = None,
) -> dict[str, tuple[DecisionRule, list[TrialResult]]]:
    """Every named rule of :data:`BY_RULE` and the results as if simulated with it (the
    simulated rule keeps its own parameters and results; the others take the ``online``
    section's defaults, re-applied to the same per-window probabilities)."""
    defaults = rule_defaults(online)
    out: dict[str, tuple[DecisionRule, list[TrialResult]]] = {}
    for name in BY_RULE:
        if rule_name(live) == name:
            out[name] = (live, list(results))
        else:
            rule = decision_rule(name, **defaults[name])
            out[name] = (rule, [reapply_rule(r, rule) for r in results])
    return out


def compare_rules(
    results: Sequence[TrialResult],
    live: DecisionRule,
    online: Online = None,
    rescored: dict[str, tuple[DecisionRule, list[TrialResult]]] | None = None,
) -> dict[str, dict[str, Any]]:
    """``by_rule``: every named rule re-applied to the results' per-window probabilities and
    summarised (:func:`~walkintent.replay.scoring.rule_report`: against JOY, the true onsets
    and per speed). The simulated rule keeps its own parameters (its entry equals the
    top-level figures); the others take the ``online`` section's defaults."""
    rescored = rescored or rescore_rules(results, live, online)
    return {name: {"params": rule_config(rule), **rule_report(rs)}
            for name, (rule, rs) in rescored.items()}  # fmt: skip


def _ceiling(
    out_dir: Path,
    run_config: dict[str, Any] | None,
    recordings: Any,
    participants: Sequence[int],
    live: DecisionRule,
    online: Online,
    prep: Any,
    ceiling_run: str | Path | None = None,
) -> dict[str, Any] | None:
    """The ``ceiling`` entry (:mod:`walkintent.replay.ceiling`), None without truth,
    ``{"absent": why}`` when no ceiling can be trained (no participant left to train on);
    ``ceiling_run``: a finished ceiling run folder to use instead of training one."""
    trials = recordings.trials_of(list(participants))
    if not has_truth(trials):
        return None
    if ceiling_run is None:
        try:
            train = ceiling_train_participants(run_config, recordings, participants)
        except ConfigError as exc:  # e.g. a model file's default split on a small dataset
            return {"absent": f"no split to train it on: {exc}"}
        if not train:
            return {"absent": "every participant of the train split is simulated"}
        run_dir = train_ceiling(out_dir, run_config, recordings, participants)
    else:
        run_dir = check_ceiling_run(Path(ceiling_run), participants)
    model = load_kinematic_model(run_dir)
    if model is None:
        raise ConfigError(f"{run_dir}: not a kinematic decoder; a ceiling run decodes the truth")
    results = replay_kinematic_trials(model, trials, live, params=prep)
    write_decisions_csv(run_dir / "decisions.csv", results, model.classes)
    split = RunFolder(run_dir).config()["split"]
    return {
        "label": CEILING_LABEL,
        "synthetic_only": True,
        "run": str(run_dir),
        "decisions": str(run_dir / "decisions.csv"),
        "inputs": model.contract.extra.get("kinematic_features"),
        "train_participants": split["train"],
        "val_participants": split["val"],
        "by_rule": compare_rules(results, live, online),
    }


def replay_decoder(
    source: Path, rule: DecisionRule, device: str = "cpu", *, stream: bool = False
) -> tuple[StreamingDecoder, Callable[[], StreamingDecoder], str]:
    """The decoder a simulation of ``source`` replays with, a picklable factory of it (for
    worker processes), and a note for ``replay.network``.

    A run folder's export is preferred (what the walker runs), but an approach-4 export is a
    per-step file that a batched replay could only step window by window: the batched replay
    (not ``stream``) of such a run takes its best checkpoint instead, whose eager network runs
    the clip forward (the per-step export was verified against it; the tests compare the two
    replays' decisions)."""
    factory = functools.partial(streaming_decoder, source, rule, device)
    decoder = factory()
    is_run = is_run_folder(source)
    if stream or not is_run or not steps_only(decoder):
        return decoder, factory, ""
    try:
        RunFolder(source).best_checkpoint()
    except ConfigError:
        return decoder, factory, ""  # no checkpoint: step the export
    factory = functools.partial(streaming_decoder, source, rule, device, checkpoint=True)
    note = " (the run's best checkpoint: its per-step export can only be stepped)"
    return factory(), factory, note


@dataclass(frozen=True)
class _Replay:
    """How the trials are replayed (see :func:`run_replay`)."""

    stream: bool
    workers: int
    batch_size: int
    threads: int | None
    cache: ReplayCache | None

    def run(
        self, decoder: StreamingDecoder, factory: Callable[[], StreamingDecoder],
        streams: Sequence[TrialWindowDataset], progress: Progress | None,
    ) -> tuple[list[TrialResult], dict[str, Any]]:  # fmt: skip
        """The results and ``summary.json``'s ``replay`` record (mode, network, timing)."""
        with Stopwatch() as watch:
            if self.stream:
                results = stream_trials(decoder, streams, progress)
                network = "one window per pushed frame (the streaming decoder)"
            else:
                results, network = replay_trials(
                    decoder, streams, progress, batch_size=self.batch_size,
                    workers=self.workers, factory=factory, threads=self.threads,
                    inputs=self.cache.inputs if self.cache is not None else None,
                )  # fmt: skip
        timing = ReplayTiming(watch.seconds, recording_seconds(streams))
        record = {
            "mode": "stream" if self.stream else "batched",
            "network": network,
            "batch_size": None if self.stream else self.batch_size,
            "workers": 0 if self.stream or self.workers <= 1 else self.workers,
            **timing.to_dict(),
        }
        return results, record


def _run_replay(
    source: str | Path,
    data_dir: str | Path | None,
    out: str | Path | None,
    test: str | None,
    rule_request: tuple[str | DecisionRule | None, dict[str, Any] | None, float | None],
    plots: bool,
    force: bool,
    progress: Progress | None,
    device: str,
    replay: _Replay,
    ceiling: bool = False,
    ceiling_run: str | Path | None = None,
    settings: Sequence[str] = (),
) -> dict[str, Any]:
    source = Path(source)
    if not source.exists():
        raise ConfigError(f"{source}: no such run folder or model file")
    out_dir = Path(out) if out is not None else _default_out(source)
    if (out_dir / "summary.json").exists() and not force:
        raise OutputExistsError(
            f"{out_dir}: already holds a simulation; pass --force to replace it"
        )
    run = RunFolder(source) if source.is_dir() and RunFolder.is_run(source) else None
    run_config = run.config() if run is not None else None
    # the typed online section every rule is built from (the schema's for a model file)
    online = online_config(run_config.get("online") if run_config is not None else None, settings)
    rule = replay_rule(*rule_request, online)
    if run is not None:
        data_dir = run.dataset(data_dir)  # the run's own recordings unless --data is given
    if replay.workers < 0 or replay.batch_size < 1:
        raise ConfigError("workers must be >= 0 and batch_size >= 1")
    if replay.cache is not None:
        recordings = replay.cache.recordings(data_dir, progress is not None)
    else:
        recordings = load_recordings(data_dir, progress=progress is not None)
    cache_dir, prep = _cache_options(run_config)
    kinematic = _kinematic_model(source, run_config)
    if kinematic is not None:  # approach 4 on a kinematic stream: no frame is decoded
        contract = kinematic.contract
        participants, participants_from = _participants(recordings, test, run_config, contract)
        trials = recordings.trials_of(list(participants))
        prep = replace(prep, window=contract.window)
        with Stopwatch() as watch:
            results = replay_kinematic_trials(kinematic, trials, rule, params=prep,
                                                progress=progress)  # fmt: skip
        timing = ReplayTiming(watch.seconds, sum(t.meta.n_frames / t.fps for t in trials))
        replay_record = {
            "mode": "kinematic",
            "network": "the kinematic decoder over each trial's whole kinematic stream",
            "batch_size": None,
            "workers": 0,
            **timing.to_dict(),
        }
    else:
        decoder, factory, note = replay_decoder(source, rule, device, stream=replay.stream)
        contract = decoder.contract
        participants, participants_from = _participants(recordings, test, run_config, contract)
        streams = trial_streams(recordings, participants, decoder, FrameCache(cache_dir, prep))
        results, replay_record = replay.run(decoder, factory, streams, progress)
        replay_record["network"] += note
    classes = contract.classes
    name, params = rule_name(rule), rule_config(rule)
    info = {
        "source": str(source),
        "data": str(recordings.root),
        "participants": list(participants),
        "participants_from": participants_from,
        "model": contract.model,
        "input_form": contract.input_form,
        "inputs": contract.extra.get("input_stream", "frames"),
        "crop": contract.crop,
        "rule": name,
        "rule_params": params,
        # the paper rule's minimum duration (None for the other rules)
        "min_duration_s": params.get("min_duration_s") if name == "paper" else None,
        "ground_truth": "JOY labels snapped to the nearest foot contact (within 0.5 s)",
    }
    summary = summarize_results(results, info, classes)
    rescored = rescore_rules(results, rule, online)
    summary["by_rule"] = compare_rules(results, rule, online, rescored)
    ceiling_entry = (
        _ceiling(out_dir, run_config, recordings, participants, rule, online, prep, ceiling_run)
        if ceiling or ceiling_run is not None else None
    )  # fmt: skip
    if ceiling_entry is not None and "absent" in ceiling_entry:
        summary["ceiling_absent"] = ceiling_entry["absent"]  # asked for, but none can be trained
    elif ceiling_entry is not None:
        summary["ceiling"] = ceiling_entry
    summary["replay"] = replay_record
    write_trials_csv(out_dir / "trials.csv", results, {n: rs for n, (_, rs) in rescored.items()})
    write_decisions_csv(out_dir / "decisions.csv", results, classes)
    write_rules_csv(out_dir / "rules.csv", rules_with_ceiling(summary))
    if plots:
        _write_plots(out_dir, results, classes)
    write_summary(out_dir / "summary.json", summary)  # last: its presence marks a finished run
    return summary


def _write_plots(out_dir: Path, results: Sequence[TrialResult], classes: Sequence[str]) -> None:
    for r in results:
        plot_trial(r, classes, out_dir / "trials" / f"{r.meta.trial_id}.png")
    if results:
        plot_delays(results, out_dir / "delays.png")
