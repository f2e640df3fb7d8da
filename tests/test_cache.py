"""The frame cache: exact frames, reuse without reading recordings, invalidation, rebuild."""

from __future__ import annotations

import json
import pickle
from pathlib import Path

import numpy as np
import pytest
from conftest import make_dataset

from walkintent.data.cache import FrameCache, default_cache_dir
from walkintent.data.format import TrialRecording, open_dataset
from walkintent.data.schema import STOP, TURN_RIGHT


@pytest.fixture
def one_trial(tmp_path: Path) -> Path:
    return make_dataset(tmp_path / "data", participants=(1,), trials_per_participant=1)


@pytest.fixture
def reads(monkeypatch: pytest.MonkeyPatch) -> list[int]:
    """Counts frames read from recordings (TrialRecording.read_rgb calls)."""
    calls: list[int] = []
    original = TrialRecording.read_rgb

    def counting(self, frames=None):
        calls.append(0 if frames is None else len(frames))
        return original(self, frames)

    monkeypatch.setattr(TrialRecording, "read_rgb", counting)
    return calls


def test_sequences_hold_the_selected_15hz_frames(one_trial: Path, tmp_path: Path) -> None:
    trial = open_dataset(one_trial).trials[0]
    entry = FrameCache(tmp_path / "cache").sequences(trial, position=0)
    assert entry.shape == (2, 40, 32, 32, 3)
    assert entry.phases == ("stop_initial", "turn") and entry.labels.tolist() == [STOP, TURN_RIGHT]
    frames = entry.frames()
    assert isinstance(frames, np.memmap) and frames.dtype == np.uint8
    # R + 256 G encodes the camera frame: every 2nd frame, centred in the segments.
    index = frames[..., 0, 0, 0].astype(int) + 256 * frames[..., 0, 0, 1].astype(int)
    np.testing.assert_array_equal(index, entry.camera_frames)
    assert entry.camera_frames[1].tolist() == list(range(186, 266, 2))
    assert "_mm" not in pickle.loads(pickle.dumps(entry)).__dict__  # workers re-open the map


def test_second_build_reads_no_recording(one_trial: Path, tmp_path: Path, reads) -> None:
    trial = open_dataset(one_trial).trials[0]
    first = FrameCache(tmp_path / "cache").sequences(trial, 0)
    assert reads == [80]
    second = FrameCache(tmp_path / "cache").sequences(trial, 0)
    assert reads == [80]
    np.testing.assert_array_equal(first.frames(), second.frames())
    FrameCache(tmp_path / "cache").trial_frames(trial)
    FrameCache(tmp_path / "cache").trial_frames(trial)
    assert reads == [80, 225]
    # Another position selects another phase: a different entry.
    assert FrameCache(tmp_path / "cache").sequences(trial, 1).phases == ("walk_before", "turn")
    assert len(reads) == 3


def test_changed_recording_gets_a_new_entry(one_trial: Path, tmp_path: Path, reads) -> None:
    cache = FrameCache(tmp_path / "cache")
    before = cache.sequences(open_dataset(one_trial).trials[0], 0)
    labels = one_trial / "trials" / "P01_T01" / "labels.csv"
    lines = labels.read_text().splitlines()
    # Relabel the first 8 frames as walk: the initial stop's 40 frames start 2 frames later.
    lines[1:9] = [f"{i},walk,walk" for i in range(8)]
    labels.write_text("\n".join(lines) + "\n")
    after = cache.sequences(open_dataset(one_trial).trials[0], 0)
    assert len(reads) == 2
    assert after.frames_path != before.frames_path
    assert (before.camera_frames[0, 0], after.camera_frames[0, 0]) == (4, 8)


@pytest.mark.parametrize("damage", ["truncate", "garbage", "wrong_shape", "bad_json"])
def test_corrupted_entry_is_rebuilt(one_trial: Path, tmp_path: Path, reads, damage) -> None:
    trial = open_dataset(one_trial).trials[0]
    cache = FrameCache(tmp_path / "cache")
    good = np.array(cache.sequences(trial, 0).frames())
    npy = next((tmp_path / "cache").glob("seq-*.npy"))
    if damage == "truncate":
        npy.write_bytes(npy.read_bytes()[:1000])
    elif damage == "garbage":
        npy.write_bytes(b"not a numpy file")
    elif damage == "wrong_shape":
        np.save(npy, np.zeros((1, 40, 32, 32, 3), np.uint8))
    else:
        npy.with_suffix(".json").write_text("{")
    rebuilt = FrameCache(tmp_path / "cache").sequences(trial, 0)
    assert len(reads) == 2
    np.testing.assert_array_equal(rebuilt.frames(), good)
    assert json.loads(npy.with_suffix(".json").read_text())["shape"] == [2, 40, 32, 32, 3]


def test_trial_without_sequences(tmp_path: Path, reads) -> None:
    root = make_dataset(tmp_path / "d", (1,), 1, short=("P01_T01",))
    trial = open_dataset(root).trials[0]
    entry = FrameCache(tmp_path / "cache").sequences(trial, 1)  # walk_before + (short) turn
    assert entry.phases == ("walk_before",)
    assert [(s.phase, s.length) for s in entry.skipped] == [("turn", 12)]
    entry = FrameCache(tmp_path / "cache").sequences(trial, 1)
    assert len(reads) == 1


def test_default_cache_dir(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    monkeypatch.setenv("WALKINTENT_CACHE", str(tmp_path / "c"))
    assert default_cache_dir() == tmp_path / "c"
    monkeypatch.delenv("WALKINTENT_CACHE")
    monkeypatch.setenv("WALKINTENT_HOME", str(tmp_path / "h"))
    assert default_cache_dir() == tmp_path / "h" / "prepared"
    monkeypatch.delenv("WALKINTENT_HOME")
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "x"))
    assert default_cache_dir() == tmp_path / "x" / "walkintent" / "prepared"


def test_edited_dataset_json_gets_a_new_entry(one_trial: Path, tmp_path: Path, reads) -> None:
    """dataset.json is part of every key: a depth scale edited in place is not silently ignored."""
    cache = FrameCache(tmp_path / "cache")
    trial = open_dataset(one_trial).trials[0]
    keys = (cache.sequences_key(trial, 0), cache.trial_key(trial))
    cache.sequences(trial, 0)
    cache.sequences(open_dataset(one_trial).trials[0], 0)
    assert len(reads) == 1
    info = one_trial / "dataset.json"
    data = json.loads(info.read_text())
    data["camera"]["depth_scale_mm"] = 0.25
    info.write_text(json.dumps(data))
    edited = open_dataset(one_trial).trials[0]
    assert edited.camera.depth_scale_mm == 0.25
    assert cache.sequences_key(edited, 0) != keys[0] and cache.trial_key(edited) != keys[1]
    rebuilt = cache.sequences(edited, 0)
    assert len(reads) == 2  # rebuilt from the recording, not reused
    assert json.loads(rebuilt.frames_path.with_suffix(".json").read_text())["fingerprint"] == (
        edited.fingerprint()
    )
