"""The synthetic recording generator: protocol, labels, gait, rendering, determinism, I/O."""

from __future__ import annotations

import dataclasses
import hashlib
from pathlib import Path

import cv2
import numpy as np
import pytest

from walkintent.data.format import open_dataset
from walkintent.data.schema import (
    CLASSES,
    STOP,
    TRANSITIONS,
    WALK,
    Circuit,
)
from walkintent.errors import OutputExistsError
from walkintent.synthetic.camera import crop_roi, make_camera
from walkintent.synthetic.circuits import (
    CIRCUITS,
    FPS,
    JOY_DELAY_S,
    MIN_AGREE_FRAMES_15HZ,
    SPEEDS_MPS,
    SUNLIGHT,
    VEL_LAG_S,
    agreement_runs,
    label_timeline,
    phase_classes,
    plan_timeline,
    sample_delays,
    schedule,
)
from walkintent.synthetic.generator import generate_dataset, synthesize_trial
from walkintent.synthetic.participants import sample_participants

SIZE = 40
PEOPLE = sample_participants(15, seed=0)


def _trial(
    light: str = "indoor_bright",
    circuit: Circuit = CIRCUITS[0],
    speed: float = 1.0,
    seed: int = 0,
    size: int = SIZE,
):
    spec = dataclasses.replace(schedule(1, 2, 0)[0], circuit=circuit, speed_mps=speed, light=light)
    return synthesize_trial(PEOPLE[0], spec, make_camera(size), [seed, 1, 1])


@pytest.fixture(scope="module")
def right_trial():
    return _trial(circuit=Circuit("right", "tight"), speed=0.7)


@pytest.fixture(scope="module")
def left_trial():
    return _trial(circuit=Circuit("left", "wide"), speed=1.0, light="indoor_dim")


# --------------------------------------------------------------------------- participants


def test_participants_match_the_paper_statistics():
    sexes = [p.info.sex for p in PEOPLE]
    assert sexes.count("M") == 9 and sexes.count("F") == 6
    age = np.array([p.info.age for p in PEOPLE])
    mass = np.array([p.info.mass_kg for p in PEOPLE])
    height = np.array([p.info.height_cm for p in PEOPLE])
    assert abs(age.mean() - 25.27) < 0.4 and abs(age.std() - 2.54) < 0.5
    assert abs(mass.mean() - 65.15) < 0.3 and abs(mass.std() - 9.22) < 0.3
    assert abs(height.mean() - 168.47) < 0.3 and abs(height.std() - 7.42) < 0.3
    assert [p.info.id for p in PEOPLE] == list(range(1, 16))
    men = height[np.array(sexes) == "M"].mean()
    assert men > height[np.array(sexes) == "F"].mean()
    assert all(0.7 < p.body.leg_m < 1.1 for p in PEOPLE)
    assert len({p.appearance for p in PEOPLE}) > 10
    assert any(p.appearance.loose for p in PEOPLE) and not all(p.appearance.loose for p in PEOPLE)
    assert sample_participants(15, seed=0) == PEOPLE
    assert sample_participants(15, seed=1) != PEOPLE
    assert [p.info.sex for p in sample_participants(30, 3)].count("M") == 18


# --------------------------------------------------------------------------- protocol


def test_schedule_has_every_circuit_and_speed_in_a_personal_order():
    specs = schedule(3, trials_per_circuit=2, seed=0)
    assert [s.trial_id for s in specs] == [f"P03_T{k:02d}" for k in range(1, 25)]
    combos = [(s.circuit, s.speed_mps) for s in specs]
    assert all(combos.count((c, v)) == 2 for c in CIRCUITS for v in SPEEDS_MPS)
    other = [(s.circuit, s.speed_mps) for s in schedule(4, 2, 0)]
    assert combos != other
    assert schedule(3, 2, 0) == specs
    lights = [s.light for p in range(1, 16) for s in schedule(p, 2, 0)]
    assert 0.01 < lights.count(SUNLIGHT) / len(lights) < 0.12


@pytest.mark.parametrize("circuit", CIRCUITS, ids=lambda c: f"{c.turn}-{c.radius}")
@pytest.mark.parametrize("speed", SPEEDS_MPS)
def test_every_phase_survives_the_worst_label_delays(circuit, speed):
    """Worst case at every transition: JOY leads by its maximum, VEL lags by its maximum."""
    worst_joy = (JOY_DELAY_S[2],) * 4
    worst_vel = (VEL_LAG_S[3],) * 4
    for jitter in range(6):
        tl = plan_timeline(circuit, speed, np.random.default_rng(jitter))
        onsets = {
            "walk": tl.walk_s,
            "turn": tl.turn_s,
            "walk_after_turn": tl.walk_after_turn_s,
            "stop": tl.stop_s,
        }
        n = int((tl.stop_s + 10.0) * FPS)
        joy = label_timeline(onsets, worst_joy, circuit, n)
        vel = label_timeline(onsets, worst_vel, circuit, n)
        for offset in (0, 1):
            runs = agreement_runs(joy[offset:], vel[offset:])
            assert [c for c, _ in runs] == list(phase_classes(circuit))
            assert min(length for _, length in runs) >= MIN_AGREE_FRAMES_15HZ


def test_sampled_delays_stay_within_their_bounds():
    for k in range(300):
        d = sample_delays(np.random.default_rng(k))
        assert all(JOY_DELAY_S[2] <= j <= JOY_DELAY_S[3] for j in d.joy_s)
        assert all(VEL_LAG_S[2] <= v <= VEL_LAG_S[3] for v in d.vel_s)
        assert all(v > j for j, v in zip(d.joy_s, d.vel_s, strict=True))


# --------------------------------------------------------------------------- one trial


@pytest.mark.parametrize("name", ["right_trial", "left_trial"])
def test_labels_follow_the_circuit_and_joy_leads_vel(name, request):
    trial = request.getfixturevalue(name)
    n = trial.meta.n_frames
    assert trial.rgb.shape == (n, SIZE, SIZE, 3) and trial.rgb.dtype == np.uint8
    assert 25 * FPS < n < 45 * FPS
    classes = phase_classes(trial.meta.circuit)
    for labels in (trial.joy, trial.vel):
        change = np.flatnonzero(np.diff(labels)) + 1
        assert [int(labels[0])] + [int(labels[c]) for c in change] == list(classes)
    onsets = trial.meta.true_onsets
    assert list(onsets) == list(TRANSITIONS)
    assert list(onsets.values()) == sorted(onsets.values())
    joy_at = np.flatnonzero(np.diff(trial.joy)) + 1
    vel_at = np.flatnonzero(np.diff(trial.vel)) + 1
    assert np.all(joy_at < vel_at)
    assert np.all(np.abs(joy_at - np.array(list(onsets.values()))) <= 0.5 * FPS + 1)
    runs = agreement_runs(trial.joy, trial.vel)
    assert [c for c, _ in runs] == list(classes)
    assert min(length for _, length in runs) >= MIN_AGREE_FRAMES_15HZ
    assert 5 <= trial.meta.sync_frame <= 20


def test_contacts_alternate_and_lie_in_the_walking_period(right_trial):
    contacts = right_trial.contacts
    fps, sync = FPS, right_trial.meta.sync_frame
    onsets = right_trial.meta.true_onsets
    times = np.array([c.time_s for c in contacts])
    assert np.all(np.diff(times) >= 0)
    strikes = [c.foot for c in contacts if c.event == "heel_strike"]
    assert len(strikes) > 10
    assert all(a != b for a, b in zip(strikes, strikes[1:], strict=False))
    for foot in ("left", "right"):
        events = [c.event for c in contacts if c.foot == foot]
        assert all(a != b for a, b in zip(events, events[1:], strict=False))
    frames = sync + times * fps
    assert frames.min() >= onsets["walk"]
    assert frames.max() <= onsets["stop"] + 1.5 * fps
    cadence = len(strikes) / ((frames.max() - frames.min()) / fps)
    assert 1.2 < cadence < 2.3


def _background_motion(trial, start: int, stop: int) -> float:
    """Mean |frame difference| 4 frames apart, away from the legs."""
    rgb = trial.rgb.astype(np.float32)
    kernel = np.ones((5, 5), np.uint8)
    diffs = []
    for i in range(start, stop - 4, 4):
        legs = trial.silhouette[i] | trial.silhouette[i + 4]
        away = cv2.dilate(legs.astype(np.uint8), kernel) == 0
        diffs.append(np.abs(rgb[i + 4] - rgb[i])[away].mean())
    return float(np.mean(diffs))


def test_floor_moves_while_walking_and_is_still_while_standing(right_trial):
    on = right_trial.meta.true_onsets
    standing = _background_motion(right_trial, 30, on["walk"] - 30)
    walking = _background_motion(right_trial, on["walk"] + 30, on["turn"])
    turning = _background_motion(right_trial, on["turn"] + 30, on["walk_after_turn"])
    stopped = _background_motion(right_trial, on["stop"] + 90, right_trial.meta.n_frames)
    assert walking > 2.5 * standing and turning > 2.5 * standing
    assert walking > 2.5 * stopped


def test_feet_are_parallel_and_still_while_standing(right_trial):
    legs = right_trial.extra["legs"]
    on = right_trial.meta.true_onsets
    for span in (slice(0, on["walk"]), slice(on["stop"] + 60, None)):
        ankle = legs.ankle[span]
        assert np.ptp(ankle, axis=0).max() < 1e-6  # feet do not move
        yaw = legs.foot_yaw[span].mean()
        heading = np.array([np.cos(yaw), np.sin(yaw)])
        offset = ankle[0, 0, :2] - ankle[0, 1, :2]
        assert abs(offset @ heading) < 0.02  # side by side
        assert 0.08 < np.linalg.norm(offset) < 0.3
        assert np.ptp(legs.hip[span, :, 0]) > 1e-4  # the body still sways a little
    walking = legs.ankle[on["walk"] + 20 : on["turn"]]
    assert np.ptp(walking[:, 0, 2]) > 0.03  # feet lift while walking


def test_turns_rotate_the_feet_and_shorten_the_inner_steps(right_trial, left_trial):
    for trial, sign, inner in ((right_trial, -1, 1), (left_trial, 1, 0)):
        legs, on = trial.extra["legs"], trial.meta.true_onsets
        assert np.allclose(legs.foot_yaw[-1].mean(), sign * np.pi / 2, atol=0.1)
        assert abs(legs.foot_yaw[on["turn"]].mean()) < 0.1
        t0, t1 = on["turn"] / FPS + 0.8, on["walk_after_turn"] / FPS - 0.3
        lengths: dict[int, list[float]] = {0: [], 1: []}
        previous = {}
        for step in trial.extra["steps"]:
            before = previous.get(step.foot)
            if before is not None and t0 <= before.land_s and step.land_s <= t1:
                lengths[step.foot].append(float(np.linalg.norm(step.xy - before.xy)))
            previous[step.foot] = step
        assert lengths[0] and lengths[1]
        assert np.mean(lengths[inner]) < 0.9 * np.mean(lengths[1 - inner])


def test_depth_silhouette_and_frame_content(right_trial):
    depth, sil = right_trial.depth, right_trial.silhouette
    assert depth.dtype == np.uint16 and sil.dtype == bool and sil.shape == depth.shape
    valid = depth[depth > 0]
    assert valid.min() >= 280 and valid.max() < 8000
    assert (depth == 0).mean() < 0.1
    legs = depth[sil & (depth > 0)]
    assert 300 < np.median(legs) < 1200
    assert sil.reshape(len(sil), -1).sum(axis=1).min() > 0.03 * SIZE * SIZE
    assert sil[:, -1].any(axis=1).mean() < 0.02  # the feet are rarely cut off at the bottom
    x, _, w, _ = crop_roi(SIZE)
    cols = np.nonzero(sil.any(axis=(0, 1)))[0]
    centre = np.mean(np.nonzero(sil[0])[1])
    assert x < centre < x + w and cols.min() > 0 and cols.max() < SIZE - 1
    # Quantised like a structured-light sensor: few distinct values on a floor row.
    assert len(np.unique(depth[0, -2])) <= 6


def test_only_sunlight_trials_blind_the_depth_sensor(right_trial):
    sunny = _trial(light=SUNLIGHT, circuit=Circuit("right", "tight"), speed=0.7)
    for trial, blinded in ((sunny, True), (right_trial, False)):
        sil = trial.silhouette
        lost = ((trial.depth == 0) & sil).sum(axis=(1, 2)) / sil.sum(axis=(1, 2))
        if blinded:
            assert (lost > 0.5).mean() > 0.05
            assert (trial.rgb == 255).all(axis=-1).mean() > 0.05
        else:
            assert lost.max() < 0.35


def test_same_seed_same_trial_other_seed_other_trial(left_trial):
    again = _trial(circuit=Circuit("left", "wide"), speed=1.0, light="indoor_dim")
    for key in ("rgb", "depth", "silhouette", "joy", "vel"):
        assert np.array_equal(getattr(again, key), getattr(left_trial, key))
    assert again.contacts == left_trial.contacts and again.meta == left_trial.meta
    other = _trial(circuit=Circuit("left", "wide"), speed=1.0, light="indoor_dim", seed=1)
    assert other.meta.n_frames != left_trial.meta.n_frames or not np.array_equal(
        other.rgb, left_trial.rgb
    )


# --------------------------------------------------------------------------- datasets


def _digest(root: Path) -> dict[str, str]:
    return {
        str(p.relative_to(root)): hashlib.sha256(p.read_bytes()).hexdigest()
        for p in sorted(root.rglob("*"))
        if p.is_file()
    }


@pytest.mark.slow  # 20-170 s measured in the quick loop (2026-12-22, load 3-4)
def test_generate_dataset_round_trip_determinism_and_refusal(tmp_path):
    first, second = tmp_path / "a", tmp_path / "b"
    report = generate_dataset(
        first, participants=1, trials_per_circuit=1, size=32, seed=5, progress=False
    )
    assert report["trials"] == 12 and report["bytes"] > 0
    generate_dataset(
        second, participants=1, trials_per_circuit=1, size=32, seed=5, workers=2, progress=False
    )
    assert _digest(first) == _digest(second)

    data = open_dataset(first)
    assert data.info.synthetic and data.info.name == "walkintent-synthetic"
    assert data.info.camera.width == 32 and data.info.crop_roi == crop_roi(32)
    assert len(data.trials) == 12
    trial = data.trials[0]
    assert trial.meta.true_onsets is not None and trial.contacts
    rgb, depth, sil = trial.read_rgb(), trial.read_depth(), trial.read_silhouette()
    assert rgb.shape == (trial.meta.n_frames, 32, 32, 3) and depth.dtype == np.uint16
    assert sil is not None and sil.any()
    assert set(np.unique(trial.joy)) == {STOP, WALK, trial.meta.circuit.turn_class}
    assert len(CLASSES) == 4

    with pytest.raises(OutputExistsError, match=str(first)):
        generate_dataset(first, participants=1, trials_per_circuit=1, size=32, progress=False)
    (tmp_path / "c").mkdir()
    (tmp_path / "c" / "junk.txt").write_text("x")
    generate_dataset(
        tmp_path / "c",
        participants=1,
        trials_per_circuit=1,
        size=32,
        seed=5,
        force=True,
        progress=False,
    )
    assert _digest(tmp_path / "c") == _digest(first)
