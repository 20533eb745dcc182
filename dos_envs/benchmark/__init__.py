"""The DOS benchmark runner: `run_benchmark(RunSpec(...)) -> Summary`, and the `dos-bench` command."""
from dos_envs.benchmark.runner import RunSpec, run_benchmark
from dos_envs.benchmark.summary import Summary

__all__ = ["RunSpec", "Summary", "run_benchmark"]
