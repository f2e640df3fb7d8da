"""Synthesise trials and write whole synthetic datasets in the recording format.

Each trial's randomness comes only from ``(seed, participant, trial index)``, so a dataset does
not depend on the number of worker processes or the order they finish in, and the same seed
gives byte-identical files.  ``dataset.json`` is written last: a generation that was interrupted
never looks like a complete dataset, and ``write_trial`` makes every trial folder atomic.
"""

from __future__ import annotations

import time
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from walkintent.data.schema import CameraInfo, DatasetInfo, TrialData, TrialMeta
from walkintent.data.writer import prepare_output, write_dataset_info, write_trial
from walkintent.parallel import spawned_results
from walkintent.synthetic import gait
from walkintent.synthetic.camera import Geometry, crop_roi, make_camera
from walkintent.synthetic.circuits import (
    FPS,
    STAND_S,
    SUNLIGHT,
    LabelDelays,
    TrialSpec,
    label_timeline,
    plan_timeline,
    sample_delays,
    schedule,
)
from walkintent.synthetic.depth import DepthSensor
from walkintent.synthetic.lighting import Glare, make_light
from walkintent.synthetic.motion import Path as PelvisPath
from walkintent.synthetic.motion import WalkerPose, commanded_speed, follow, pelvis_path
from walkintent.synthetic.participants import SimParticipant, sample_participants
from walkintent.synthetic.render import LegRenderer, render_frames
from walkintent.synthetic.scene import Background
from walkintent.synthetic.truth import TRUTH_FILE, TrialTruth, truth_bytes, truth_from_simulation

DATASET_NAME = "walkintent-synthetic"


@dataclass(frozen=True)
class Simulation:
    """Everything of a trial that is simulated before rendering: motion, labels, sync.

    It consumes the trial's generator in the same order :func:`synthesize_trial` always has, so
    :func:`simulate` alone replays a trial's motion exactly (the truth backfill) without
    rendering a frame; ``rng`` is left where the rendering starts.
    """

    n_frames: int
    path: PelvisPath
    steps: list[gait.Step]
    legs: gait.LegPoses
    walker: WalkerPose
    onsets_s: dict[str, float]
    delays: LabelDelays
    joy: np.ndarray
    vel: np.ndarray
    sync_frame: int


def simulate(participant: SimParticipant, spec: TrialSpec, rng: np.random.Generator) -> Simulation:
    """The trial's motion, true onsets, label delays and sync frame (no rendering)."""
    body, style, circuit, speed = participant.body, participant.gait, spec.circuit, spec.speed_mps
    tl = plan_timeline(circuit, speed, rng)

    def speed_of(t: float) -> float:
        return float(commanded_speed(np.asarray(t), tl, circuit, speed))

    bounds, step_s = gait.step_boundaries(tl, speed_of, body, style)
    stop_s = float(bounds[-3])
    n_frames = int(round((stop_s + STAND_S + rng.uniform(0.3, 1.0)) * FPS))
    t = np.arange(n_frames) / FPS
    path = pelvis_path(t, tl, circuit, speed, stop_s, step_s)
    turn_sign = -1.0 if circuit.turn == "right" else 1.0
    steps = gait.plan_steps(bounds, path, body, style, turn_sign)
    legs = gait.leg_poses(path, steps, bounds, body, style, rng)
    walker = follow(path, rng)

    onsets_s = {
        "walk": tl.walk_s,
        "turn": tl.turn_s,
        "walk_after_turn": tl.walk_after_turn_s,
        "stop": stop_s,
    }
    delays = sample_delays(rng)
    joy = label_timeline(onsets_s, delays.joy_s, circuit, n_frames)
    vel = label_timeline(onsets_s, delays.vel_s, circuit, n_frames)
    sync_frame = int(rng.integers(5, 21))
    return Simulation(n_frames, path, steps, legs, walker, onsets_s, delays, joy, vel, sync_frame)


def simulated_meta(spec: TrialSpec, sim: Simulation) -> TrialMeta:
    """The trial.json facts of a simulated trial."""
    return TrialMeta(
        trial_id=spec.trial_id,
        participant=spec.participant,
        circuit=spec.circuit,
        speed_mps=spec.speed_mps,
        light=spec.light,
        n_frames=sim.n_frames,
        sync_frame=sim.sync_frame,
        true_onsets={k: int(round(v * FPS)) for k, v in sim.onsets_s.items()},
    )


def synthesize_trial(
    participant: SimParticipant,
    spec: TrialSpec,
    camera: CameraInfo,
    rng_seed: int | Sequence[int],
) -> TrialData:
    """Simulate and render one trial (pure: no I/O).

    ``extra`` holds the simulation's ground truth for tests and debugging: ``onsets_s``,
    ``delays``, ``legs`` (world-frame poses), ``walker``, ``steps``, ``path`` (the pelvis) and
    ``truth`` (the :class:`~walkintent.synthetic.truth.TrialTruth` written beside the frames).
    """
    rng = np.random.default_rng(rng_seed)
    sim = simulate(participant, spec, rng)
    n_frames, walker, legs = sim.n_frames, sim.walker, sim.legs

    geometry = Geometry(camera)
    light = make_light(spec.light, camera, rng)
    background = Background(geometry, walker, rng, wall_m=float(rng.uniform(2.5, 3.5)))
    sensor = DepthSensor(camera, background.depth_mm, rng)
    renderer = LegRenderer(geometry, walker, legs, participant.body, participant.appearance, light)
    glare = Glare(camera, n_frames, rng) if spec.light == SUNLIGHT else None
    frames = render_frames(background, renderer, light, sensor, n_frames, rng, glare)

    return TrialData(
        meta=simulated_meta(spec, sim),
        rgb=frames.rgb,
        depth=frames.depth,
        joy=sim.joy,
        vel=sim.vel,
        contacts=gait.contacts(sim.steps, sim.sync_frame / FPS),
        silhouette=frames.silhouette,
        extra={
            "onsets_s": sim.onsets_s,
            "delays": sim.delays,
            "legs": legs,
            "walker": walker,
            "steps": sim.steps,
            "path": sim.path,
            "truth": truth_from_simulation(sim, camera),
        },
    )


def trial_seed(seed: int, participant: int, index: int) -> list[int]:
    return [seed, participant, index]


def _job(
    root: Path,
    participant: SimParticipant,
    spec: TrialSpec,
    camera: CameraInfo,
    seed: int,
    rgb_format: str,
) -> tuple[int, int]:
    """Render and write one trial; returns (frames, bytes on disk)."""
    trial = synthesize_trial(
        participant, spec, camera, trial_seed(seed, spec.participant, spec.index)
    )
    truth = trial.extra["truth"]
    assert isinstance(truth, TrialTruth)
    folder = write_trial(
        root,
        trial,
        rgb_format=rgb_format,
        fps=camera.fps,
        extra_files={TRUTH_FILE: truth_bytes(truth)},
    )
    size = sum(f.stat().st_size for f in folder.rglob("*") if f.is_file())
    return trial.meta.n_frames, size


def _single_threaded() -> None:
    """One OpenCV thread per worker process: the processes already fill the cores.

    Safe only because the workers are spawned: in a *forked* child of a process that has used
    OpenCV's (or torch's) thread pool, this call can hang forever.
    """
    cv2.setNumThreads(1)


def _results(
    jobs: list[tuple[SimParticipant, TrialSpec]],
    root: Path,
    camera: CameraInfo,
    seed: int,
    rgb_format: str,
    workers: int,
) -> Iterator[tuple[int, int]]:
    args = [(root, person, spec, camera, seed, rgb_format) for person, spec in jobs]
    return spawned_results(_job, args, workers, initializer=_single_threaded)


def generate_dataset(
    out_dir: Path,
    *,
    participants: int = 15,
    trials_per_circuit: int = 2,
    size: int = 160,
    seed: int = 0,
    workers: int = 1,
    force: bool = False,
    rgb_format: str = "mp4",
    progress: bool = True,
) -> dict[str, object]:
    """Write a synthetic dataset into ``out_dir``; returns counts, seconds and bytes."""
    out_dir = Path(out_dir)
    prepare_output(out_dir, force)
    start = time.perf_counter()
    camera = make_camera(size)
    people = sample_participants(participants, seed)
    jobs = [(p, spec) for p in people for spec in schedule(p.info.id, trials_per_circuit, seed)]
    frames = size_bytes = 0
    results = _results(jobs, out_dir, camera, seed, rgb_format, workers)
    if progress:
        from rich.progress import Progress

        with Progress(transient=False) as bar:
            task = bar.add_task("synthesising trials", total=len(jobs))
            for n, b in results:
                frames, size_bytes = frames + n, size_bytes + b
                bar.advance(task)
    else:
        for n, b in results:
            frames, size_bytes = frames + n, size_bytes + b
    info = DatasetInfo(
        name=DATASET_NAME,
        camera=camera,
        crop_roi=crop_roi(size),
        participants=tuple(p.info for p in people),
        synthetic=True,
    )
    write_dataset_info(out_dir, info)
    size_bytes += sum((out_dir / f).stat().st_size for f in ("dataset.json", "participants.csv"))
    return {
        "participants": participants,
        "trials": len(jobs),
        "frames": frames,
        "seconds": time.perf_counter() - start,
        "bytes": size_bytes,
    }
