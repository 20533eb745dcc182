"""Report, for all 100 DOS cases, whether each hazard is really hidden before it enters the ego's path.

    python diagnostics/occlusion_report.py [--agent expert] [--cases 0-24]
    python diagnostics/occlusion_report.py --checkpoint reasonnet_agent/weights/cpu.pt    # the rig a checkpoint drives with
    python diagnostics/occlusion_report.py --sensors '{"front": {"width": 160, "height": 64}}'

Prints per scenario the share of cases whose hazard is hidden from every sensor for >= 1 s of the 3 s
before it enters the ego's path, the share where it was seen earlier (intermittent occlusion), and the share
where it was seen inside the labels' BEV grid (30 m ahead) before its last occlusion, where an ego-centred
grid memory could hold it (`--verbose`: the steps it was). "Seen" is
decided by the sensor rig asked for (default: the env's default rig), the same ray caster whose flags gate
an agent's perception view; the images themselves are not rendered.
"""
from __future__ import annotations

import json
from dataclasses import dataclass

import gymnasium as gym

import dos_envs
from dos_envs.analysis.occlusion import measure
from dos_envs.benchmark.agents import resolve_agent
from dos_envs.plumbing.cli import option, parse_args


@dataclass
class Args:
    """Whether each DOS hazard is hidden from a sensor rig before it enters the ego's path."""

    agent: str = option("visible", "agent driving the episodes (a registered name); visible reacts only to what it "
                                   "sees, so the geometry is that of an agent with no reason to react yet")
    cases: str = option("0-24", "case range a-b")
    verbose: bool = option(False, "one line per case")
    sensors: dict | None = option(None, "JSON object of sensor config overrides (dos_envs.sensors.config) of the rig "
                                        "that decides what is seen; none: the default rig")
    checkpoint: str | None = option(None, "a ReasonNet checkpoint: report on the sensor rig it drives with")

    def __post_init__(self) -> None:
        if self.checkpoint and self.sensors is not None:
            raise ValueError("give --checkpoint or --sensors, not both")


def sensor_rig(args: Args) -> dict:
    """The sensor config overrides of the rig to report on: a checkpoint's, --sensors, or {} (the default)."""
    if args.checkpoint:
        from reasonnet_agent.checkpoint import read_checkpoint

        return read_checkpoint(args.checkpoint)["sensors"]
    return args.sensors or {}


def main(argv: list[str] | None = None) -> None:
    args = parse_args(Args, argv, description=__doc__)
    lo, hi = (int(x) for x in args.cases.split("-"))
    rig = sensor_rig(args)
    source = f"the rig of {args.checkpoint}" if args.checkpoint else f"--sensors {json.dumps(args.sensors)}" if args.sensors else "default"
    print(f"rig: {source}")
    print(f"{'scenario':<18} {'hidden>=1s of 3s':>17} {'seen earlier':>13} {'seen in grid':>13} {'entered path':>13}")
    for name, (env_id, number, _) in dos_envs.SCENARIOS.items():
        recipe = resolve_agent(args.agent)
        agent = recipe.build()
        # the rig's visibility flags without its images: a compact observation renders nothing
        config = {**recipe.env_config, "sensors": rig, "observation": {"type": "kinematics"}}
        env = gym.make(env_id, config=config)
        records = [measure(env, agent, case=k) for k in range(lo, hi + 1)]
        n = len(records)
        if args.verbose:
            for r in records:
                print(f"   case {r.case:2d} enter={r.enter_time} hidden={r.hidden_in_window:.1f}s "
                      f"seen_before={r.seen_before_window} seen_in_window={r.seen_in_window} seen_in_grid={r.seen_in_grid} steps")
        hidden = sum(r.occluded for r in records)
        seen = sum(r.seen_before_window for r in records)
        in_grid = sum(r.seen_in_grid > 0 for r in records)
        entered = sum(r.enter_time is not None for r in records)
        print(f"#{number} {name:<15} {100 * hidden / n:>16.0f}% {100 * seen / n:>12.0f}% {100 * in_grid / n:>12.0f}% "
              f"{100 * entered / n:>12.0f}%")


if __name__ == "__main__":
    main()
