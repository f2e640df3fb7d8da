"""``walkintent simulate-trials``: replay the untrimmed test trials through the online decoder."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer
from walkintent_cli.errors import user_errors
from walkintent_cli.options import Quiet, RunDataOption, Threads

# The rule options of simulate-trials and stream (here until cli/options.py takes them).
RuleChoice = Annotated[
    str | None,
    typer.Option(
        "--rule",
        help="Decision rule: paper (the paper's post-processing), filter (the probabilistic "
        "online filter: an HMM forward filter, TR<->TL impossible) or none (raw argmax). "
        "Default: the run config's online.rule; paper for a model file.",
    ),
]
RuleSettings = Annotated[
    list[str] | None,
    typer.Option(
        "--set",
        help="Override the run config's online section (the schema's defaults for a model "
        "file), key=value; repeatable: online.rule, the paper rule's online.min_duration_s and "
        "online.forbidden (e.g. [[2,3],[3,2]] or []), the filter's online.filter.dwell_s, "
        "rate_hz, emission_floor, class_prior (e.g. [0.4,0.3,0.15,0.15]), switch_threshold, "
        "forbidden, num_classes.",
    ),
]
RuleParams = Annotated[
    list[str] | None,
    typer.Option(
        "--rule-param",
        help="Deprecated: --set online.<key>=value. One parameter of the chosen rule, "
        "key=value (paper: online.<key>; filter: online.filter.<key>); repeatable.",
    ),
]
#: The one line ``--rule-param`` prints on stderr.
RULE_PARAM_DEPRECATED = (
    "warning: --rule-param is deprecated; write --set online.<key>=value for the paper rule, "
    "--set online.filter.<key>=value for the filter"
)


def rule_params(items: list[str] | None) -> dict[str, str]:
    """``--rule-param`` values as the chosen rule's parameters (``{"dwell_s": "1.5"}``),
    after the one-line deprecation notice on stderr; the library translates them into the
    ``online.<key>`` overrides they stand for."""
    from walkintent.online.rules import parse_rule_params

    if items:
        typer.echo(RULE_PARAM_DEPRECATED, err=True)
    return parse_rule_params(items)


def given(ctx: typer.Context, name: str) -> bool:
    """Whether the option ``name`` was on the command line, not left at its shown default."""
    source = ctx.get_parameter_source(name)
    return source is not None and source.name == "COMMANDLINE"


@user_errors
def simulate_trials(
    ctx: typer.Context,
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
        typer.Option(help="Output folder (default: <run>/replay, or beside a model file)."),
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
            "accepted (0 turns the rule off; TR<->TL stays forbidden). Only for the paper rule; "
            "when not given, the run config's online.min_duration_s (2.0 unless it says "
            "otherwise).",
        ),
    ] = 2.0,
    rule: RuleChoice = None,
    settings: RuleSettings = None,
    rule_param: RuleParams = None,
    plots: Annotated[
        bool, typer.Option("--plots/--no-plots", help="Write a PNG per trial and delays.png.")
    ] = True,
    force: Annotated[
        bool, typer.Option("--force", help="Replace an existing simulation in the folder.")
    ] = False,
    device: Annotated[str, typer.Option(help="Torch device of the model: cpu, cuda.")] = "cpu",
    threads: Threads = None,
    stream: Annotated[
        bool,
        typer.Option(
            "--stream",
            help="Push the frames one at a time through the streaming decoder (the reference, "
            "with per-decision latencies) instead of classifying each trial's windows in "
            "batches (the default: the same decisions, many times faster, no latencies).",
        ),
    ] = False,
    workers: Annotated[
        int,
        typer.Option(
            min=0,
            help="Replay the trials in this many processes (batched replay only; each with "
            "--threads torch threads, default 1). 0 or 1: in this process. The results do not "
            "depend on it.",
        ),
    ] = 0,
    batch_size: Annotated[
        int, typer.Option(min=1, help="Windows per network call of the batched replay.")
    ] = 64,
    ceiling: Annotated[
        bool,
        typer.Option(
            "--ceiling/--no-ceiling",
            help="On synthetic data with the generator's truth (on by default): train (or "
            "reuse) the kinematic ceiling in <out>/ceiling and report it beside the rules "
            "(absent on real data, and when no participant is left to train it on).",
        ),
    ] = True,
    ceiling_run: Annotated[
        Path | None,
        typer.Option(
            help="A finished ceiling run folder (a kinematic decoder on the truth whose train and "
            "validation splits leave the simulated participants out) to score instead of "
            "training one."
        ),
    ] = None,
    quiet: Quiet = False,
) -> None:
    """Decide an intention at every new window of every test trial, as the walker would.

    Writes summary.json, trials.csv, decisions.csv, rules.csv and the figures, then prints the
    means and the three decision rules side by side on the same probabilities.
    """
    from rich.progress import track

    from walkintent.replay.run import rules_text, rules_with_ceiling, run_replay

    def bar(streams):  # type: ignore[no-untyped-def]
        return track(streams, description="simulating trials", transient=True)

    s = run_replay(
        source,
        data_dir=data,
        out=out,
        test=test,
        min_duration_s=min_duration if given(ctx, "min_duration") else None,
        rule=rule,
        rule_params=rule_params(rule_param),
        settings=settings or (),
        plots=plots,
        force=force,
        progress=None if quiet else bar,
        device=device,
        threads=threads,
        stream=stream,
        workers=workers,
        batch_size=batch_size,
        ceiling=ceiling,
        ceiling_run=ceiling_run,
    )
    who = ", ".join(map(str, s["participants"]))
    typer.echo(f"participants {who} ({s['participants_from']})")
    medians = ", ".join(
        f"{name} {'—' if d['median_s'] is None else format(d['median_s'], '+.2f')} s"
        for name, d in s["delays"].items()
    )
    typer.echo(
        f"{s['trials']} trials: IA {s['ia']:.4f}, wIA {s['wia']:.4f}, IP {s['ip']:.4f}, "
        f"cIP {s['cip']:.4f} (acc {s['acc_raw']:.4f} raw, {s['acc_post']:.4f} after the "
        f"{s['rule']} rule)\n"
        f"median delays: {medians}; within {s['budget_s']:g} s: {_pct(s['within_budget'])}, "
        f"within ±{s['budget_s']:g} s: {_pct(s['within_window'])}; "
        f"{_num(s['false_switches_per_trial'], '.2f')} false switches per trial; "
        f"frame mAP {_num(s['frame_map'], '.4f')}\n"
        f"{_replay_line(s['replay'])}\n"
        f"the rules on the same probabilities"
        f"{' (and the kinematic ceiling: synthetic only)' if 'ceiling' in s else ''}:\n"
        f"{rules_text(rules_with_ceiling(s), s['budget_s'])}"
    )
    if "ceiling_absent" in s:
        typer.echo(f"no kinematic ceiling: {s['ceiling_absent']}")


def _replay_line(replay: dict) -> str:  # type: ignore[type-arg]
    """How long the replay took against the recordings' duration."""
    return (
        f"replay ({replay['mode']}): {replay['wall_s']:.1f} s for "
        f"{replay['recording_s'] / 60:.1f} min of recording, {replay['seconds_per_minute']:.2f} "
        f"s per minute, {replay['real_time_factor']:.1f}x real time"
    )


def _pct(value: float | None) -> str:
    return "—" if value is None else f"{value:.1%}"


def _num(value: float | None, spec: str) -> str:
    return "—" if value is None else format(value, spec)
