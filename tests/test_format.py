"""The recording format: round trips through the writer and every documented error path."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest
from conftest import CAMERA, SIZE

from walkintent.data.format import open_dataset
from walkintent.data.schema import (
    Circuit,
    DatasetInfo,
    FootContact,
    Participant,
    TrialData,
    TrialMeta,
)
from walkintent.data.writer import write_dataset_info, write_trial
from walkintent.errors import RecordingFormatError, WalkIntentError

N_FRAMES = 24


def _trial(trial_id: str = "P01_T01", participant: int = 1, seed: int = 0) -> TrialData:
    rng = np.random.default_rng(seed)
    # Smooth frames (a moving gradient) survive MP4 compression nearly unchanged.
    ramp = np.linspace(0, 200, SIZE, dtype=np.float32)
    rgb = np.stack(
        [
            np.broadcast_to((ramp[None, :, None] + 2 * t) % 255, (SIZE, SIZE, 3))
            for t in range(N_FRAMES)
        ]
    ).astype(np.uint8)
    depth = rng.integers(300, 4000, (N_FRAMES, SIZE, SIZE)).astype(np.uint16)
    joy = np.array([0] * 6 + [1] * 12 + [2] * 6)
    return TrialData(
        meta=TrialMeta(trial_id, participant, Circuit("right", "wide"), 0.7, "indoor", N_FRAMES, 2),
        rgb=rgb,
        depth=depth,
        joy=joy,
        vel=np.roll(joy, 2),
        contacts=[FootContact(0.1, "left", "toe_off"), FootContact(0.3, "left", "heel_strike")],
        silhouette=depth > 2000,
    )


def _info(participants: int = 1) -> DatasetInfo:
    people = tuple(Participant(i, "F", 25.0, 60.0, 165.0) for i in range(1, participants + 1))
    return DatasetInfo(name="test", camera=CAMERA, crop_roi=(8, 0, 16, SIZE), participants=people)


def _one_trial_dataset(root: Path, rgb_format: str, depth_format: str) -> Path:
    write_dataset_info(root, _info())
    write_trial(root, _trial(), rgb_format=rgb_format, depth_format=depth_format)
    return root


@pytest.fixture
def dataset(tmp_path: Path) -> Path:
    return _one_trial_dataset(tmp_path / "data", "mp4", "npz")


@pytest.fixture
def png_dataset(tmp_path: Path) -> Path:
    return _one_trial_dataset(tmp_path / "png", "png", "png")


def _edit_json(path: Path, **changes: object) -> None:
    data = json.loads(path.read_text())
    data.update(changes)
    path.write_text(json.dumps(data))


def _expect_error(root: Path, *fragments: str) -> RecordingFormatError:
    with pytest.raises(RecordingFormatError) as info:
        recordings = open_dataset(root)
        for trial in recordings.trials:
            trial.read_rgb()
            trial.read_depth()
    message = str(info.value)
    assert "\n" not in message
    for fragment in fragments:
        assert fragment in message, message
    return info.value


# ----------------------------------------------------------------------------- round trips


def test_round_trip_mp4_npz(dataset: Path) -> None:
    original = _trial()
    trial = open_dataset(dataset).trials[0]
    assert trial.meta == original.meta
    np.testing.assert_array_equal(trial.joy, original.joy)
    np.testing.assert_array_equal(trial.vel, original.vel)
    assert trial.contacts == original.contacts
    np.testing.assert_array_equal(trial.read_depth(), original.depth)
    np.testing.assert_array_equal(trial.read_silhouette(), original.silhouette)
    rgb = trial.read_rgb()
    assert rgb.dtype == np.uint8 and rgb.shape == original.rgb.shape
    assert np.abs(rgb.astype(int) - original.rgb).mean() < 6  # lossy codec, smooth content


def test_round_trip_png_is_exact(png_dataset: Path) -> None:
    original = _trial()
    trial = open_dataset(png_dataset).trials[0]
    np.testing.assert_array_equal(trial.read_rgb(), original.rgb)
    np.testing.assert_array_equal(trial.read_depth(), original.depth)


def test_frame_subsets_match_full_read(dataset: Path, png_dataset: Path) -> None:
    for root in (dataset, png_dataset):
        trial = open_dataset(root).trials[0]
        full = trial.read_rgb()
        np.testing.assert_array_equal(trial.read_rgb([5, 0, 5, 23]), full[[5, 0, 5, 23]])
        np.testing.assert_array_equal(trial.read_depth([3, 1]), trial.read_depth()[[3, 1]])


def test_contact_frames_use_sync_frame(dataset: Path) -> None:
    trial = open_dataset(dataset).trials[0]
    np.testing.assert_array_equal(trial.contact_frames(), [2 + 3, 2 + 9])


def test_partial_trials_are_invisible(dataset: Path) -> None:
    (dataset / "trials" / ".P01_T02.partial-x").mkdir()
    assert [t.trial_id for t in open_dataset(dataset).trials] == ["P01_T01"]


def test_failed_write_leaves_no_trial(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    root = tmp_path / "d"
    write_dataset_info(root, _info())

    def explode(*args: object, **kwargs: object) -> None:
        raise KeyboardInterrupt

    monkeypatch.setattr("walkintent.data.frames.write_npz_array", explode)
    with pytest.raises(KeyboardInterrupt):
        write_trial(root, _trial())
    assert list((root / "trials").iterdir()) == []


def test_writer_refuses_existing_trial(dataset: Path) -> None:
    with pytest.raises(WalkIntentError, match="already exists"):
        write_trial(dataset, _trial())


def test_fingerprint_changes_with_content(dataset: Path) -> None:
    trial = open_dataset(dataset).trials[0]
    before = trial.fingerprint()
    assert before == open_dataset(dataset).trials[0].fingerprint()
    labels = dataset / "trials" / "P01_T01" / "labels.csv"
    edited = labels.read_text().replace("\n1,stop,", "\n1,walk,", 1)
    assert edited != labels.read_text()
    labels.write_text(edited)
    assert open_dataset(dataset).trials[0].fingerprint() != before


def test_dataset_fingerprint_covers_dataset_files_and_trials(dataset: Path) -> None:
    before = open_dataset(dataset).fingerprint()
    assert before == open_dataset(dataset).fingerprint()
    participants = dataset / "participants.csv"
    participants.write_text(participants.read_text().replace(",25,", ",26,"))
    after_participants = open_dataset(dataset).fingerprint()
    assert after_participants != before
    _edit_json(dataset / "dataset.json", name="renamed")
    after_name = open_dataset(dataset).fingerprint()
    assert after_name != after_participants
    labels = dataset / "trials" / "P01_T01" / "labels.csv"
    labels.write_text(labels.read_text().replace("\n1,stop,", "\n1,walk,", 1))
    assert open_dataset(dataset).fingerprint() != after_name


def test_trial_fingerprint_covers_the_camera(dataset: Path) -> None:
    before = open_dataset(dataset).trials[0].fingerprint()
    _edit_json(dataset / "dataset.json", name="renamed")  # the name does not change frames
    assert open_dataset(dataset).trials[0].fingerprint() == before
    data = json.loads((dataset / "dataset.json").read_text())
    data["camera"]["depth_scale_mm"] = 0.5
    _edit_json(dataset / "dataset.json", camera=data["camera"])
    assert open_dataset(dataset).trials[0].fingerprint() != before


# ----------------------------------------------------------------------------- error paths


def test_missing_dataset_json(dataset: Path) -> None:
    (dataset / "dataset.json").unlink()
    _expect_error(dataset, "dataset.json", "missing")


def test_missing_folder(tmp_path: Path) -> None:
    _expect_error(tmp_path / "nope", "does not exist")


def test_unknown_format_version(dataset: Path) -> None:
    _edit_json(dataset / "dataset.json", format_version=7)
    _expect_error(dataset, "format_version 7")


def test_wrong_label_list(dataset: Path) -> None:
    _edit_json(dataset / "dataset.json", labels=["stop", "walk", "left", "right"])
    _expect_error(dataset, "labels")


def test_roi_outside_frame(dataset: Path) -> None:
    _edit_json(dataset / "dataset.json", crop_roi=[20, 0, 20, 32])
    _expect_error(dataset, "crop_roi")


def test_unknown_label_name(dataset: Path) -> None:
    labels = dataset / "trials" / "P01_T01" / "labels.csv"
    lines = labels.read_text().splitlines()
    lines[4] = "3,stop,jump"
    labels.write_text("\n".join(lines) + "\n")
    error = _expect_error(dataset, "labels.csv", "line 5", "'jump'")
    assert error.path.name == "labels.csv"


def test_label_count_disagrees(dataset: Path) -> None:
    labels = dataset / "trials" / "P01_T01" / "labels.csv"
    labels.write_text("\n".join(labels.read_text().splitlines()[:-1]) + "\n")
    _expect_error(dataset, "P01_T01", "23 label rows", "n_frames = 24")


def test_video_frame_count_disagrees(dataset: Path, tmp_path: Path) -> None:
    other = tmp_path / "other"
    write_dataset_info(other, _info())
    short = _trial()
    short.meta = TrialMeta("P01_T01", 1, Circuit("right", "wide"), 0.7, "x", 20)
    short.rgb, short.depth = short.rgb[:20], short.depth[:20]
    short.joy, short.vel, short.silhouette = short.joy[:20], short.vel[:20], None
    write_trial(other, short)
    shutil.copy(
        other / "trials" / "P01_T01" / "rgb.mp4", dataset / "trials" / "P01_T01" / "rgb.mp4"
    )
    _expect_error(dataset, "rgb.mp4", "20 frames", "n_frames = 24")


def test_depth_frame_count_disagrees(dataset: Path) -> None:
    from walkintent.data.frames import write_npz_array

    depth = np.zeros((10, SIZE, SIZE), np.uint16)
    write_npz_array(dataset / "trials" / "P01_T01" / "depth.npz", "depth", depth)
    _expect_error(dataset, "depth.npz", "10 frames")


def test_depth_wrong_dtype(dataset: Path) -> None:
    from walkintent.data.frames import write_npz_array

    depth = np.zeros((N_FRAMES, SIZE, SIZE), np.float32)
    write_npz_array(dataset / "trials" / "P01_T01" / "depth.npz", "depth", depth)
    _expect_error(dataset, "depth.npz", "uint16")


def test_corrupt_video(dataset: Path) -> None:
    video = dataset / "trials" / "P01_T01" / "rgb.mp4"
    data = video.read_bytes()
    video.write_bytes(data[: len(data) // 3])
    _expect_error(dataset, "rgb.mp4")


def test_garbage_video(dataset: Path) -> None:
    (dataset / "trials" / "P01_T01" / "rgb.mp4").write_bytes(b"not a video at all" * 100)
    _expect_error(dataset, "rgb.mp4", "video")


def test_missing_rgb(dataset: Path) -> None:
    (dataset / "trials" / "P01_T01" / "rgb.mp4").unlink()
    _expect_error(dataset, "rgb.mp4", "missing")


def test_missing_trial_json(dataset: Path) -> None:
    (dataset / "trials" / "P01_T01" / "trial.json").unlink()
    _expect_error(dataset, "P01_T01", "trial.json", "missing")


def test_unknown_participant(dataset: Path) -> None:
    _edit_json(dataset / "trials" / "P01_T01" / "trial.json", participant=9)
    _expect_error(dataset, "participant 9")


def test_unknown_turn(dataset: Path) -> None:
    _edit_json(
        dataset / "trials" / "P01_T01" / "trial.json", circuit={"turn": "up", "radius": "wide"}
    )
    _expect_error(dataset, "turn 'up'")


def test_bad_contacts(dataset: Path) -> None:
    (dataset / "trials" / "P01_T01" / "contacts.csv").write_text(
        "time_s,foot,event\n0.1,middle,toe_off\n"
    )
    _expect_error(dataset, "contacts.csv", "'middle'")


def test_png_folder_missing_frame(png_dataset: Path) -> None:
    (png_dataset / "trials" / "P01_T01" / "rgb" / "000007.png").unlink()
    _expect_error(png_dataset, "rgb", "23 PNG frames")


def test_png_depth_not_16_bit(png_dataset: Path) -> None:
    import cv2

    frame = png_dataset / "trials" / "P01_T01" / "depth" / "000003.png"
    cv2.imwrite(str(frame), np.zeros((SIZE, SIZE), np.uint8))
    _expect_error(png_dataset, "000003.png", "16-bit")


def test_corrupt_png(png_dataset: Path) -> None:
    (png_dataset / "trials" / "P01_T01" / "rgb" / "000002.png").write_bytes(b"\x89PNG broken")
    _expect_error(png_dataset, "000002.png", "cannot be read")


def test_duplicate_trial_id(dataset: Path) -> None:
    shutil.copytree(dataset / "trials" / "P01_T01", dataset / "trials" / "copy")
    _expect_error(dataset, "repeats")


# ----------------------------------------------------------------------------- text encodings

TRIAL = Path("trials") / "P01_T01"


def _edit_camera(root: Path, **changes: object) -> None:
    data = json.loads((root / "dataset.json").read_text())
    data["camera"].update(changes)
    (root / "dataset.json").write_text(json.dumps(data))


@pytest.mark.parametrize(
    "name", ["participants.csv", "trials/P01_T01/labels.csv", "trials/P01_T01/contacts.csv"]
)
def test_non_utf8_csv_names_the_file_and_line(dataset: Path, name: str) -> None:
    path = dataset / name
    lines = path.read_bytes().split(b"\n")
    lines[1] = lines[1] + b"\xe9"  # Latin-1 'é' on line 2
    path.write_bytes(b"\n".join(lines))
    error = _expect_error(dataset, name.rsplit("/", 1)[-1], "line 2", "0xe9", "not UTF-8")
    assert error.path == path


@pytest.mark.parametrize("name", ["dataset.json", "trials/P01_T01/trial.json"])
def test_non_utf8_json_names_the_file(dataset: Path, name: str) -> None:
    path = dataset / name
    data = json.loads(path.read_text())
    data["name" if name == "dataset.json" else "light"] = "caf\u00e9"
    path.write_bytes(json.dumps(data, ensure_ascii=False).encode("latin-1"))
    error = _expect_error(dataset, "not UTF-8")
    assert error.path == path


def test_utf8_bom_is_accepted(dataset: Path) -> None:
    """Excel saves CSVs as UTF-8 with a byte-order mark; so do some JSON editors."""
    before = open_dataset(dataset)
    for name in (
        "dataset.json",
        "participants.csv",
        *(f"{TRIAL}/{n}" for n in ("trial.json", "labels.csv", "contacts.csv")),
    ):
        path = dataset / name
        path.write_bytes(b"\xef\xbb\xbf" + path.read_bytes())
    after = open_dataset(dataset)
    assert after.info == before.info and after.trials[0].meta == before.trials[0].meta
    np.testing.assert_array_equal(after.trials[0].joy, before.trials[0].joy)
    assert after.trials[0].contacts == before.trials[0].contacts


def test_nan_in_json_is_refused(dataset: Path) -> None:
    text = (dataset / "dataset.json").read_text().replace('"fx": 30.0', '"fx": NaN')
    (dataset / "dataset.json").write_text(text)
    _expect_error(dataset, "dataset.json", "NaN is not a number")


def test_short_csv_row_names_the_line(dataset: Path) -> None:
    (dataset / TRIAL / "contacts.csv").write_text("time_s,foot,event\n0.1,left,toe_off\n0.3,left\n")
    _expect_error(dataset, "contacts.csv", "line 3", "2 fields", "header has 3")


def test_long_csv_row_names_the_line(dataset: Path) -> None:
    path = dataset / "participants.csv"
    path.write_text(path.read_text().rstrip("\n") + ",extra\n")
    _expect_error(dataset, "participants.csv", "line 2", "6 fields")


# ----------------------------------------------------------------------------- ranges


@pytest.mark.parametrize(
    ("changes", "fragments"),
    [
        ({"fx": -30.0}, ("'camera.fx' must be positive",)),
        ({"fx": 0}, ("'camera.fx' must be positive",)),
        ({"fy": -1}, ("'camera.fy' must be positive",)),
        ({"fx": "30"}, ("'camera.fx' must be a number",)),
        ({"cx": 40.0}, ("'camera.cx' must be at most 32",)),
        ({"cy": -1.0}, ("'camera.cy' must be at least 0",)),
        ({"depth_scale_mm": 0}, ("'camera.depth_scale_mm' must be positive",)),
        ({"depth_scale_mm": -1.0}, ("'camera.depth_scale_mm' must be positive",)),
        ({"depth_scale_mm": "1"}, ("'camera.depth_scale_mm' must be a number",)),
        ({"fps": 25.0}, ("camera rate 25 fps is not a multiple of 15 Hz",)),
        ({"fps": 0}, ("'camera.fps' must be positive",)),
        ({"width": -32}, ("width and height must be positive",)),
        ({"height": 0}, ("width and height must be positive",)),
        ({"height_m": -0.4}, ("'camera.height_m' must be positive",)),
        ({"pitch_deg": 120}, ("'camera.pitch_deg' must be at most 90",)),
    ],
)
def test_camera_ranges_name_dataset_json(
    dataset: Path, changes: dict[str, object], fragments: tuple[str, ...]
) -> None:
    _edit_camera(dataset, **changes)
    error = _expect_error(dataset, *fragments)
    assert error.path == dataset / "dataset.json"


def test_synthetic_flag_must_be_a_boolean(dataset: Path) -> None:
    _edit_json(dataset / "dataset.json", synthetic="no")
    _expect_error(dataset, "dataset.json", "'synthetic' must be true or false")


@pytest.mark.parametrize(
    ("changes", "fragments"),
    [
        ({"sync_frame": -1}, ("sync_frame -1 is outside the trial's frames 0..23",)),
        ({"sync_frame": 24}, ("sync_frame 24 is outside",)),
        ({"sync_frame": "2"}, ("sync_frame must be an integer",)),
        ({"sync_frame": 2.5}, ("sync_frame must be an integer",)),
        ({"n_frames": 0}, ("n_frames must be positive",)),
        ({"n_frames": -5}, ("n_frames must be positive",)),
        ({"speed_mps": 0}, ("'speed_mps' must be positive",)),
        ({"speed_mps": "fast"}, ("'speed_mps' must be a number",)),
        ({"true_onsets": {"walk": 99}}, ("true_onsets.walk 99 is outside",)),
        ({"true_onsets": {"walk": True}}, ("true_onsets.walk must be an integer",)),
        ({"light": 3}, ("'light' must be a string",)),
        ({"trial_id": " "}, ("'trial_id' must not be empty",)),
        ({"contacts": "../contacts.csv"}, ("'contacts' must be a file or folder name",)),
        ({"silhouette": 5}, ("'silhouette' must be a file or folder name",)),
    ],
)
def test_trial_json_ranges_name_trial_json(
    dataset: Path, changes: dict[str, object], fragments: tuple[str, ...]
) -> None:
    _edit_json(dataset / TRIAL / "trial.json", **changes)
    error = _expect_error(dataset, *fragments)
    assert error.path == dataset / TRIAL / "trial.json"


@pytest.mark.parametrize(
    ("row", "fragments"),
    [
        ("0.9,left,toe_off", ("line 2", "time_s 0.9 is camera frame 29", "outside", "0..23")),
        ("-0.1,left,toe_off", ("line 2", "camera frame -1", "sync_frame 2")),
        (
            "nan,left,toe_off",
            (
                "line 2",
                "'time_s' must be finite",
            ),
        ),
        (
            "soon,left,toe_off",
            (
                "line 2",
                "'time_s' is not a number",
            ),
        ),
    ],
)
def test_contact_times_inside_the_trial(
    dataset: Path, row: str, fragments: tuple[str, ...]
) -> None:
    (dataset / TRIAL / "contacts.csv").write_text(f"time_s,foot,event\n{row}\n")
    error = _expect_error(dataset, *fragments)
    assert error.path == dataset / TRIAL / "contacts.csv"


def test_contact_before_the_pulse_inside_the_trial_is_fine(dataset: Path) -> None:
    (dataset / TRIAL / "contacts.csv").write_text("time_s,foot,event\n-0.05,left,toe_off\n")
    assert open_dataset(dataset).trials[0].contact_frames().tolist() == [0]  # 2 + round(-1.5)


@pytest.mark.parametrize("value", ["nan", "-3", "inf"])
def test_participant_numbers_are_finite_and_positive(dataset: Path, value: str) -> None:
    path = dataset / "participants.csv"
    path.write_text(path.read_text().replace(",25,", f",{value},"))
    error = _expect_error(dataset, "line 2", "'age'")
    assert error.path == path


def test_target_rate_mismatch_names_dataset_json(dataset: Path, tmp_path: Path) -> None:
    from walkintent.data.cache import FrameCache, PrepParams
    from walkintent.errors import ConfigError

    trial = open_dataset(dataset).trials[0]
    cache = FrameCache(tmp_path / "cache", PrepParams(target_fps=20.0))
    with pytest.raises(ConfigError, match="dataset.json: camera rate 30 fps is not a multiple"):
        cache.trial_frames(trial)
    with pytest.raises(ConfigError, match="dataset.json: camera rate"):
        cache.sequences(trial, 0)
