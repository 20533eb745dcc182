"""Several agents side by side, under the DOS scoring and CARLA leaderboard 1.0's (README, "Results on DOS").

    python -m dos_envs.benchmark.compare                       # the baselines and probes, the 80 eval pairs
    python -m dos_envs.benchmark.compare --agents expert,visible --split variants --variants 20 --seed 300

Each agent is one `dos-bench` run (`run_benchmark`) in `<out>/<agent>`, so an interrupted comparison resumes
where it stopped and a finished agent is not run again. Prints a Markdown table: per scenario the pair SR
(case and twin both succeed) with each member's SR beside it (hazard / twin), DS over both members of every
scenario, and the paper's LB1.0 SR (hazard members) and DS.
"""
from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import dos_envs
from dos_envs.benchmark.runner import SPLITS, VARIANTS, RunSpec, default_workers, folder_name, run_benchmark
from dos_envs.benchmark.summary import Summary
from dos_envs.plumbing.cli import option, parse_args

BASELINES = ("expert", "constant-speed", "visible", "tracking", "social", "tracking+social")
PROBES = ("probe-cap-4", "probe-cap-6", "probe-cap-8", "probe-slow-near-occluders", "probe-slow-at-vans",
          "probe-slow-beside-trucks", "probe-creep-past-trucks", "probe-hard-launch", "probe-blind-launch",
          "probe-wait-at-lines", "probe-wait-after-green", "probe-limiter-speed", "probe-lawful-top-speed")
DEFAULT_AGENTS = BASELINES + PROBES


def _number(value: float) -> str:
    return "–" if value != value else f"{value:.0f}"  # NaN: no such member was run


def markdown_table(summaries: list[Summary]) -> str:
    """One row per agent: per scenario the pair SR and each member's (hazard / twin), DS over all scenarios'
    members, then the hazard members' SR #1..#4 and DS under LB1.0."""
    numbers = [f"#{k}" for k in range(1, len(dos_envs.SCENARIOS) + 1)]
    head = ["agent", "privileged", *(f"SR {n} pair (hazard / twin)" for n in numbers), "DS all",
            *(f"SR {n} LB1.0" for n in numbers), "DS all LB1.0"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for summary in summaries:
        rows = {row.scenario: row for row in summary.rows}
        sr = [f"**{_number(rows[s].stats['SR'].mean)}** ({_number(rows[s].stats['SR_hazard'].mean)} / "
              f"{_number(rows[s].stats['SR_twin'].mean)})" for s in dos_envs.SCENARIOS]
        sr1 = [_number(rows[s].stats['SR_LB1'].mean) for s in dos_envs.SCENARIOS]
        total = next(row for row in summary.rows if row.scenario not in dos_envs.SCENARIOS)
        cells = [f"`{summary.agent}`", "yes" if summary.privileged else "no", *sr,
                 f"{total.stats['DS'].mean:.1f}", *sr1, f"{total.stats['DS_LB1'].mean:.1f}"]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


@dataclass
class Args:
    """Run several agents through dos-bench and print their pair-scored table."""

    agents: list[str] = option(help="agent names (registered, module:Class or sb3:...)",
                               default_factory=lambda: list(DEFAULT_AGENTS))
    split: str = option("eval", "case split (as dos-bench --split)", choices=(*SPLITS, VARIANTS))
    variants: int = option(20, f"with --split {VARIANTS}: variants per scenario")
    seed: int = option(0, f"with --split {VARIANTS}: the variants' base seed")
    workers: int = option(help="dos-bench worker processes per agent", default_factory=default_workers)
    out: str = option("results/compare", "one dos-bench folder per agent under this")


def main(argv: Sequence[str] | None = None) -> int:
    args = parse_args(Args, argv, prog="python -m dos_envs.benchmark.compare", description=__doc__.split("\n\n")[1])
    summaries = []
    for agent in args.agents:
        out = Path(args.out) / folder_name(agent)
        spec = RunSpec(agent=agent, split=args.split, workers=args.workers, out=out, variants=args.variants,
                       seed=args.seed)
        summaries.append(run_benchmark(spec))
        print(f"{agent}: done ({len(summaries)}/{len(args.agents)})", flush=True)
    print(markdown_table(summaries))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
