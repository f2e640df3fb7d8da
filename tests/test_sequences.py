"""The paper's label preparation on hand-written timelines, and its sample counts."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from conftest import CAMERA, circuit_labels

from walkintent.data.format import Recordings, TrialRecording
from walkintent.data.schema import (
    STOP,
    TURN_LEFT,
    TURN_RIGHT,
    WALK,
    Circuit,
    DatasetInfo,
    FootContact,
    Participant,
    TrialMeta,
)
from walkintent.data.sequences import (
    Run,
    action_segments,
    centred_start,
    circuit_phases,
    downsample_indices,
    downsample_step,
    label_runs,
    participant_positions,
    plan_trial,
    selected_phases,
    snap_labels,
    trial_window_ends,
    windows_per_sequence,
)
from walkintent.data.splits import PAPER_SPLIT
from walkintent.data.summary import summarize
from walkintent.errors import ConfigError


def test_downsample_keeps_every_second_frame() -> None:
    assert downsample_step(30.0, 15.0) == 2
    assert downsample_step(60.0, 15.0) == 4
    assert downsample_indices(7, 30.0).tolist() == [0, 2, 4, 6]
    with pytest.raises(ConfigError, match="not a multiple"):
        downsample_step(25.0, 15.0)


def test_label_runs() -> None:
    assert label_runs(np.array([0, 0, 1, 1, 1, 2])) == [Run(0, 0, 2), Run(1, 2, 5), Run(2, 5, 6)]
    assert label_runs(np.array([], dtype=int)) == []


def test_segments_take_later_start_and_earlier_end() -> None:
    joy = np.array([0, 0, 1, 1, 1, 2, 2])
    vel = np.array([0, 1, 1, 1, 2, 2, 2])
    assert action_segments(joy, vel) == [Run(0, 0, 1), Run(1, 2, 4), Run(2, 5, 7)]


def test_segments_survive_a_flicker() -> None:
    # JOY flickers back to stop for one frame: the walk pairs with the overlapping JOY run.
    joy = np.array([0, 0, 1, 0, 1, 1, 1])
    vel = np.array([0, 0, 0, 1, 1, 1, 1])
    assert action_segments(joy, vel) == [Run(0, 0, 2), Run(1, 4, 7)]


def test_circuit_phases_and_centred_extraction() -> None:
    joy, vel = circuit_labels(TURN_LEFT)
    idx = downsample_indices(len(vel), 30.0)
    phases = circuit_phases(action_segments(joy[idx], vel[idx]))
    # VEL at 15 Hz: 0-45 stop, 45-90 walk, 90-135 turn, 135-180 walk, 180-225 stop;
    # JOY transitions at camera 87, 184, 268, 363 → 15 Hz 44, 92, 134, 182.
    assert phases == {
        "stop_initial": Run(STOP, 0, 44),
        "walk_before": Run(WALK, 45, 90),
        "turn": Run(TURN_LEFT, 92, 134),
        "walk_after": Run(WALK, 135, 180),
        "stop_final": Run(STOP, 182, 225),
    }
    assert centred_start(phases["turn"], 40) == 93  # 42 frames: 1 frame margin each side
    assert centred_start(phases["stop_final"], 40) == 183
    assert centred_start(Run(WALK, 0, 39), 40) is None


def test_alternation_rule() -> None:
    assert [selected_phases(j)[1] for j in range(9)] == [
        "stop_initial", "walk_before", "stop_final", "walk_after",
        "stop_initial", "walk_before", "stop_final", "walk_after", "stop_initial",
    ]  # fmt: skip
    positions = participant_positions([("P01_T02", 1), ("P02_T01", 2), ("P01_T01", 1)])
    assert positions == {"P01_T01": 0, "P01_T02": 1, "P02_T01": 0}


def test_plan_trial_selects_turn_and_alternate_phase() -> None:
    joy, vel = circuit_labels(TURN_RIGHT)
    plan = plan_trial(joy, vel, 30.0, position=2)
    assert [(s.phase, s.label, s.start) for s in plan.sequences] == [
        ("turn", TURN_RIGHT, 93),
        ("stop_final", STOP, 183),
    ]
    assert plan.sequences[0].camera_frames == tuple(range(186, 266, 2))
    assert plan.skipped == ()
    assert [s.phase for s in plan_trial(joy, vel, 30.0, 1).sequences] == ["walk_before", "turn"]


def test_short_segment_is_skipped_and_counted() -> None:
    joy, vel = circuit_labels(TURN_RIGHT, seg=(90, 90, 60, 90, 90), joy_shift=(0,) * 5)
    plan = plan_trial(joy, vel, 30.0, position=0)
    assert [s.phase for s in plan.sequences] == ["stop_initial"]
    assert [(s.phase, s.length) for s in plan.skipped] == [("turn", 30)]


def test_windows() -> None:
    assert windows_per_sequence(40, 4) == 37
    assert trial_window_ends(6, 4).tolist() == [3, 4, 5]


def test_snap_moves_transition_to_nearest_contact() -> None:
    joy = np.array([0] * 20 + [1] * 20)
    contacts = [FootContact(0.5, "left", "heel_strike")]  # frame 3 + 15 = 18
    assert snap_labels(joy, contacts, sync_frame=3, fps=30.0).tolist() == [0] * 18 + [1] * 22
    # Too far (max 1 frame): left as is.
    assert snap_labels(joy, contacts, 3, 30.0, max_snap_s=1 / 30).tolist() == joy.tolist()
    assert snap_labels(joy, None, 3, 30.0).tolist() == joy.tolist()


def test_snap_keeps_transition_order() -> None:
    joy = np.array([0] * 10 + [1] * 2 + [2] * 10)
    contacts = [FootContact(11 / 30, "left", "toe_off")]  # frame 11, between both transitions
    out = snap_labels(joy, contacts, 0, 30.0)
    assert out.tolist() == [0] * 11 + [1] + [2] * 10
    assert [r.label for r in label_runs(out)] == [0, 1, 2]


def _fake_trial(trial_id: str, participant: int, turn: int) -> TrialRecording:
    joy, vel = circuit_labels(turn)
    meta = TrialMeta(trial_id, participant, Circuit("right", "wide"), 0.7, "", len(vel))
    missing = Path("/nonexistent")
    return TrialRecording(missing, meta, CAMERA, joy, vel, None, missing, missing, None)


def test_paper_counts() -> None:
    """15 participants × 24 trials give the paper's 19536 / 1776 / 5328 balanced windows."""
    trials = [
        _fake_trial(f"P{p:02d}_T{t:02d}", p, TURN_RIGHT if t % 2 else TURN_LEFT)
        for p in range(1, 16)
        for t in range(1, 25)
    ]
    camera = trials[0].camera
    info = DatasetInfo("fake", camera, (0, 0, 32, 32), tuple(Participant(p) for p in range(1, 16)))
    summary = summarize(Recordings(Path("/nonexistent"), info, trials), PAPER_SPLIT)
    c = summary["classification"]
    assert (c["train"]["total"], c["val"]["total"], c["test"]["total"]) == (19536, 1776, 5328)
    for part, people in (("train", 11), ("val", 1), ("test", 3)):
        for name in ("stop", "walk", "turn_right", "turn_left"):
            assert c[part][name] == 444 * people
    assert summary["trials"] == {"train": 264, "val": 24, "test": 72}
    assert summary["skipped_sequences"] == 0
