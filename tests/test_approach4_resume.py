"""Approach 4 resumes like the others: a fit killed right after epoch 0's ``last.ckpt`` and
resumed with ``resume=True`` ends with the same weights, clip sampler draws and scheduler state as
the uninterrupted fit.

The kill is real (SIGKILL in a subprocess right after the checkpoint write), as in
``test_resume_faults.py``; the clip sampler reseeds per epoch, so the resumed epoch 1 must draw
the very clips that the uninterrupted run drew.
"""

from __future__ import annotations

import json
import signal
from pathlib import Path
from typing import Any

import pytest
import torch
from test_resume_faults import run_child

OVERRIDES = {"trainer.max_epochs": 2, "export.formats": ["torchscript"]}

CHILD = r"""
import json, os, signal, sys
sys.path.insert(0, sys.argv[1])
args = json.loads(sys.argv[2])
from test_approach4 import tiny4
from walkintent.callbacks.checkpoint_io import AtomicCheckpointIO
from walkintent.run.fit import fit

if args["kill_after_epoch"] is not None:
    save = AtomicCheckpointIO.save_checkpoint

    def save_then_die(self, checkpoint, path, storage_options=None):
        save(self, checkpoint, path, storage_options)
        last = os.path.basename(path) == "last.ckpt"
        if last and checkpoint["epoch"] == args["kill_after_epoch"]:
            os.kill(os.getpid(), signal.SIGKILL)

    AtomicCheckpointIO.save_checkpoint = save_then_die
fit(tiny4(**args["overrides"]), data_dir=args["data"], out=args["out"], resume=args["resume"],
    progress=False)
"""


def _fit(
    data: Path, out: Path, *, resume: bool = False, kill_after_epoch: int | None = None
) -> int:
    args = {
        "overrides": OVERRIDES,
        "data": str(data),
        "out": str(out),
        "resume": resume,
        "kill_after_epoch": kill_after_epoch,
    }
    return run_child(CHILD, args, may_die=kill_after_epoch is not None)


def _last(run: Path) -> dict[str, Any]:
    return torch.load(run / "checkpoints" / "last.ckpt", map_location="cpu", weights_only=True)


@pytest.mark.slow
def test_a_killed_approach4_fit_resumes_to_the_uninterrupted_weights(
    tiny_synthetic: Path, tmp_path: Path
) -> None:
    reference = tmp_path / "uninterrupted"
    _fit(tiny_synthetic, reference)
    run = tmp_path / "killed"
    assert _fit(tiny_synthetic, run, kill_after_epoch=0) == -signal.SIGKILL
    assert _last(run)["epoch"] == 0
    assert not (run / "metrics.json").exists()  # the kill left an unfinished run
    _fit(tiny_synthetic, run, resume=True)

    want, got = _last(reference), _last(run)
    assert got["epoch"] == want["epoch"] == 1
    differ = [k for k, v in want["state_dict"].items() if not torch.equal(v, got["state_dict"][k])]
    assert not differ, f"{len(differ)} of {len(want['state_dict'])} tensors differ"
    assert got["lr_schedulers"] == want["lr_schedulers"]
    metrics = json.loads((run / "metrics.json").read_text())
    assert metrics["approach"] == 4
    reference_metrics = json.loads((reference / "metrics.json").read_text())
    assert metrics["test"]["acc"] == reference_metrics["test"]["acc"]
