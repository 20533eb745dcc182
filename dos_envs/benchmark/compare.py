"""Several agents side by side, under the DOS scoring and CARLA leaderboard 1.0's (README, "Benchmark integrity").

    python -m dos_envs.benchmark.compare                       # the baselines and probes, all 100 cases
    python -m dos_envs.benchmark.compare --agents expert,visible --split eval

Each agent is one `dos-bench` run (`run_benchmark`) in `<out>/<agent>`, so an interrupted comparison resumes
where it stopped and a finished agent is not run again. Prints a Markdown table: SR per scenario under both
scorings, and DS over all scenarios under both.
"""
from __future__ import annotations

import argparse
from collections.abc import Sequence
from pathlib import Path

import dos_envs
from dos_envs.benchmark.runner import SPLITS, RunSpec, default_workers, folder_name, run_benchmark
from dos_envs.benchmark.summary import Summary

DEFAULT_AGENTS = ("expert", "constant-speed", "visible", "tracking", "social", "tracking+social", "probe-cap-4",
                  "probe-cap-6", "probe-cap-8", "probe-slow-near-occluders", "probe-hard-launch", "probe-wait-at-lines")


def markdown_table(summaries: list[Summary]) -> str:
    """One row per agent: SR #1..#4 (DOS), SR #1..#4 (LB1.0), DS all (DOS), DS all (LB1.0)."""
    numbers = [f"#{k}" for k in range(1, len(dos_envs.SCENARIOS) + 1)]
    head = ["agent", "privileged", *(f"SR {n}" for n in numbers), "DS all", *(f"SR {n} LB1.0" for n in numbers),
            "DS all LB1.0"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for summary in summaries:
        rows = {row.scenario: row for row in summary.rows}
        sr = [f"{rows[s].stats['SR'].mean:.0f}" for s in dos_envs.SCENARIOS]
        sr1 = [f"{rows[s].stats['SR_LB1'].mean:.0f}" for s in dos_envs.SCENARIOS]
        total = next(row for row in summary.rows if row.scenario not in dos_envs.SCENARIOS)
        cells = [f"`{summary.agent}`", "yes" if summary.privileged else "no", *sr,
                 f"{total.stats['DS'].mean:.1f}", *sr1, f"{total.stats['DS_LB1'].mean:.1f}"]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m dos_envs.benchmark.compare", description=__doc__.splitlines()[0])
    parser.add_argument("--agents", default=",".join(DEFAULT_AGENTS), help="comma-separated agent names")
    parser.add_argument("--split", default="all", choices=list(SPLITS))
    parser.add_argument("--workers", type=int, default=default_workers())
    parser.add_argument("--out", default="results/compare", help="one dos-bench folder per agent under this")
    args = parser.parse_args(argv)
    agents = [a for a in args.agents.split(",") if a]
    summaries = []
    for agent in agents:
        out = Path(args.out) / folder_name(agent)
        summaries.append(run_benchmark(RunSpec(agent=agent, split=args.split, workers=args.workers, out=out)))
        print(f"{agent}: done ({len(summaries)}/{len(agents)})", flush=True)
    print(markdown_table(summaries))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
