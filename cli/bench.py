"""``walkintent bench …``: how fast the online decoder is on this machine."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Annotated

import typer
from walkintent_cli.errors import user_errors

from walkintent.atomic import write_json
from walkintent.image_size import DEFAULT_IMAGE_SIZE, MIN_IMAGE_SIZE

if TYPE_CHECKING:
    from walkintent.bench import LatencyReport

app = typer.Typer(help="Benchmark the online decoder.", no_args_is_help=True)


def _frame_size(text: str | None) -> tuple[int, int] | None:
    """``WIDTHxHEIGHT`` → (width, height)."""
    if text is None:
        return None
    try:
        width, height = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise typer.BadParameter(f"expected WIDTHxHEIGHT, e.g. 160x160, got {text!r}") from None
    return width, height


@app.command("latency")
@user_errors
def latency(
    model_file: Annotated[
        Path | None,
        typer.Argument(
            help="model.ts / model.pt2 / model.onnx, an export folder or a run folder "
            "(its checkpoint runs eager, beside its exports)."
        ),
    ] = None,
    model: Annotated[
        str | None,
        typer.Option(help="A registered network instead (random weights), e.g. resnet18."),
    ] = None,
    image_size: Annotated[
        int, typer.Option(min=MIN_IMAGE_SIZE, help="Network input side, pixels (with --model).")
    ] = DEFAULT_IMAGE_SIZE,
    form: Annotated[str, typer.Option(help="Input form, dif or add (with --model).")] = "dif",
    decisions: Annotated[int, typer.Option(min=1, help="Timed decisions per runtime.")] = 300,
    warmup: Annotated[
        int, typer.Option(min=0, help="Decisions made and dropped before timing.")
    ] = 20,
    frame_size: Annotated[
        str | None,
        typer.Option(
            help="Synthetic frame size WIDTHxHEIGHT (default: the model's camera size, else "
            "160x160)."
        ),
    ] = None,
    source: Annotated[
        str | None, typer.Option(help="Use a video file's frames (or a camera index) instead.")
    ] = None,
    threads: Annotated[
        int | None,
        typer.Option(
            min=1,
            help="Intra-op threads of every runtime: torch.set_num_threads, ONNX Runtime's "
            "intra_op_num_threads, OpenVINO's INFERENCE_NUM_THREADS (default: torch's).",
        ),
    ] = None,
    device: Annotated[str, typer.Option(help="Torch device: cpu, cuda.")] = "cpu",
    min_duration: Annotated[
        float,
        typer.Option(min=0.0, help="Post-processing minimum duration, s (0: off)."),
    ] = 2.0,
    temporal: Annotated[
        str | None,
        typer.Option(
            help="With --model: also approach 4 (tcn or gru head) around the same backbone, "
            "streamed step by step, in the same run."
        ),
    ] = None,
    int8: Annotated[
        bool,
        typer.Option(
            "--int8/--no-int8",
            help="With --model: also quantise the ONNX export to int8 here and measure it.",
        ),
    ] = True,
    json_path: Annotated[
        Path | None, typer.Option("--json", help="Also write the results to this JSON file.")
    ] = None,
) -> None:
    """Per-decision latency (window + preprocessing + network + post-processing) per runtime.

    Eager, TorchScript, torch.export, ONNX Runtime (one row per execution provider, fp32 and
    int8) and OpenVINO (when installed), side by side, each also timed on the network alone.

    Beside them: the network's GFLOPs, this machine's matmul GFLOP/s, the implied fp32 floor
    and each median's ratio to it.
    """
    from walkintent.bench import bench_kinematic_latency, bench_latency, is_kinematic_target

    if model_file is not None and is_kinematic_target(model_file):
        # approach 4 on kinematics: depth geometry + decoder step + rule per decision
        report = bench_kinematic_latency(
            model_file, decisions=decisions, warmup=warmup, threads=threads
        )
        _print_report(report)
        if json_path is not None:
            write_json(json_path, report.to_dict())
            typer.echo(f"wrote {json_path}")
        return
    report = bench_latency(
        model_file,
        model=model,
        image_size=image_size,
        input_form=form,
        decisions=decisions,
        warmup=warmup,
        frame_size=_frame_size(frame_size),
        source=source,
        threads=threads,
        device=device,
        min_duration_s=min_duration,
        temporal=temporal,
        int8=int8,
    )
    _print_report(report)
    if json_path is not None:
        write_json(json_path, report.to_dict())
        typer.echo(f"wrote {json_path}")


def _print_report(report: LatencyReport) -> None:
    from rich.console import Console
    from rich.table import Table

    load = "n/a" if report.load_average is None else f"{report.load_average:.2f}"
    typer.echo(
        f"{report.model}: {report.input_form} input {report.image_size}x{report.image_size}; "
        f"frames: {report.frames}\n"
        f"torch {report.torch_version}, {report.threads} threads, device {report.device}, "
        f"load average {load}; {report.warmup} warm-up + {report.decisions} timed decisions"
    )
    table = Table(
        title="latency per decision: whole (window + preprocessing + network + "
        "post-processing) and network alone (net); / floor = median / fp32 compute floor"
    )
    columns = ("runtime", "median ms", "p95 ms", "p95/median", "max ms", "decisions/s",
               "median / floor", "net median ms", "net p95 ms", "net / floor")  # fmt: skip
    for name in columns:
        table.add_column(name, justify="left" if name == "runtime" else "right")
    bound = report.lower_bound_ms

    def ratio(value: float) -> str:
        return "n/a" if not bound else f"{value / bound:.2f}x"

    for row in report.rows:
        table.add_row(
            row.runtime,
            f"{row.median_ms:.2f}",
            f"{row.p95_ms:.2f}",
            f"{row.p95_ms / row.median_ms:.2f}",
            f"{row.max_ms:.2f}",
            f"{row.decisions_per_s:.1f}",
            ratio(row.median_ms),
            f"{row.network_median_ms:.2f}",
            f"{row.network_p95_ms:.2f}",
            ratio(row.network_median_ms),
        )
    Console(width=160).print(table)
    gflops = "n/a (cannot be counted)" if report.gflops is None else f"{report.gflops:.3f}"
    floor = "n/a" if bound is None else f"{bound:.2f} ms"
    typer.echo(
        f"GFLOPs per decision (conv/matmul, FlopCounterMode, a multiply-add = 2): {gflops}\n"
        f"matmul float32 {report.matmul_size}x{report.matmul_size}, best of "
        f"{report.matmul_repeats} before and after the rows: {report.matmul_gflops_per_s:.1f} "
        "GFLOP/s\n"
        f"fp32 compute floor = GFLOPs / (GFLOP/s): {floor}\n"
        + (
            "geometry alone (depth leg mask, leg geometry, rates): "
            if report.input_form == "kinematics"
            else "preprocessing alone (make_input of one window): "
        )
        + f"{report.preprocess_median_ms:.2f} ms"
    )
    for note in report.notes:
        typer.echo(f"note: {note}")
