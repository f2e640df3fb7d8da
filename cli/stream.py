"""``walkintent stream``: decode walking intention online from a video file or a camera."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Annotated

import typer
from walkintent_cli.errors import user_errors
from walkintent_cli.options import Threads
from walkintent_cli.simulate import RuleChoice, RuleParams, RuleSettings, given, rule_params


@user_errors
def stream(
    ctx: typer.Context,
    model_file: Annotated[
        Path,
        typer.Argument(
            help="model.ts / model.pt2 / model.onnx, an export folder, or a run folder (its "
            "export; its best checkpoint when it has none)."
        ),
    ],
    source: Annotated[
        str, typer.Option(help="A video file, or a camera index (0, 1, ...); ./0 for a file '0'.")
    ],
    min_duration: Annotated[
        float,
        typer.Option(
            min=0.0,
            help="Post-processing: minimum action duration, s (the paper: 2). 0 turns "
            "post-processing off. Only for the paper rule; when not given, a run folder's "
            "online.min_duration_s (2.0 unless its config says otherwise).",
        ),
    ] = 2.0,
    rule: RuleChoice = None,
    settings: RuleSettings = None,
    rule_param: RuleParams = None,
    max_decisions: Annotated[
        int | None, typer.Option(min=1, help="Stop after this many decisions.")
    ] = None,
    source_fps: Annotated[
        float | None,
        typer.Option(
            min=0.001, help="The source's frame rate, when it reports none or a wrong one."
        ),
    ] = None,
    device: Annotated[str, typer.Option(help="Torch device for the network: cpu, cuda.")] = "cpu",
    threads: Threads = None,
) -> None:
    """Decode intention online from a video or a camera: one JSON line per decision on stdout.

    Keys: time_s, class (after the decision rule), raw_class, probabilities, latency_ms.

    Frames are down-sampled to the model's rate (15 Hz) as in training.

    Ctrl-C or the end of the video stops the stream; a summary line goes to stderr.
    """
    from walkintent.online import configured_rule, open_source, run_stream, torch_threads
    from walkintent.run.source import online_section, streaming_decoder

    decider = configured_rule(
        rule,
        online_section(model_file),
        rule_params(rule_param),
        min_duration if given(ctx, "min_duration") else None,
        settings or (),
    )
    with torch_threads(threads):
        decoder = streaming_decoder(model_file, decider, device)
        summary = run_stream(
            decoder,
            open_source(source, source_fps),
            emit=lambda record: typer.echo(json.dumps(record)),
            max_decisions=max_decisions,
        )
    typer.echo(summary.line(), err=True)
