"""Approach 4's whole-trial clips: labels against a hand-labelled trial, clip layout, loss masks,
augmentation, balanced sampling, and the clip DataModule on the tiny dataset."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest
import torch
from conftest import SIZE, encoded_frames, write_one_trial

from walkintent.data.augment import Augmenter
from walkintent.data.cache import FrameCache, PrepParams
from walkintent.data.clip_datamodule import ClipDataModule
from walkintent.data.clips import ClipDataset, ClipOptions, EpochWeightedSampler, clip_spans
from walkintent.data.datamodule import WalkIntentDataModule
from walkintent.data.datasets import TrialWindowDataset
from walkintent.data.format import TrialRecording, open_dataset
from walkintent.data.labels import (
    NO_CHANGE_S,
    later_labels,
    seconds_since_change,
    trial_labels,
    window_labels,
)
from walkintent.data.schema import (
    CLASSES,
    STOP,
    TURN_RIGHT,
    WALK,
    CameraInfo,
    Circuit,
    FootContact,
    TrialData,
    TrialMeta,
)
from walkintent.data.splits import Split
from walkintent.errors import ConfigError

S, W, R = STOP, WALK, TURN_RIGHT
FPS = 30.0
N = 60  # camera frames: 30 target-rate (15 Hz) frames, 27 four-frame windows
SYNC = 6


def _runs(*runs: tuple[int, int]) -> np.ndarray:
    return np.concatenate([np.full(n, c, dtype=np.int64) for c, n in runs])


# The hand-labelled trial (camera rate).
JOY = _runs((S, 10), (W, 14), (R, 12), (W, 12), (S, 12))  # changes at 10, 24, 36, 48
VEL = _runs((S, 12), (W, 10), (R, 16), (W, 8), (S, 14))  # changes at 12, 22, 38, 46
# One heel strike at camera frame SYNC + round(time_s * FPS) = 14.  It moves JOY's 10 → 14
# (4 frames, within 0.5 s = 15 frames); 24 stays (its nearest contact, 14, is the already
# snapped previous transition: a snap must not cross it); 36 and 48 stay (too far).
CONTACT_S = 8 / FPS
JOY_SNAPPED = _runs((S, 14), (W, 10), (R, 12), (W, 12), (S, 12))
# later: a class once both moved to it: max of the starts (14, 24, 38, 48)
LATER = _runs((S, 14), (W, 10), (R, 14), (W, 10), (S, 12))
ONSETS = {"walk": 11, "turn": 23, "walk_after_turn": 37, "stop": 47}
FROM_ONSETS = _runs((S, 11), (W, 12), (R, 14), (W, 10), (S, 13))
# window j ends at camera frame 6 + 2 j (j = 0..26)
WIN_CAM = np.arange(6, 60, 2)
WIN_SNAPPED = _runs((S, 4), (W, 5), (R, 6), (W, 6), (S, 6))  # cam 6-12, 14-22, 24-34, 36-46, 48-58
# Δ = 0.2 s: 6 camera frames ahead, clamped to frame 59 for the last 3 windows
WIN_SNAPPED_AHEAD = _runs((S, 1), (W, 5), (R, 6), (W, 6), (S, 9))


@pytest.fixture(scope="module")
def hand_trial(tmp_path_factory: pytest.TempPathFactory) -> TrialRecording:
    root = tmp_path_factory.mktemp("hand") / "data"
    camera = CameraInfo(fps=FPS, width=SIZE, height=SIZE, fx=30.0, fy=30.0, cx=16.0, cy=16.0)
    meta = TrialMeta("P01_T01", 1, Circuit("right", "wide"), 0.7, "indoor", N, SYNC, ONSETS)
    data = TrialData(
        meta=meta,
        rgb=encoded_frames(N, 7),
        depth=np.full((N, SIZE, SIZE), 1000, dtype=np.uint16),
        joy=JOY,
        vel=VEL,
        contacts=[FootContact(CONTACT_S, "right", "heel_strike")],
    )
    return write_one_trial(root, camera, data, (8, 0, 16, SIZE), rgb_format="png")


@pytest.fixture(scope="module")
def hand_frames(hand_trial: TrialRecording, tmp_path_factory: pytest.TempPathFactory):
    return FrameCache(tmp_path_factory.mktemp("hand-cache"), PrepParams()).trial_frames(hand_trial)


# --------------------------------------------------------------------------- labels


def test_label_sources_against_hand_labels(hand_trial: TrialRecording) -> None:
    np.testing.assert_array_equal(hand_trial.contact_frames(), [14])
    np.testing.assert_array_equal(trial_labels(hand_trial), JOY_SNAPPED)
    np.testing.assert_array_equal(trial_labels(hand_trial, "joy_snapped"), JOY_SNAPPED)
    np.testing.assert_array_equal(trial_labels(hand_trial, "vel"), VEL)
    np.testing.assert_array_equal(trial_labels(hand_trial, "later"), LATER)
    np.testing.assert_array_equal(trial_labels(hand_trial, "onsets"), FROM_ONSETS)
    for source in ("joy_snapped", "vel", "later", "onsets"):
        assert trial_labels(hand_trial, source).dtype == np.int64
    # max_snap_s below the 4-frame move: the transition stays
    np.testing.assert_array_equal(trial_labels(hand_trial, max_snap_s=0.1), JOY)
    no_contacts = dataclasses.replace(hand_trial, contacts=None)
    np.testing.assert_array_equal(trial_labels(no_contacts, "joy_snapped"), JOY)
    with pytest.raises(ConfigError, match="unknown label source"):
        trial_labels(hand_trial, "joy")


def test_onsets_without_true_onsets_is_a_config_error(hand_trial: TrialRecording) -> None:
    bare = dataclasses.replace(
        hand_trial, meta=dataclasses.replace(hand_trial.meta, true_onsets=None)
    )
    with pytest.raises(ConfigError, match="needs synthetic true onsets") as info:
        trial_labels(bare, "onsets")
    assert "P01_T01" in str(info.value) and str(hand_trial.path) in str(info.value)
    left = dataclasses.replace(
        hand_trial,
        meta=dataclasses.replace(
            hand_trial.meta, circuit=Circuit("left", "wide"), true_onsets={"walk": 5, "turn": 9}
        ),
    )
    np.testing.assert_array_equal(trial_labels(left, "onsets"), _runs((S, 5), (W, 4), (3, N - 9)))


def test_later_before_any_agreement_is_joy() -> None:
    np.testing.assert_array_equal(later_labels([1, 1, 0, 0, 2], [2, 0, 0, 1, 1]), [1, 1, 0, 0, 0])


def test_window_labels_and_anticipation(hand_trial: TrialRecording) -> None:
    labels = trial_labels(hand_trial)
    np.testing.assert_array_equal(window_labels(labels, WIN_CAM, FPS), WIN_SNAPPED)
    ahead = window_labels(labels, WIN_CAM, FPS, anticipation_s=0.2)  # round(0.2 * 30) = 6
    np.testing.assert_array_equal(ahead, WIN_SNAPPED_AHEAD)
    np.testing.assert_array_equal(ahead, labels[np.minimum(WIN_CAM + 6, N - 1)])
    # 0.21 s also rounds to 6 frames; a horizon past the end gives the last frame's label
    np.testing.assert_array_equal(window_labels(labels, WIN_CAM, FPS, 0.21), ahead)
    np.testing.assert_array_equal(window_labels(labels, WIN_CAM, FPS, 10.0), np.full(27, S))
    with pytest.raises(ValueError):
        window_labels(labels, WIN_CAM, FPS, -0.1)


def test_seconds_since_change() -> None:
    labels = np.array([0, 0, 1, 1, 1, 2, 0])
    times = np.array([0.2, 0.3, 0.4, 0.5, 0.7, 0.8, 1.0])
    since = seconds_since_change(labels, times)
    assert since.dtype == np.float32
    expected = [NO_CHANGE_S, NO_CHANGE_S + 0.1, 0.0, 0.1, 0.3, 0.0, 0.0]
    np.testing.assert_allclose(since, expected, atol=1e-4)
    assert seconds_since_change(np.zeros(0), np.zeros(0)).shape == (0,)


def test_dataset_labels_match_the_trial_window_dataset(
    hand_trial: TrialRecording, hand_frames
) -> None:
    np.testing.assert_array_equal(hand_frames.camera_frames[3:], WIN_CAM)
    ds = ClipDataset([hand_trial], [hand_frames], "add", SIZE, options=ClipOptions(clip_len=27))
    assert ds.clips.tolist() == [[0, 0, 27]]
    np.testing.assert_array_equal(ds.clip_labels(0), WIN_SNAPPED)
    trial_ds = TrialWindowDataset(hand_trial, hand_frames, "add", image_size=SIZE)
    np.testing.assert_array_equal(ds.clip_labels(0), trial_ds.labels)
    ahead = ClipDataset([hand_trial], [hand_frames], "add", SIZE,
                        options=ClipOptions(clip_len=27, anticipation_s=0.2))  # fmt: skip
    np.testing.assert_array_equal(ahead.clip_labels(0), WIN_SNAPPED_AHEAD)
    for source, camera in (("vel", VEL), ("later", LATER), ("onsets", FROM_ONSETS)):
        other = ClipDataset([hand_trial], [hand_frames], "add", SIZE,
                            options=ClipOptions(clip_len=27, label_source=source))  # fmt: skip
        np.testing.assert_array_equal(other.clip_labels(0), camera[WIN_CAM])
    # since_s over the clip: the first run from NO_CHANGE_S, then from each change (times cam/30)
    since = ds.clip_since(0)
    np.testing.assert_allclose(since[:4], NO_CHANGE_S + np.arange(4) * 2 / FPS, rtol=1e-6)
    np.testing.assert_allclose(since[4:9], np.arange(5) * 2 / FPS, atol=1e-6)
    np.testing.assert_allclose(since[9:15], np.arange(6) * 2 / FPS, atol=1e-6)


# --------------------------------------------------------------------------- clips and masks


def _window_ends_of(images: torch.Tensor) -> np.ndarray:
    """The target-rate end of each ``add`` window from its pixels: R·1020 = Σ camera frames of
    the window = 2(e-3) + ... + 2e = 8e - 12."""
    red = images[:, 0, 0, 0].double().numpy() * 1020.0
    return np.round((red + 12.0) / 8.0).astype(int)


def test_training_clips_starts_and_warmup_mask(hand_trial: TrialRecording, hand_frames) -> None:
    assert [(f, n) for f, n, _ in clip_spans(27, 8, 6, 2)] == [
        (0, 8), (6, 8), (12, 8), (18, 8), (19, 8)  # last one aligned to the trial's end
    ]  # fmt: skip
    ds = ClipDataset([hand_trial], [hand_frames], "add", SIZE,
                     options=ClipOptions(clip_len=8, stride=6, warmup=2))  # fmt: skip
    assert ds.clips.tolist() == [[0, 0, 8], [0, 6, 8], [0, 12, 8], [0, 18, 8], [0, 19, 8]]
    first = [True] * 8
    later = [False, False] + [True] * 6
    assert ds.loss_mask.tolist() == [first, later, later, later, later]
    images, labels, mask, since = ds[(3, 1)]
    assert images.shape == (8, 3, SIZE, SIZE) and images.dtype == torch.float32
    assert labels.dtype == torch.int64 and mask.dtype == torch.bool
    assert since.dtype == torch.float32 and labels.shape == mask.shape == since.shape == (8,)
    np.testing.assert_array_equal(_window_ends_of(images), np.arange(6, 14) + 3)
    np.testing.assert_array_equal(labels.numpy(), WIN_SNAPPED[6:14])
    np.testing.assert_array_equal(mask.numpy(), later)
    # exact multiple: no extra clip
    assert [f for f, _, _ in clip_spans(26, 8, 6, 2)] == [0, 6, 12, 18]


def test_cover_clips_give_every_window_its_loss_once(
    hand_trial: TrialRecording, hand_frames
) -> None:
    ds = ClipDataset([hand_trial], [hand_frames], "add", SIZE,
                     options=ClipOptions(clip_len=10, warmup=3, cover=True))  # fmt: skip
    # hop = clip_len - warmup = 7; the last clip aligned to the end (windows 17..26)
    assert ds.clips.tolist() == [[0, 0, 10], [0, 7, 10], [0, 14, 10], [0, 17, 10]]
    assert ds.loss_mask.tolist() == [
        [True] * 10,
        [False] * 3 + [True] * 7,
        [False] * 3 + [True] * 7,
        [False] * 7 + [True] * 3,
    ]
    times = np.zeros(27, dtype=int)
    for (_, first, length), mask in zip(ds.clips, ds.loss_mask, strict=True):
        times[first : first + length] += mask[:length]
    np.testing.assert_array_equal(times, np.ones(27))
    assert ds.class_counts() == {"stop": 10, "walk": 11, "turn_right": 6, "turn_left": 0}
    for n in range(1, 60):  # every length, every warm-up
        for warmup in (0, 1, 4, 9):
            spans = clip_spans(n, 10, 1, warmup, cover=True)
            hits = np.zeros(n, dtype=int)
            for first, length, mask in spans:
                hits[first : first + length] += mask
                assert first == 0 or not mask[:warmup].any()
            np.testing.assert_array_equal(hits, np.ones(n))


def test_short_trial_pads_with_the_last_window(hand_trial: TrialRecording, hand_frames) -> None:
    assert [(f, n, m.tolist()) for f, n, m in clip_spans(5, 8, 6, 2)] == [(0, 5, [True] * 5)]
    assert clip_spans(0, 8, 6, 2) == []
    ds = ClipDataset([hand_trial], [hand_frames], "add", SIZE, options=ClipOptions(clip_len=32))
    assert ds.clips.tolist() == [[0, 0, 27]]
    images, labels, mask, since = ds[0]
    assert images.shape == (32, 3, SIZE, SIZE)
    np.testing.assert_array_equal(_window_ends_of(images), [*range(3, 30), *[29] * 5])
    np.testing.assert_array_equal(labels.numpy(), [*WIN_SNAPPED, *[WIN_SNAPPED[-1]] * 5])
    np.testing.assert_array_equal(mask.numpy(), [True] * 27 + [False] * 5)
    assert since[-1] == since[26]


def test_one_augmentation_per_clip(hand_trial: TrialRecording, hand_frames) -> None:
    # every dif window of the encoded frames is the same image (R: last - first = 6 frames), so
    # one augmentation per clip gives equal images within a clip
    plain = ClipDataset([hand_trial], [hand_frames], "dif", SIZE,
                        options=ClipOptions(clip_len=8, stride=2))  # fmt: skip
    aug = ClipDataset([hand_trial], [hand_frames], "dif", SIZE,
                      options=ClipOptions(clip_len=8, stride=2),
                      augmenter=Augmenter("dif", seed=3))  # fmt: skip
    reference = plain[0][0][0]
    changed = 0
    for i in range(len(aug)):
        images = aug[(1, i)][0]
        for image in images[1:]:
            torch.testing.assert_close(image, images[0])
        changed += not torch.equal(images[0], reference)
        torch.testing.assert_close(aug[(1, i)][0], images)  # deterministic per key
    assert changed >= len(aug) // 2
    assert not all(torch.equal(aug[(1, i)][0], aug[(2, i)][0]) for i in range(len(aug)))


# --------------------------------------------------------------------------- sampling


def _shares(ds: ClipDataset, weights: np.ndarray) -> np.ndarray:
    per_clip = np.stack(
        [np.bincount(ds.clip_labels(i)[ds.loss_mask[i]], minlength=4) for i in range(len(ds))]
    )
    expected = weights @ per_clip
    return expected / expected.sum()


def test_balanced_weights_move_loss_windows_towards_uniform(
    tiny_dataset: Path, tmp_path: Path
) -> None:
    recordings = open_dataset(tiny_dataset)
    trials = recordings.trials[:4]  # right and left turns
    cache = FrameCache(tmp_path / "cache", PrepParams())
    ds = ClipDataset(trials, [cache.trial_frames(t) for t in trials], "dif", SIZE,
                     options=ClipOptions(clip_len=12, stride=4, warmup=2))  # fmt: skip
    uniform = ds.clip_weights(False)
    balanced = ds.clip_weights(True)
    assert uniform.dtype == balanced.dtype == np.float64
    np.testing.assert_allclose(uniform, 1.0 / len(ds))
    assert balanced.sum() == pytest.approx(1.0) and (balanced > 0).all()
    before = np.abs(_shares(ds, uniform) - 0.25).sum()
    after = np.abs(_shares(ds, balanced) - 0.25).sum()
    assert after < before / 2, (_shares(ds, uniform), _shares(ds, balanced))
    counts = ds.class_counts()
    assert counts["stop"] > 2 * counts["turn_right"] > 0 and counts["turn_left"] > 0


def test_weighted_sampler_is_deterministic() -> None:
    weights = np.array([0.0, 1.0, 0.0, 3.0, 2.0])
    a = EpochWeightedSampler(weights, seed=7)
    b = EpochWeightedSampler(weights, seed=7)
    assert len(a) == 5
    first, again = list(a), list(b)
    assert first == again and all(e == 0 for e, _ in first)
    second = list(a)  # the next epoch
    assert all(e == 1 for e, _ in second)
    b.set_epoch(1)
    assert list(b) == second
    many = [i for _, i in EpochWeightedSampler(weights, seed=7, num_samples=3000)]
    assert len(many) == 3000 and not {0, 2} & set(many)
    assert np.bincount(many, minlength=5)[3] / 3000 == pytest.approx(0.5, abs=0.05)
    assert [i for _, i in EpochWeightedSampler(weights, seed=8, num_samples=50)] != many[:50]
    with pytest.raises(ValueError):
        EpochWeightedSampler(np.zeros(3))


# --------------------------------------------------------------------------- DataModule

SPLIT = Split(train=(1, 2), val=(3,), test=(4,))


def test_clip_datamodule_batches_and_unchanged_paper_counts(
    tiny_dataset: Path, tmp_path: Path
) -> None:
    common = dict(data_dir=tiny_dataset, split=SPLIT, image_size=SIZE, batch_size=4,
                  num_workers=0, cache_dir=tmp_path / "cache")  # fmt: skip
    dm = ClipDataModule(**common, clip_len=8, clip_stride=4, eval_clip_len=16, warmup=2)
    json.dumps(dict(dm.hparams))  # JSON-safe
    assert dm.hparams["clip_len"] == 8 and dm.hparams["label_source"] == "joy_snapped"
    dm.prepare_data()
    dm.setup("fit")
    images, labels, mask, since = next(iter(dm.train_dataloader()))
    assert images.shape == (4, 8, 3, SIZE, SIZE) and images.dtype == torch.float32
    assert labels.shape == mask.shape == since.shape == (4, 8)
    assert labels.dtype == torch.int64 and mask.dtype == torch.bool
    assert since.dtype == torch.float32
    val = dm.datasets["val"]
    assert (
        val.options.cover and val.augmenter is None and dm.datasets["train"].augmenter is not None
    )
    vi, vl, vm, vs = next(iter(dm.val_dataloader()))
    assert vi.shape == (2, 16, 3, SIZE, SIZE)  # 4 * 8 // 16 clips: as many windows as training
    assert vl.shape == vm.shape == vs.shape == (2, 16)
    # every val window gets its loss once: loss windows = all windows of the val trials
    n_windows = sum(f.shape[0] - 3 for f in val.frames)
    assert int(val.loss_mask.sum()) == n_windows == sum(val.class_counts().values())
    # the same epoch draws the same clips
    order = [i for _, i in dm.train_dataloader().sampler]
    assert order == [i for _, i in EpochWeightedSampler(dm.datasets["train"].clip_weights(True),
                                                        dm.seed)]  # fmt: skip

    summary = dm.summary()
    for part in ("train", "val", "test"):
        if part not in dm.datasets:
            dm.setup("test")
        ds = dm.datasets[part]
        assert summary["clips"][part]["clips"] == len(ds)
        counts = summary["clips"][part]["loss_windows"]
        assert {c: counts[c] for c in CLASSES} == ds.class_counts()
    paper = WalkIntentDataModule(**common)
    assert {k: v for k, v in summary.items() if k != "clips"} == paper.summary()
    paper.setup("fit")
    assert len(paper.datasets["train"]) == 2 * 4 * 2 * 37  # as test_datamodule.py
    assert paper.datasets["train"].class_counts() == dict.fromkeys(CLASSES, 148)


def test_clip_datamodule_rejects_bad_temporal_settings(tiny_dataset: Path) -> None:
    with pytest.raises(ConfigError, match="warmup"):
        ClipDataModule(tiny_dataset, clip_len=8, warmup=8)
    with pytest.raises(ConfigError, match="warmup"):
        ClipDataModule(tiny_dataset, warmup=None)  # type: ignore[arg-type]
    with pytest.raises(ConfigError, match="label source"):
        ClipDataModule(tiny_dataset, label_source="joy")
    with pytest.raises(ConfigError, match="masks"):
        ClipDataModule(tiny_dataset, masks="silhouette")
