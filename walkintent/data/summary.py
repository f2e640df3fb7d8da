"""What a split of a dataset contains: classification counts from the labels alone (no frame is
read), and, when asked, the segmentation set's counts, which need the leg masks.

It calls the same planning functions as the frame cache, so its counts are exactly the lengths
and class counts of the datasets the DataModule builds.  The segmentation set (approach 3's
segmentation stage and the focus evaluation) is smaller: sequences with a frame whose mask the
source rejected (e.g. depth corrupted by sunlight) are removed whole, as the paper's smaller mask
datasets (``mask_rejection="window"``: only the windows containing such a frame).  Its counts
read the masks from the frame cache (computing and caching them on first use), never the RGB
frames.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Any

from walkintent.data.api import load_recordings, resolve_split
from walkintent.data.cache import FrameCache, PrepParams, get_mask_source
from walkintent.data.coverage import TrialSequences, lost_to_gaps, missing_class_message
from walkintent.data.format import Recordings, TrialRecording
from walkintent.data.schema import CLASSES
from walkintent.data.sequences import (
    SKIP_CAUSES,
    TrialPlan,
    check_mask_rejection,
    kept_window_starts,
    participant_positions,
    windows_per_sequence,
)
from walkintent.data.splits import PAPER_SPLIT, SPLIT_NAMES, Split

if TYPE_CHECKING:
    from walkintent.masks.registry import MaskSource


def trial_positions(recordings: Recordings) -> dict[str, int]:
    """trial_id → 0-based position among its participant's trials (the alternation index)."""
    return participant_positions([(t.meta.trial_id, t.meta.participant) for t in recordings.trials])


def split_trials(recordings: Recordings, split: Split) -> dict[str, list[TrialRecording]]:
    """The trials of each split, in trial_id order (checks the split's ids exist)."""
    split.check(recordings.participant_ids())
    return {part: recordings.trials_of(split.ids(part)) for part in SPLIT_NAMES}


def plan_recordings(
    recordings: Recordings, trials: list[TrialRecording], params: PrepParams
) -> list[TrialPlan]:
    positions = trial_positions(recordings)
    return [params.plan(t, positions[t.meta.trial_id]) for t in trials]


def segmentation_counts(
    recordings: Recordings,
    split: Split,
    source: str | MaskSource,
    params: PrepParams | None = None,
    cache: FrameCache | None = None,
    progress: Any = None,
    mask_rejection: str = "sequence",
) -> dict[str, dict[str, int]]:
    """Per split: the windows per class kept for segmentation, ``rejected_windows`` and
    ``rejected_sequences`` (those that lost at least one window) under ``mask_rejection``.

    ``progress``, when given, wraps the list of trials (e.g. ``rich.progress.track``).
    """
    params = params or PrepParams()
    cache = cache or FrameCache(params=params)
    source = get_mask_source(source)
    positions = trial_positions(recordings)
    parts = split_trials(recordings, split)
    zero = {**dict.fromkeys(CLASSES, 0), "rejected_windows": 0, "rejected_sequences": 0}
    counts = {part: dict(zero) for part in SPLIT_NAMES}
    jobs = [(part, t) for part in SPLIT_NAMES for t in parts[part]]
    per_seq = windows_per_sequence(params.seq_len, params.window)
    for part, trial in progress(jobs) if progress is not None else jobs:
        entry = cache.masks(trial, positions[trial.meta.trial_id], source)
        plan = params.plan(trial, positions[trial.meta.trial_id])
        for s, seq in enumerate(plan.sequences):
            flags = None if entry.rejected is None else entry.rejected[s]
            kept = len(kept_window_starts(flags, params.seq_len, params.window, mask_rejection))
            counts[part][CLASSES[seq.label]] += kept
            counts[part]["rejected_windows"] += per_seq - kept
            counts[part]["rejected_sequences"] += kept < per_seq
    for c in counts.values():
        c["total"] = sum(c[name] for name in CLASSES)
    return counts


def summarize(
    recordings: Recordings,
    split: Split | None = None,
    params: PrepParams | None = None,
    masks: str | MaskSource | None = None,
    cache: FrameCache | None = None,
    progress: Any = None,
    mask_rejection: str = "sequence",
) -> dict[str, Any]:
    """Windows per class and split, trials per split and the number of skipped sequences
    (``skipped_by_cause``: phase missing, segment too short, lost to gaps; ``lost_to_gaps``:
    per split and class; ``missing_classes``: per split lacking a class, the error a fit
    would give), and ``timestamps``: the gaps of the trials selected by timestamp (format
    1.1), bridged or splitting;
    with ``masks`` (a mask source name) also ``segmentation`` (:func:`segmentation_counts`)
    and ``mask_source``."""
    check_mask_rejection(mask_rejection)
    split = split or PAPER_SPLIT
    params = params or PrepParams()
    per_seq = windows_per_sequence(params.seq_len, params.window)
    parts = split_trials(recordings, split)
    classification: dict[str, dict[str, int]] = {}
    lost: dict[str, dict[str, int]] = {}
    causes = dict.fromkeys(SKIP_CAUSES, 0)
    missing: dict[str, str] = {}
    for part in SPLIT_NAMES:
        counts = dict.fromkeys(CLASSES, 0)
        given = []
        for trial, plan in zip(
            parts[part], plan_recordings(recordings, parts[part], params), strict=True
        ):
            for skip in plan.skipped:
                causes[skip.cause] += 1
            for seq in plan.sequences:
                counts[CLASSES[seq.label]] += per_seq
            given.append(TrialSequences.of(trial, [q.label for q in plan.sequences], plan.skipped))
        counts["total"] = sum(counts.values())
        classification[part] = counts
        lost[part] = lost_to_gaps(given)
        message = missing_class_message(part, split.ids(part), given, params.seq_len)
        if message is not None and parts[part]:
            missing[part] = message
    result: dict[str, Any] = {
        "classification": classification,
        "trials": {part: len(parts[part]) for part in SPLIT_NAMES},
        "skipped_sequences": sum(causes.values()),
        "skipped_by_cause": causes,
        "lost_to_gaps": lost,
        "missing_classes": missing,
    }
    timed = [params.frames(t) for t in recordings.trials if t.rgb_timestamps is not None]
    if timed:  # format 1.1: the 15 Hz selection's gaps; only the unbridged ones split
        result["timestamps"] = {
            "trials": len(timed),
            "gaps": sum(len(s.gaps) for s in timed),
            "missing_ticks": sum(s.missing_ticks for s in timed),
            "bridged_gaps": sum(len(s.gaps) - len(s.splitting_gaps) for s in timed),
            "filled_ticks": sum(s.filled_ticks for s in timed),
            "splitting_gaps": sum(len(s.splitting_gaps) for s in timed),
            "bridge_ticks": params.bridge_ticks,
        }
    if masks is not None:
        result["mask_source"] = get_mask_source(masks).name
        result["mask_rejection"] = mask_rejection
        result["segmentation"] = segmentation_counts(
            recordings, split, masks, params, cache, progress, mask_rejection
        )
    return result


def summarize_dataset(
    data_dir: str | Path | None,
    *,
    val: str | None = None,
    test: str | None = None,
    tolerance_s: float | None = None,
    bridge_ticks: int | None = None,
    masks: str | None = "depth",
    mask_rejection: str = "sequence",
    load_progress: bool = True,
    mask_progress: Any = None,
) -> tuple[Path, dict[str, Any]]:
    """``walkintent data summary`` in one call: open ``data_dir`` (None: the default synthetic
    dataset, generated on first use), resolve the split from participant ids (None: the
    paper's) and :func:`summarize` it. Returns the dataset's root and the summary.

    ``mask_progress``: wraps the iterable of trials whose masks are read (a progress bar)."""
    params = PrepParams(tolerance_s=tolerance_s)
    if bridge_ticks is not None:
        params = PrepParams(tolerance_s=tolerance_s, bridge_ticks=bridge_ticks)
    recordings = load_recordings(data_dir, progress=load_progress)
    split = resolve_split(recordings, val=val, test=test)
    result = summarize(
        recordings,
        split,
        params,
        masks=masks,
        progress=mask_progress,
        mask_rejection=mask_rejection,
    )
    return recordings.root, result
