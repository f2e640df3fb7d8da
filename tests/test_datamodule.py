"""The DataModule end to end on a tiny dataset: shapes, labels, splits, summary, determinism."""

from __future__ import annotations

from pathlib import Path

import lightning as L
import numpy as np
import pytest
import torch
from conftest import make_dataset

from walkintent.data.datamodule import EpochShuffleSampler, WalkIntentDataModule
from walkintent.data.format import open_dataset
from walkintent.data.schema import CLASSES
from walkintent.data.splits import Split
from walkintent.data.summary import summarize
from walkintent.errors import ConfigError

SPLIT = Split(train=(1, 2), val=(3,), test=(4,))


def _dm(data: Path, cache: Path, **kw) -> WalkIntentDataModule:
    args = dict(data_dir=data, split=SPLIT, image_size=32, batch_size=16, num_workers=0,
                cache_dir=cache)  # fmt: skip
    args.update(kw)
    return WalkIntentDataModule(**args)


def _batches(loader, n: int) -> list[tuple[torch.Tensor, torch.Tensor]]:
    out = []
    for i, batch in enumerate(loader):
        if i == n:
            break
        out.append(batch)
    return out


def test_batches_shapes_labels_and_balance(tiny_dataset: Path, tmp_path: Path) -> None:
    dm = _dm(tiny_dataset, tmp_path / "cache")
    dm.prepare_data()
    dm.setup("fit")
    train = dm.datasets["train"]
    # 2 participants × 4 trials × (turn + one stop/walk) × 37 windows, 74 per class per person.
    assert len(train) == 2 * 4 * 2 * 37
    assert train.class_counts() == dict.fromkeys(CLASSES, 148)
    x, y = next(iter(dm.train_dataloader()))
    assert x.shape == (16, 3, 32, 32) and x.dtype == torch.float32
    assert y.shape == (16,) and y.dtype == torch.int64
    assert 0.0 <= x.min() and x.max() <= 1.0
    xv, yv = next(iter(dm.val_dataloader()))
    assert xv.shape == (16, 3, 32, 32)
    np.testing.assert_array_equal(yv.numpy(), dm.datasets["val"].labels[:16])


def test_windows_are_consecutive_15hz_frames_with_agreeing_labels(
    tiny_dataset: Path, tmp_path: Path
) -> None:
    dm = _dm(tiny_dataset, tmp_path / "cache")
    dm.setup("test")
    ds = dm.datasets["test"]
    trials = {t.meta.trial_id: t for t in open_dataset(tiny_dataset).trials}
    for i in range(0, len(ds), 17):
        e, _, _ = ds.windows[i]
        frames = ds.frames(i)
        cam = frames[:, 0, 0, 0].astype(int) + 256 * frames[:, 0, 0, 1].astype(int)
        assert np.all(np.diff(cam) == 2)
        trial = trials[ds.entries[e].trial_id]
        assert set(trial.joy[cam]) == set(trial.vel[cam]) == {ds.labels[i]}


def test_summary_matches_datasets_and_splits_are_disjoint(
    tiny_dataset: Path, tmp_path: Path
) -> None:
    dm = _dm(tiny_dataset, tmp_path / "cache")
    dm.setup()
    summary = dm.summary()
    seen: dict[int, str] = {}
    for part in ("train", "val", "test"):
        ds = dm.datasets[part]
        counts = ds.class_counts()
        assert summary["classification"][part] == {**counts, "total": len(ds)}
        people = set(ds.participants.tolist())
        assert people == set(SPLIT.ids(part))
        for p in people:
            assert seen.setdefault(p, part) == part
    assert summary["trials"] == {"train": 8, "val": 4, "test": 4}
    assert summary["skipped_sequences"] == 0


def test_skipped_sequences_are_reported(tmp_path: Path) -> None:
    root = make_dataset(tmp_path / "d", (1, 2, 3), 2, short=("P01_T01",))
    split = Split((1,), (2,), (3,))
    # the short trial was train's only right turn: a class missing from a split is an error
    # naming the class, the trial and the cause, unless allowed
    with pytest.raises(ConfigError, match=r"train split.*no turn_right sequence.*P01_T01 turn "
                       r"segment too short.*allow_missing_classes"):  # fmt: skip
        _dm(root, tmp_path / "cache", split=split).setup("fit")
    dm = _dm(root, tmp_path / "cache", split=split, allow_missing_classes=True)
    dm.setup("fit")
    summary = summarize(open_dataset(root), split)
    assert summary["skipped_sequences"] == 1 == summary["skipped_by_cause"]["short"]
    assert summary["classification"]["train"]["total"] == len(dm.datasets["train"]) == 3 * 37
    assert "no turn_right sequence" in summary["missing_classes"]["train"]


def _first_batches(data: Path, cache: Path, workers: int, seed: int = 0, epochs: int = 1):
    dm = _dm(data, cache, num_workers=workers, seed=seed)
    dm.setup("fit")
    loader = dm.train_dataloader()
    return [_batches(loader, 2) for _ in range(epochs)]


def test_same_seed_same_batches_whatever_the_workers(tiny_dataset: Path, tmp_path: Path) -> None:
    (a0, a1) = _first_batches(tiny_dataset, tmp_path / "c", workers=0, epochs=2)
    (b0, b1) = _first_batches(tiny_dataset, tmp_path / "c", workers=2, epochs=2)
    for a, b in zip(a0 + a1, b0 + b1, strict=True):
        torch.testing.assert_close(a[0], b[0], rtol=0, atol=0)
        torch.testing.assert_close(a[1], b[1])
    assert not torch.equal(a0[0][0], a1[0][0])  # a new epoch: new order / augmentation
    (c0,) = _first_batches(tiny_dataset, tmp_path / "c", workers=0, seed=1)
    assert not torch.equal(a0[0][0], c0[0][0])


def test_sampler_epochs() -> None:
    sampler = EpochShuffleSampler(10, seed=3)
    first, second = list(sampler), list(sampler)
    assert {e for e, _ in first} == {0} and {e for e, _ in second} == {1}
    assert sorted(i for _, i in first) == list(range(10))
    sampler.set_epoch(0)
    assert list(sampler) == first


def test_crop_and_padding(tiny_dataset: Path, tmp_path: Path) -> None:
    dm = _dm(tiny_dataset, tmp_path / "cache", crop=True, input_form="dif")
    dm.setup("validate")
    x, _ = dm.datasets["val"][0]
    # ROI 16 wide × 32 high → 16×32, padded with 0.5 ("no change") to 32×32.
    assert torch.all(x[:, :, :8] == 0.5) and torch.all(x[:, :, 24:] == 0.5)
    dm = _dm(tiny_dataset, tmp_path / "cache", crop=True, input_form="add")
    dm.setup("validate")
    x, _ = dm.datasets["val"][0]
    assert torch.all(x[:, :, :8] == 0.0) and torch.all(x[0, :, 8:24] > 0)


def test_test_trials(tiny_dataset: Path, tmp_path: Path) -> None:
    dm = _dm(tiny_dataset, tmp_path / "cache")
    trials = dm.test_trials()
    assert [t.trial_id for t in trials] == [f"P04_T{i:02d}" for i in range(1, 5)]
    t = trials[0]
    assert len(t) == 225 - 3
    assert np.all(np.diff(t.times_s) > 0) and t.times_s[0] == pytest.approx(6 / 30)
    assert t.camera_frames[0] == 6 and np.all(np.diff(t.camera_frames) == 2)
    assert not np.array_equal(t.labels, t.joy_raw)  # snapped to contacts
    assert set(np.unique(t.vel)) == {0, 1, 2}
    x, y = t[5]
    assert x.shape == (3, 32, 32) and int(y) == t.labels[5]


def test_bad_split_is_a_config_error(tiny_dataset: Path, tmp_path: Path) -> None:
    dm = _dm(tiny_dataset, tmp_path / "cache", split={"train": [1], "val": [2], "test": [9]})
    with pytest.raises(ConfigError, match="not in the dataset"):
        dm.setup()
    with pytest.raises(ConfigError, match="unknown input form"):
        _dm(tiny_dataset, tmp_path / "cache", input_form="rgb")


class _Tiny(L.LightningModule):
    def __init__(self) -> None:
        super().__init__()
        self.net = torch.nn.Sequential(torch.nn.AdaptiveAvgPool2d(1), torch.nn.Flatten(),
                                       torch.nn.Linear(3, 4))  # fmt: skip
        self.seen: list[torch.Tensor] = []

    def training_step(self, batch, _):
        x, y = batch
        self.seen.append(y)
        return torch.nn.functional.cross_entropy(self.net(x), y)

    def configure_optimizers(self):
        return torch.optim.SGD(self.parameters(), lr=0.1)


def test_fits_with_lightning(tiny_dataset: Path, tmp_path: Path) -> None:
    dm = _dm(tiny_dataset, tmp_path / "cache")
    assert dm.hparams["split"]["test"] == [4] and dm.hparams["image_size"] == 32
    model = _Tiny()
    trainer = L.Trainer(max_epochs=2, limit_train_batches=3, limit_val_batches=0, logger=False,
                        enable_checkpointing=False, enable_progress_bar=False,
                        enable_model_summary=False, default_root_dir=tmp_path)  # fmt: skip
    trainer.fit(model, datamodule=dm)
    assert len(model.seen) == 6
    assert not torch.equal(model.seen[0], model.seen[3])  # epochs get different orders
