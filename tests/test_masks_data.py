"""Leg masks for approach 3: union rule, crop/resize alignment, augmentation, cache, DataModule.

The hand-made dataset has, in every camera frame ``t``, a leg silhouette made of a static square
(rows 8..15, columns 12..19: inside the crop ROI ``(8, 0, 16, 32)``) and one moving pixel that
encodes ``t`` (row ``(t // 8) % 32``, column ``t % 8``: left of the ROI, so the crop removes it).
The RGB frames are white exactly where the silhouette is and black elsewhere, so the ``add``
image of a window is 1.0 on the square and 0.25 on each of the window's moving pixels.
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest
import torch
from conftest import CAMERA, SIZE, make_dataset, make_trial

from walkintent.data.augment import AugmentConfig, Augmenter
from walkintent.data.cache import FrameCache
from walkintent.data.datamodule import WalkIntentDataModule
from walkintent.data.datasets import WindowDataset
from walkintent.data.format import TrialRecording, open_dataset
from walkintent.data.inputs import make_input, make_mask, resize_mask, window_union
from walkintent.data.schema import DatasetInfo, Participant
from walkintent.data.splits import Split
from walkintent.data.writer import write_dataset_info, write_trial
from walkintent.errors import ConfigError
from walkintent.masks.registry import MASK_SOURCES, MaskSource

SPLIT = Split(train=(1,), val=(2,), test=(3,))
ROI = (8, 0, 16, SIZE)
SQUARE = (slice(8, 16), slice(12, 20))  # rows, columns of the static part of the silhouette


def moving_pixel(t: np.ndarray | int) -> tuple[np.ndarray, np.ndarray]:
    t = np.asarray(t)
    return (t // 8) % SIZE, t % 8


def silhouettes(n: int) -> np.ndarray:
    sil = np.zeros((n, SIZE, SIZE), dtype=bool)
    sil[(slice(None), *SQUARE)] = True
    rows, cols = moving_pixel(np.arange(n))
    sil[np.arange(n), rows, cols] = True
    return sil


def expected_union(camera_frames: np.ndarray) -> np.ndarray:
    """The full-resolution union mask of a window of camera frames."""
    out = np.zeros((SIZE, SIZE), dtype=np.float32)
    out[SQUARE] = 1.0
    rows, cols = moving_pixel(camera_frames)
    out[rows, cols] = 1.0
    return out


def write_silhouette_dataset(root: Path, participants: tuple[int, ...] = (1, 2, 3)) -> Path:
    people = tuple(Participant(p) for p in participants)
    write_dataset_info(root, DatasetInfo("tiny-sil", CAMERA, ROI, people, synthetic=True))
    for p in participants:
        for t in range(2):
            trial = make_trial(f"P{p:02d}_T{t + 1:02d}", p, "right" if t == 0 else "left", 0)
            sil = silhouettes(trial.meta.n_frames)
            rgb = np.repeat((sil * np.uint8(255))[..., None], 3, axis=-1)
            write_trial(root, dataclasses.replace(trial, rgb=rgb, silhouette=sil), rgb_format="png")
    return root


@pytest.fixture(scope="session")
def sil_dataset(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """3 participants × 2 trials with silhouettes (read-only)."""
    return write_silhouette_dataset(tmp_path_factory.mktemp("sil") / "data")


@pytest.fixture(scope="session")
def plain_dataset(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A dataset without silhouettes (like real data)."""
    return make_dataset(tmp_path_factory.mktemp("plain") / "data", (1, 2, 3), 1)


@pytest.fixture
def silhouette_reads(monkeypatch: pytest.MonkeyPatch) -> list[int]:
    """Counts TrialRecording.read_silhouette calls (frames asked for each)."""
    calls: list[int] = []
    original = TrialRecording.read_silhouette

    def counting(self, frames=None):
        calls.append(-1 if frames is None else len(frames))
        return original(self, frames)

    monkeypatch.setattr(TrialRecording, "read_silhouette", counting)
    return calls


def _dm(data: Path, cache: Path, **kw) -> WalkIntentDataModule:
    args = dict(data_dir=data, split=SPLIT, image_size=SIZE, batch_size=8, num_workers=0,
                cache_dir=cache, input_form="add", augment=False, masks="silhouette")  # fmt: skip
    args.update(kw)
    return WalkIntentDataModule(**args)


# -- the window rule on hand-made masks -------------------------------------------------------


def test_window_mask_is_the_union_of_its_frames() -> None:
    masks = np.zeros((4, 8, 8), dtype=bool)
    for k in range(4):
        masks[k, k, 2 * k] = True
    expected = np.zeros((8, 8), dtype=np.float32)
    expected[[0, 1, 2, 3], [0, 2, 4, 6]] = 1.0
    np.testing.assert_array_equal(window_union(masks), expected.astype(bool))
    out = make_mask(masks, 8)
    assert out.dtype == np.float32
    np.testing.assert_array_equal(out, expected)


def test_mask_resize_thresholds_coverage_at_one_half_and_pads_with_background() -> None:
    # 2×2 blocks covered by 0, 1, 2, 3 and 4 of their pixels, on an 4×10 (wide) mask.
    mask = np.zeros((4, 10), dtype=bool)
    for k, n in enumerate([0, 1, 2, 3, 4]):
        mask[0:2, 2 * k : 2 * k + 2].flat[:n] = True
    out = resize_mask(mask, 5)  # 4×10 → 2×5, padded to 5×5: 1 row above, 2 below
    expected = np.zeros((5, 5), dtype=np.float32)
    expected[1, :] = [0, 0, 1, 1, 1]
    np.testing.assert_array_equal(out, expected)
    # Enlarging (bilinear, then >= 0.5): a one-pixel mask becomes the 2×2 block over it.
    one = np.zeros((2, 4), dtype=bool)
    one[0, 1] = True
    big = resize_mask(one, 8)  # 2×4 → 4×8 at rows 2..5
    expected = np.zeros((8, 8), dtype=np.float32)
    expected[2:4, 2:4] = 1.0
    np.testing.assert_array_equal(big, expected)


def test_mask_crop_and_resize_match_the_image() -> None:
    frames = np.zeros((4, 32, 32, 3), dtype=np.uint8)
    masks = np.zeros((4, 32, 32), dtype=bool)
    frames[:, 5:17, 13:22] = 255  # odd bounds: ties and partial coverage after the resize
    masks[:, 5:17, 13:22] = True
    for roi in (None, ROI, (3, 2, 27, 20)):
        for size in (16, 24, 48):
            image = make_input(frames, "add", size, roi)
            mask = make_mask(masks, size, roi)
            np.testing.assert_array_equal(mask, (image[..., 0] >= 0.5).astype(np.float32))


# -- the dataset's masks ----------------------------------------------------------------------


def test_dataset_items_carry_the_union_of_their_window(sil_dataset: Path, tmp_path: Path) -> None:
    dm = _dm(sil_dataset, tmp_path / "cache")
    dm.setup("fit")
    train = dm.datasets["train"]
    assert len(train) == 2 * 2 * 37  # masks change nothing in the counts
    assert dm.summary()["classification"]["train"]["total"] == len(train)
    for index in (0, 5, 36, 37, len(train) - 1):
        e, s, w = (int(v) for v in train.windows[index])
        cams = train.entries[e].camera_frames[s, w : w + 4]
        image, label, mask = train[index]
        assert mask.shape == (1, SIZE, SIZE) and mask.dtype == torch.float32
        assert label == train.labels[index]
        np.testing.assert_array_equal(mask[0].numpy(), expected_union(cams))
        # add image: 1 on the square, 0.25 on each moving pixel: non-zero exactly on the mask.
        np.testing.assert_array_equal((image[0] > 0).float(), mask[0])


@pytest.mark.parametrize("form", ["add", "dif"])
def test_cropped_resized_mask_aligns_with_the_image(
    sil_dataset: Path, tmp_path: Path, form: str
) -> None:
    dm = _dm(sil_dataset, tmp_path / "cache", crop=True, image_size=16, input_form=form)
    dm.setup("validate")
    val = dm.datasets["val"]
    # ROI 16×32 → 8×16 (area 2:1), padded by 4 columns each side; the moving pixels are cropped.
    expected = np.zeros((16, 16), dtype=np.float32)
    expected[4:8, 6:10] = 1.0
    for index in (0, 40, len(val) - 1):
        image, _, mask = val[index]
        np.testing.assert_array_equal(mask[0].numpy(), expected)
        if form == "add":
            np.testing.assert_array_equal(image[0].numpy(), expected)


def test_trial_datasets_offer_masks(sil_dataset: Path, tmp_path: Path) -> None:
    dm = _dm(sil_dataset, tmp_path / "cache")
    plain = dm.trial_datasets("test")
    assert len(plain[0][0]) == 2
    trials = dm.trial_datasets("test", with_masks=True)
    ds = trials[0]
    cams = ds.cached.camera_frames
    for index in (0, 100, len(ds) - 1):
        image, label, mask = ds[index]
        end = int(ds.ends[index])
        np.testing.assert_array_equal(mask[0].numpy(), expected_union(cams[end - 3 : end + 1]))
        np.testing.assert_array_equal(image, plain[0][index][0])
    with pytest.raises(ConfigError):
        _dm(sil_dataset, tmp_path / "cache", masks=None).trial_datasets("test", with_masks=True)


# -- augmentation -----------------------------------------------------------------------------


def _square_pair(size: int = 32) -> tuple[np.ndarray, np.ndarray]:
    image = np.zeros((size, size, 3), dtype=np.float32)
    mask = np.zeros((size, size), dtype=np.float32)
    image[8:20, 10:23] = 1.0
    mask[8:20, 10:23] = 1.0
    return image, mask


def test_spatial_augmentation_moves_image_and_mask_together() -> None:
    config = AugmentConfig(p_brightness_contrast=0.0, p_affine=1.0, p_blur=0.0)
    aug = Augmenter("add", seed=3, config=config)
    image, mask = _square_pair()
    moved = 0
    for index in range(40):
        out_image, out_mask = aug.pair(image.copy(), mask.copy(), epoch=0, index=index)
        assert out_mask.dtype == np.float32 and set(np.unique(out_mask)) <= {0.0, 1.0}
        inside, outside = out_image[..., 0] > 0.75, out_image[..., 0] < 0.25
        assert out_mask[inside].all() and not out_mask[outside].any()
        moved += not np.array_equal(out_mask, mask)
    assert moved > 30  # the affine did move the masks


def test_photometric_augmentation_leaves_the_mask_alone() -> None:
    config = AugmentConfig(p_brightness_contrast=1.0, p_affine=0.0, p_blur=1.0)
    aug = Augmenter("dif", seed=1, config=config)
    image, mask = _square_pair()
    image = 0.25 + 0.5 * image
    out_image, out_mask = aug.pair(image.copy(), mask.copy(), epoch=2, index=7)
    assert not np.allclose(out_image, image)
    np.testing.assert_array_equal(out_mask, mask)


def test_pair_augmentation_is_deterministic_and_matches_image_only() -> None:
    image, mask = _square_pair()
    image = 0.2 + 0.6 * image
    a = Augmenter("dif", seed=5)
    b = Augmenter("dif", seed=5)
    for index in range(10):
        ia, ma = a.pair(image.copy(), mask.copy(), 1, index)
        ib, mb = b.pair(image.copy(), mask.copy(), 1, index)
        np.testing.assert_array_equal(ia, ib)
        np.testing.assert_array_equal(ma, mb)
        np.testing.assert_array_equal(ia, a(image.copy(), 1, index))  # same draw as image-only


def test_augmented_masks_same_whatever_the_workers(sil_dataset: Path, tmp_path: Path) -> None:
    batches = []
    for workers in (0, 2):
        dm = _dm(sil_dataset, tmp_path / "cache", augment=True, seed=9, num_workers=workers)
        x, y, m = next(iter(dm.train_dataloader()))
        batches.append((x, y, m))
        assert not (m == 0).all()
    for a, b in zip(*batches, strict=True):
        torch.testing.assert_close(a, b, rtol=0, atol=0)


# -- cache ------------------------------------------------------------------------------------


def test_masks_are_cached_bitpacked_and_reused(
    sil_dataset: Path, tmp_path: Path, silhouette_reads: list[int]
) -> None:
    trial = open_dataset(sil_dataset).trials[0]
    cache_dir = tmp_path / "cache"
    first = FrameCache(cache_dir).masks(trial, 0, "silhouette")
    assert silhouette_reads == [80]
    assert first.shape == (2, 40, SIZE, SIZE // 8)
    packed = first.frames()
    assert isinstance(packed, np.memmap) and packed.dtype == np.uint8
    second = FrameCache(cache_dir).masks(trial, 0, "silhouette")
    assert silhouette_reads == [80]  # no second read
    np.testing.assert_array_equal(second.masks(), first.masks())
    sequences = FrameCache(cache_dir).sequences(trial, 0)
    np.testing.assert_array_equal(second.camera_frames, sequences.camera_frames)
    np.testing.assert_array_equal(second.masks(), silhouettes(450)[sequences.camera_frames])
    # The frame entry's key and files are those of a cache without masks.
    frame_only = tmp_path / "frames-only"
    FrameCache(frame_only).sequences(trial, 0)
    assert sorted(p.name for p in frame_only.iterdir()) == sorted(
        p.name for p in cache_dir.iterdir() if p.name.startswith("seq-")
    )
    assert len(list(cache_dir.glob("seqmask-*.npy"))) == 1
    assert len(list(cache_dir.glob("seqmask-*.json"))) == 1


def test_datamodule_reuses_cached_masks(
    sil_dataset: Path, tmp_path: Path, silhouette_reads: list[int]
) -> None:
    _dm(sil_dataset, tmp_path / "cache").prepare_data()
    assert len(silhouette_reads) == 6  # each trial once
    dm = _dm(sil_dataset, tmp_path / "cache", crop=True, image_size=16)  # another geometry
    dm.prepare_data()
    dm.setup()
    next(iter(dm.train_dataloader()))
    assert len(silhouette_reads) == 6


def test_corrupt_mask_entry_is_rebuilt(
    sil_dataset: Path, tmp_path: Path, silhouette_reads: list[int]
) -> None:
    trial = open_dataset(sil_dataset).trials[0]
    cache = FrameCache(tmp_path / "cache")
    good = cache.masks(trial, 0).masks()
    (npy,) = (tmp_path / "cache").glob("seqmask-*.npy")
    npy.write_bytes(npy.read_bytes()[:100])  # truncated
    np.testing.assert_array_equal(cache.masks(trial, 0).masks(), good)
    assert len(silhouette_reads) == 2
    (meta,) = (tmp_path / "cache").glob("seqmask-*.json")
    meta.write_text("{not json", encoding="utf-8")
    np.testing.assert_array_equal(cache.masks(trial, 0).masks(), good)
    assert len(silhouette_reads) == 3
    assert json.loads(meta.read_text(encoding="utf-8"))["source"]["name"] == "silhouette"


def test_mask_source_is_part_of_the_key(
    sil_dataset: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    def ones(trial: TrialRecording, frames: np.ndarray) -> np.ndarray:
        return np.ones((len(frames), trial.camera.height, trial.camera.width), dtype=bool)

    monkeypatch.setitem(MASK_SOURCES, "ones", MaskSource("ones", ones, "has no ones"))
    dm = _dm(sil_dataset, tmp_path / "cache", masks="ones")
    _, _, mask = dm._dataset("val")[0]
    assert (mask == 1).all()
    _, _, mask = _dm(sil_dataset, tmp_path / "cache")._dataset("val")[0]
    assert not (mask == 1).all()


# -- errors -----------------------------------------------------------------------------------


def test_no_silhouettes_is_a_config_error(plain_dataset: Path, tmp_path: Path) -> None:
    # one trial per participant: each split lacks classes, which is allowed here (the subject
    # is the masks' error)
    dm = _dm(plain_dataset, tmp_path / "cache", allow_missing_classes=True)
    with pytest.raises(ConfigError) as info:
        dm.prepare_data()
    message = str(info.value)
    assert "\n" not in message and "no silhouettes" in message and "depth" in message
    assert str(plain_dataset / "trials" / "P01_T01") in message
    # Without masks the same dataset still works.
    dm = _dm(plain_dataset, tmp_path / "cache", masks=None, allow_missing_classes=True)
    x, y = next(iter(dm.val_dataloader()))
    assert x.shape == (8, 3, SIZE, SIZE)


def test_unknown_mask_source_is_a_config_error(sil_dataset: Path, tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="unknown mask source 'nope'.*silhouette"):
        _dm(sil_dataset, tmp_path / "cache", masks="nope")


def test_window_dataset_checks_its_mask_entries(sil_dataset: Path, tmp_path: Path) -> None:
    trials = open_dataset(sil_dataset).trials
    cache = FrameCache(tmp_path / "cache")
    entries = [cache.sequences(trials[0], 0)]
    with pytest.raises(ValueError, match="same frames"):
        WindowDataset(entries, "add", SIZE, masks=[cache.masks(trials[0], 1)])


# -- the DataModule's batches -----------------------------------------------------------------


def test_loader_batches_with_masks(sil_dataset: Path, tmp_path: Path) -> None:
    dm = _dm(sil_dataset, tmp_path / "cache", augment=True, input_form="dif", crop=True,
             image_size=24)  # fmt: skip
    dm.prepare_data()
    dm.setup()
    for loader in (dm.train_dataloader(), dm.val_dataloader(), dm.test_dataloader()):
        x, y, m = next(iter(loader))
        assert x.shape == (8, 3, 24, 24) and x.dtype == torch.float32
        assert y.shape == (8,) and y.dtype == torch.int64
        assert m.shape == (8, 1, 24, 24) and m.dtype == torch.float32
        assert set(torch.unique(m).tolist()) <= {0.0, 1.0} and m.sum() > 0
    # Classification only: unchanged (image, label) batches.
    x, y = next(iter(_dm(sil_dataset, tmp_path / "cache", masks=None).val_dataloader()))
    assert x.shape == (8, 3, SIZE, SIZE)


# -- the segmentation set: a rejected mask frame removes its sequence (the paper's counts) ------


def _one_rejected_frame(trial_id: str, camera_frame: int) -> MaskSource:
    """Silhouettes, with exactly one frame (``camera_frame`` of ``trial_id``) rejected."""

    def read_flagged(trial: TrialRecording, frames: np.ndarray):  # type: ignore[no-untyped-def]
        masks = trial.read_silhouette(frames.tolist())
        rejected = (frames == camera_frame) & (trial.meta.trial_id == trial_id)
        masks[rejected] = False
        return masks, rejected

    return MaskSource("one-rejected", lambda t, f: None, "has no masks", version=100 + camera_frame,
                      read_flagged=read_flagged)  # fmt: skip


@pytest.mark.parametrize("rule", ["sequence", "window"])
def test_a_rejected_frame_removes_its_whole_sequence_or_its_windows(
    sil_dataset: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch, rule: str
) -> None:
    plain = _dm(sil_dataset, tmp_path / "cache", masks=None)._dataset("test")
    entry = plain.entries[0]  # P03_T01's first selected sequence, frame 20 of 40
    bad = int(entry.camera_frames[0, 20])
    monkeypatch.setitem(MASK_SOURCES, "one-rejected", _one_rejected_frame(entry.trial_id, bad))
    dm = _dm(sil_dataset, tmp_path / "cache", masks="one-rejected", mask_rejection=rule)
    test = dm._dataset("test")
    lost = 37 if rule == "sequence" else 4  # windows starting at frames 17..20 contain frame 20
    assert len(test) == len(plain) - lost
    assert test.rejected_windows == lost and test.rejected_sequences == 1
    kept = {(int(e), int(s)) for e, s, _ in test.windows}
    assert ((0, 0) in kept) == (rule == "window")
    assert {(0, 1)} <= kept  # the trial's other sequence is whole
    cams = {int(c) for e, s, w in test.windows for c in test.entries[e].camera_frames[s, w : w + 4]}
    assert bad not in cams
    for part in ("train", "val"):  # the other splits lose nothing
        assert dm.rejected_windows()[part] == 0
    seg = dm.summary()["segmentation"]["test"]
    assert seg["total"] == len(test) and seg["rejected_windows"] == lost
    assert seg["rejected_sequences"] == 1
    assert dm.summary()["mask_rejection"] == rule
    trials = dm.trial_datasets("test", with_masks=True)  # whole trials: by window either way
    assert sum(t.rejected_windows for t in trials) == 4


def test_mask_rejection_rule_is_validated(sil_dataset: Path, tmp_path: Path) -> None:
    from walkintent.config import load_config

    with pytest.raises(ConfigError, match="mask rejection rule 'frame'"):
        _dm(sil_dataset, tmp_path / "cache", mask_rejection="frame")
    with pytest.raises(ConfigError, match="data.mask_rejection"):
        load_config("approach3", overrides=["data.mask_rejection=frame"])
    assert load_config("approach3")["data"]["mask_rejection"] == "sequence"
