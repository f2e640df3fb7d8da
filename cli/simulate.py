"""``walkintent simulate-trials``: replay the untrimmed test trials through the online decoder."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer
from walkintent_cli.errors import user_errors
from walkintent_cli.options import Quiet, Rule, RunDataOption, Threads


@user_errors
def simulate_trials(
    source: Annotated[
        Path,
        typer.Argument(
            help="A run folder (walkintent fit), an export folder, or a model file "
            "(model.ts, model.pt2, model.onnx)."
        ),
    ],
    data: RunDataOption = None,
    out: Annotated[
        Path | None,
        typer.Option(help="Output folder (default: <run>/simulation, or beside a model file)."),
    ] = None,
    test: Annotated[
        str | None,
        typer.Option(
            help="Participants to simulate, e.g. '8,11,15' (default: the run's test split, "
            "else the paper's)."
        ),
    ] = None,
    min_duration: Annotated[
        float,
        typer.Option(
            min=0.0,
            help="Post-processing: minimum duration (s) of an action before a change is "
            "accepted (0 turns the rule off; TR<->TL stays forbidden). Only for --rule paper.",
        ),
    ] = 2.0,
    rule: Rule = "paper",
    plots: Annotated[
        bool, typer.Option("--plots/--no-plots", help="Write a PNG per trial and delays.png.")
    ] = True,
    force: Annotated[
        bool, typer.Option("--force", help="Replace an existing simulation in the folder.")
    ] = False,
    device: Annotated[str, typer.Option(help="Torch device of the model: cpu, cuda.")] = "cpu",
    threads: Threads = None,
    quiet: Quiet = False,
) -> None:
    """Decide an intention at every new window of every test trial, as the walker would.

    Writes summary.json, trials.csv, decisions.csv and the figures, then prints the means.
    """
    from rich.progress import track

    from walkintent.replay.run import run_simulation

    def bar(streams):  # type: ignore[no-untyped-def]
        return track(streams, description="simulating trials", transient=True)

    s = run_simulation(
        source,
        data_dir=data,
        out=out,
        test=test,
        min_duration_s=min_duration,
        rule=rule,
        plots=plots,
        force=force,
        progress=None if quiet else bar,
        device=device,
        threads=threads,
    )
    medians = ", ".join(
        f"{name} {'—' if d['median_s'] is None else format(d['median_s'], '+.2f')} s"
        for name, d in s["delays"].items()
    )
    typer.echo(
        f"{s['trials']} trials: IA {s['ia']:.4f}, wIA {s['wia']:.4f}, IP {s['ip']:.4f}, "
        f"cIP {s['cip']:.4f} (acc {s['acc_raw']:.4f} raw, {s['acc_post']:.4f} after the "
        f"{s['rule']} rule)\n"
        f"median delays: {medians}; within {s['budget_s']:g} s: {_pct(s['within_budget'])}"
    )


def _pct(value: float | None) -> str:
    return "—" if value is None else f"{value:.1%}"
