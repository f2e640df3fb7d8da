"""The left/right mirror of kinematic clips (temporal.mirror): the layout's mirror is an
involution that makes the generator's right turns look like its left turns, and the training
dataset mirrors a share of its clips, labels swapped, repeatably from the seed."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from walkintent.config import load_config, validate, with_overrides
from walkintent.data.cache import PrepParams
from walkintent.data.clips import ClipOptions
from walkintent.data.format import open_dataset
from walkintent.data.schema import CLASS_INDEX
from walkintent.errors import ConfigError, WalkIntentError
from walkintent.kinematics.clips import KinematicClipDataset, tick_features
from walkintent.kinematics.features import LEG_FEATURES, ODOMETRY_FEATURES, TRUTH_EXTRA_FEATURES
from walkintent.kinematics.mirror import mirror_labels, mirror_layout
from walkintent.kinematics.streams import truth_stream
from walkintent.synthetic.generator import generate_dataset

ALL = LEG_FEATURES + ODOMETRY_FEATURES + TRUTH_EXTRA_FEATURES
RIGHT, LEFT = CLASS_INDEX["turn_right"], CLASS_INDEX["turn_left"]


@pytest.fixture(scope="module")
def turning(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """One participant's trials at 32 px, both turn directions (truth written by synth)."""
    root = tmp_path_factory.mktemp("mirror") / "data"
    generate_dataset(root, participants=1, trials_per_circuit=1, size=32, seed=4, progress=False)
    return root


def test_the_mirror_swaps_the_legs_flips_lateral_signs_and_undoes_itself() -> None:
    source, sign = mirror_layout(ALL)
    rows = np.random.default_rng(0).normal(size=(6, len(ALL))).astype(np.float32)
    rows[2, 5] = np.nan
    mirrored = rows[:, source] * sign
    np.testing.assert_array_equal(mirrored[:, source] * sign, rows)  # NaN stays NaN
    col = {name: i for i, name in enumerate(ALL)}
    for name, twin, factor in [
        ("left_foot_x", "right_foot_x", -1),
        ("d_right_foot_yaw", "d_left_foot_yaw", -1),
        ("left_shank_pitch", "right_shank_pitch", 1),
        ("right_foot_z", "left_foot_z", 1),
        ("feet_dx", "feet_dx", -1),
        ("feet_dy", "feet_dy", 1),
        ("d_feet_distance", "d_feet_distance", 1),
        ("walker_yaw_rate", "walker_yaw_rate", -1),
        ("pelvis_heading", "pelvis_heading", -1),
        ("d_pelvis_heading", "d_pelvis_heading", -1),
        ("pelvis_x", "pelvis_x", 1),
    ]:
        np.testing.assert_array_equal(mirrored[:, col[name]], factor * rows[:, col[twin]])
    labels = np.array([0, 1, RIGHT, LEFT, RIGHT, -100])
    assert mirror_labels(labels).tolist() == [0, 1, LEFT, RIGHT, LEFT, -100]


def test_a_feature_without_a_mirror_is_an_error_naming_it() -> None:
    with pytest.raises(WalkIntentError, match="'phase_left'"):
        mirror_layout(["left_foot_x", "right_foot_x", "phase_left"])
    with pytest.raises(WalkIntentError, match="'left_foot_yaw' mirrors to 'right_foot_yaw'"):
        mirror_layout(["left_foot_yaw"])


def test_a_mirrored_right_turn_moves_like_a_left_turn(turning: Path) -> None:
    """On the generator's truth: during the turn, the mirrored right turn's heading rate, feet
    yaw and pelvis heading have the left turn's signs and sizes, not the right turn's."""
    trials = open_dataset(turning).trials

    def turn_mean(turn: str) -> tuple[tuple[str, ...], np.ndarray]:
        means, names = [], ()
        for trial in (t for t in trials if t.meta.circuit.turn == turn):
            stream = truth_stream(trial, extras=True)
            onsets = trial.meta.true_onsets
            inside = (stream.camera_frames >= onsets["turn"]) & (
                stream.camera_frames < onsets["walk_after_turn"]
            )
            means.append(np.nanmean(stream.values[inside], axis=0))
            names = stream.names
        return names, np.mean(means, axis=0)

    names, right = turn_mean("right")
    _, left = turn_mean("left")
    source, sign = mirror_layout(names)
    mirrored = right[source] * sign
    for name in ("d_pelvis_heading", "pelvis_heading", "left_foot_yaw", "right_foot_yaw"):
        i = names.index(name)
        assert abs(mirrored[i] - left[i]) < abs(right[i] - left[i]), name
    i = names.index("d_pelvis_heading")
    assert right[i] < 0 < left[i] and np.sign(mirrored[i]) == np.sign(left[i])


def _dataset(root: Path, mirror: float, seed: int = 0) -> KinematicClipDataset:
    trials = open_dataset(root).trials
    params = PrepParams()
    names = truth_stream(trials[0]).names
    features = [tick_features(truth_stream(t), params.frames(t), t.meta.trial_id) for t in trials]
    return KinematicClipDataset(
        trials,
        features,
        [params.frames(t) for t in trials],
        ClipOptions(clip_len=48, stride=16, warmup=8),
        names=names,
        mirror=mirror,
        seed=seed,
    )


def test_the_dataset_mirrors_a_share_of_its_clips_repeatably(turning: Path) -> None:
    plain, half = _dataset(turning, 0.0), _dataset(turning, 0.5, seed=7)
    source, sign = mirror_layout(truth_stream(open_dataset(turning).trials[0]).names)
    keys = [(epoch, i) for epoch in range(3) for i in range(len(plain))]
    flags = [half.mirrored(*k) for k in keys]
    assert 0.3 < np.mean(flags) < 0.7  # about half of the draws
    again, other = _dataset(turning, 0.5, seed=7), _dataset(turning, 0.5, seed=8)
    assert flags == [again.mirrored(*k) for k in keys]  # the seed's draws
    assert flags != [other.mirrored(*k) for k in keys]
    assert not any(plain.mirrored(*k) for k in keys)
    turned = 0
    for key, flipped in zip(keys[:40], flags[:40], strict=True):
        x0, y0, m0, s0 = plain[key]
        x1, y1, m1, s1 = half[key]
        assert np.array_equal(m0.numpy(), m1.numpy()) and np.array_equal(s0.numpy(), s1.numpy())
        if not flipped:
            np.testing.assert_array_equal(x1.numpy(), x0.numpy())
            assert y1.tolist() == y0.tolist()
            continue
        np.testing.assert_array_equal(x1.numpy(), x0.numpy()[:, source] * sign)
        assert y1.tolist() == mirror_labels(y0.numpy()).tolist()
        turned += int(((y0 == RIGHT) | (y0 == LEFT)).any())
    assert turned > 0  # some mirrored clip held a turn whose direction swapped


def test_mirror_is_validated_and_only_for_kinematic_inputs() -> None:
    base = load_config("approach4")
    assert validate(with_overrides(base, {"temporal.mirror": 0.5}))["temporal"]["mirror"] == 0.5
    with pytest.raises(ConfigError, match=r"temporal.mirror must be in \[0, 1\]"):
        validate(with_overrides(base, {"temporal.mirror": 1.5}))
    with pytest.raises(ConfigError, match="temporal.mirror mirrors kinematic features"):
        validate(with_overrides(base, {"temporal.mirror": 0.5, "temporal.inputs": "frames"}))


def test_the_config_mirrors_the_training_clips_only(tiny_synthetic: Path) -> None:
    from walkintent.config import experiment_config
    from walkintent.run.recipe import build_datamodule

    config = with_overrides(
        load_config("approach4"),
        {
            "temporal.mirror": 0.25,
            "temporal.kinematics": "truth",
            "temporal.layers": 2,
            "split.val": [2],
            "split.test": [3],
            "temporal.clip_len": 48,
        },
    )
    dm = build_datamodule(experiment_config(config), tiny_synthetic)
    train, val = dm._dataset("train"), dm._dataset("val")
    assert dm.hparams["mirror"] == 0.25
    assert train.mirror == 0.25 and val.mirror == 0.0
    draws = [train.mirrored(0, i) for i in range(len(train))]
    assert 0.1 < np.mean(draws) < 0.4
    assert not any(val.mirrored(0, i) for i in range(len(val)))
