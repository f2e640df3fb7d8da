"""Grad-CAM sequences around each transition of a simulated trial, as the paper's figures of
trials A and B.

:func:`walkintent.focus.spans.transition_spans` chooses the decisions to show;
:func:`trial_cam_figure` computes the Grad-CAMs of the run's best classifier on those windows of
the trial and draws them (:func:`walkintent.focus.plots.plot_cam_sequences`).
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from walkintent.data.api import load_recordings
from walkintent.data.cache import FrameCache
from walkintent.errors import WalkIntentError
from walkintent.focus.plots import plot_cam_sequences
from walkintent.focus.spans import TrialDecisions, transition_spans
from walkintent.gradcam import GradCAM
from walkintent.replay.run import trial_stream as replay_trial_stream
from walkintent.run.folder import RunFolder
from walkintent.run.recipe import load_classifier
from walkintent.run.source import open_model

if TYPE_CHECKING:
    from walkintent.data.datasets import TrialWindowDataset

__all__ = ["trial_cam_figure", "trial_stream"]


def trial_stream(
    run_dir: str | Path, trial_id: str, data_dir: str | Path | None = None
) -> TrialWindowDataset:
    """The run's whole-trial window dataset of ``trial_id``, as the simulation builds it
    (:func:`walkintent.replay.run.trial_stream`: the run's export contract, its frame cache)."""
    run_dir = Path(run_dir)
    run = RunFolder(run_dir)
    recordings = load_recordings(run.dataset(data_dir), progress=False)
    trials = recordings.trials_of(recordings.participant_ids())
    trial = next((t for t in trials if t.trial_id == trial_id), None)
    if trial is None:
        raise WalkIntentError(f"{recordings.root}: no trial {trial_id}")
    contract = open_model(run_dir).contract
    return replay_trial_stream(trial, contract, FrameCache(run.config()["data"]["cache_dir"]))


def trial_cam_figure(
    run_dir: str | Path,
    decisions: TrialDecisions,
    out_png: str | Path,
    *,
    title: str = "",
    data_dir: str | Path | None = None,
    max_frames: int = 8,
) -> Path:
    """Grad-CAMs of the run's best classifier on the windows :func:`transition_spans` picks in
    one simulated trial, drawn one transition per row (:func:`plot_cam_sequences`)."""
    import torch

    run_dir = Path(run_dir)
    stream = trial_stream(run_dir, decisions.trial_id, data_dir)
    if len(stream) != decisions.target.size:
        raise WalkIntentError(
            f"{decisions.trial_id}: {decisions.target.size} decisions in the simulation but "
            f"{len(stream)} windows in the data (simulated on other recordings?)"
        )
    spans = transition_spans(decisions, max_frames=max_frames)
    net = load_classifier(RunFolder(run_dir)).net.eval()
    cam = GradCAM(net)
    rows = []
    for span in spans:
        images = torch.stack([stream[i][0] for i in span.indices])
        heat, _logits, _cls = cam(images)
        shown = images.permute(0, 2, 3, 1).numpy()
        if shown.shape[-1] != 3:
            shown = np.repeat(shown[..., :1], 3, axis=-1)
        rows.append((span, shown, heat[:, 0].numpy()))
    return plot_cam_sequences(rows, decisions, Path(out_png), title=title)
