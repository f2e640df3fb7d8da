"""Tiny hand-made datasets for the data-pipeline tests (32×32 PNG frames, short circuits).

Every RGB pixel encodes its camera frame index (R = index % 256, G = index // 256) and the
trial (B), so a test can tell exactly which frames the pipeline selected.
"""

from __future__ import annotations

from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import Any

# Lightning binds its console log handler to sys.stderr as it is when first imported. Import it
# here, before any test, so that the handler is never bound to the stream of one CliRunner.invoke
# (closed when the command returns: the logs of a later command would fail to write there).
import lightning.pytorch  # noqa: F401
import numpy as np
import pytest
import torch
from torch import nn

from walkintent.data.format import TrialRecording, open_dataset
from walkintent.data.schema import (
    STOP,
    WALK,
    CameraInfo,
    Circuit,
    DatasetInfo,
    FootContact,
    Participant,
    TrialData,
    TrialMeta,
)
from walkintent.data.writer import write_dataset_info, write_trial

SIZE = 32
#: The hand-made datasets' camera: 30 fps, SIZE x SIZE pixels, the principal point centred.
CAMERA = CameraInfo(fps=30.0, width=SIZE, height=SIZE, fx=30.0, fy=30.0, cx=16.0, cy=16.0)


@pytest.fixture(scope="session")
def tiny_synthetic(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A tiny synthetic dataset: 3 participants x 12 trials of 32x32 frames (val 2, test 3)."""
    from walkintent.synthetic.generator import generate_dataset

    root = tmp_path_factory.mktemp("tiny-synthetic") / "data"
    generate_dataset(root, participants=3, trials_per_circuit=1, size=32, seed=5, progress=False)
    return root


@pytest.fixture(autouse=True, scope="session")
def _private_cache_home(tmp_path_factory: pytest.TempPathFactory) -> Iterator[None]:
    """Keep every cache a test creates out of the user's real ``~/.cache/walkintent``."""
    mp = pytest.MonkeyPatch()
    mp.setenv("WALKINTENT_HOME", str(tmp_path_factory.mktemp("walkintent-home")))
    mp.delenv("WALKINTENT_CACHE", raising=False)
    yield
    mp.undo()


SEG = 90  # camera frames per circuit phase (45 at 15 Hz, enough for 40-frame sequences)
JOY_SHIFT = (0, -3, 4, -2, 3)  # JOY transition offsets vs VEL (observer leads/lags)


def circuit_labels(
    turn: int, seg: Sequence[int] = (SEG,) * 5, joy_shift: Sequence[int] = JOY_SHIFT
) -> tuple[np.ndarray, np.ndarray]:
    """VEL and JOY camera-rate timelines of stop, walk, turn, walk, stop."""
    classes = [STOP, WALK, turn, WALK, STOP]
    vel = np.concatenate([np.full(n, c, dtype=np.int64) for c, n in zip(classes, seg, strict=True)])
    joy = vel.copy()
    bounds = np.cumsum(seg)[:-1]
    for k, b in enumerate(bounds):
        new = b + joy_shift[k + 1]
        lo, hi = min(b, new), max(b, new)
        joy[lo:hi] = classes[k + 1] if new < b else classes[k]
    return joy, vel


def encoded_frames(n: int, tag: int) -> np.ndarray:
    idx = np.arange(n)
    rgb = np.empty((n, SIZE, SIZE, 3), dtype=np.uint8)
    rgb[..., 0] = (idx % 256)[:, None, None]
    rgb[..., 1] = (idx // 256)[:, None, None]
    rgb[..., 2] = tag
    return rgb


def make_trial(
    trial_id: str, participant: int, turn: str, tag: int, seg: Sequence[int] = (SEG,) * 5
) -> TrialData:
    circuit = Circuit(turn, "wide")
    joy, vel = circuit_labels(circuit.turn_class, seg)
    n = len(vel)
    contacts = [
        FootContact(round(t, 3), "left" if k % 2 else "right", "heel_strike")
        for k, t in enumerate(np.arange(0.2, n / 30.0 - 0.5, 0.5))
    ]
    return TrialData(
        meta=TrialMeta(trial_id, participant, circuit, 0.7, "indoor", n, 6),
        rgb=encoded_frames(n, tag),
        depth=np.full((n, SIZE, SIZE), 1000, dtype=np.uint16),
        joy=joy,
        vel=vel,
        contacts=contacts,
    )


def make_dataset(
    root: Path,
    participants: Sequence[int] = (1, 2, 3, 4),
    trials_per_participant: int = 4,
    short: Sequence[str] = (),
) -> Path:
    """Write a dataset; trial ids in ``short`` get a 30-frame (15 at 15 Hz) turn."""
    people = tuple(Participant(p) for p in participants)
    write_dataset_info(root, DatasetInfo("tiny", CAMERA, (8, 0, 16, SIZE), people))
    tag = 0
    for p in participants:
        for t in range(trials_per_participant):
            trial_id = f"P{p:02d}_T{t + 1:02d}"
            seg = (SEG, SEG, 30, SEG, SEG) if trial_id in short else (SEG,) * 5
            turn = "right" if t % 2 == 0 else "left"
            write_trial(root, make_trial(trial_id, p, turn, tag, seg), rgb_format="png")
            tag += 1
    return root


def write_one_trial(
    root: Path,
    camera: CameraInfo,
    trial: TrialData,
    crop_roi: tuple[int, int, int, int] | None = None,
    **write_options: Any,
) -> TrialRecording:
    """A dataset of one participant's one hand-made ``trial`` under ``root`` (the whole image as
    the crop ROI unless given), opened again: what a test of one trial's pipeline starts from.
    ``write_options`` go to :func:`~walkintent.data.writer.write_trial`."""
    roi = crop_roi or (0, 0, camera.width, camera.height)
    people = (Participant(trial.meta.participant),)
    write_dataset_info(root, DatasetInfo(root.name, camera, roi, people))
    write_trial(root, trial, **write_options)
    (recording,) = open_dataset(root).trials
    return recording


@pytest.fixture(scope="session")
def tiny_dataset(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """4 participants × 4 trials (read-only: copy it before changing anything)."""
    return make_dataset(tmp_path_factory.mktemp("tiny") / "data")


def tiny_fit_options(max_epochs: int) -> list[str]:
    """The options of a tiny CLI fit (``walkintent fit …`` without the data and out folders):
    ``max_epochs`` epochs of 2 batches of 32x32 images, exported to TorchScript only."""
    return [
        "--approach", "2", "--model", "resnet18_ca", "--accelerator", "cpu",
        "--val", "2", "--test", "3", "--seed", "3",
        "--set", "data.image_size=32", "--set", "data.batch_size=16",
        "--set", "data.num_workers=0", "--set", f"trainer.max_epochs={max_epochs}",
        "--set", "trainer.limit_train_batches=2", "--set", "trainer.limit_val_batches=1",
        "--set", "callbacks.precise_bn_batches=1", "--set", "export.formats=[torchscript]",
        "--quiet",
    ]  # fmt: skip


class TinyCNN(nn.Module):
    """A small random CNN (seed 0), enough to make every window's output different: the network
    of the tests that check the plumbing around one (export, streaming, replay), not its skill.

    One convolution (``width`` channels; ``relu`` after it when asked), the spatial mean times
    ``scale`` (so the logits are far apart), then a linear layer to the 4 classes."""

    def __init__(
        self,
        width: int = 8,
        *,
        stride: int = 1,
        padding: int = 0,
        relu: bool = False,
        scale: float = 20.0,
    ) -> None:
        super().__init__()
        torch.manual_seed(0)
        conv = nn.Conv2d(3, width, 3, stride=stride, padding=padding)
        self.features = nn.Sequential(conv, nn.ReLU()) if relu else conv
        self.head = nn.Linear(width, 4)
        self.scale = scale

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.head(self.features(x).mean(dim=(2, 3)) * self.scale)


def quiet_trainer(**kwargs: Any) -> lightning.pytorch.Trainer:
    """A CPU Lightning Trainer that writes no log, progress bar or model summary: the tests'
    small fits; ``kwargs`` are the rest of :class:`~lightning.pytorch.Trainer`'s."""
    return lightning.pytorch.Trainer(
        accelerator="cpu",
        logger=False,
        enable_progress_bar=False,
        enable_model_summary=False,
        **kwargs,
    )


def make_fake_run(run_dir: Path, contract: dict, model: str = "resnet18") -> Path:
    """A finished run folder without training: config.yaml, metrics.json and a best checkpoint
    of a randomly initialised ``model``, as :meth:`walkintent.run.folder.RunFolder.classifier`
    reads it."""
    import json

    import torch

    from walkintent.models import get_model
    from walkintent.tasks import IntentClassifier

    module = IntentClassifier(
        get_model(model, num_classes=4),
        contract=dict(contract),
        model_spec={"name": model, "weights": "none"},
    )
    best = run_dir / "checkpoints" / "best.ckpt"
    best.parent.mkdir(parents=True)
    torch.save({"hyper_parameters": dict(module.hparams), "state_dict": module.state_dict()}, best)
    (run_dir / "metrics.json").write_text(json.dumps({"best_checkpoint": str(best)}))
    (run_dir / "config.yaml").write_text("name: fake\n")
    return run_dir
