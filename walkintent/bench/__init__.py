"""Benchmarks of the online decoder: per-decision latency of each runtime on this machine."""

from walkintent.bench.compute import count_gflops, matmul_gflops_per_s
from walkintent.bench.kinematic import bench_kinematic_latency, is_kinematic_target
from walkintent.bench.latency import LatencyReport, LatencyRow, bench_latency, measure_runtime
from walkintent.bench.runtimes import Runtime, Runtimes, runtimes_for_model, runtimes_for_path

__all__ = [
    "LatencyReport",
    "LatencyRow",
    "Runtime",
    "Runtimes",
    "bench_kinematic_latency",
    "bench_latency",
    "count_gflops",
    "is_kinematic_target",
    "matmul_gflops_per_s",
    "measure_runtime",
    "runtimes_for_model",
    "runtimes_for_path",
]
