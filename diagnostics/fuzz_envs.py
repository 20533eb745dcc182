"""Fuzz the four DOS envs with hostile action policies and check the env contract on every step and episode.

    python diagnostics/fuzz_envs.py --episodes 10000 --out fuzz.jsonl             # sensors off (fast)
    python diagnostics/fuzz_envs.py --episodes 300 --sensors --out fuzz_sensors.jsonl
    python diagnostics/fuzz_envs.py --out fuzz.jsonl --report                      # counts of a (partial) run

Episode i is a pure function of i (and --seed): its scenario, policy and source rotate with i so that any
prefix of the run covers every scenario x policy pair, with fixed cases (all 25) and procedural seeds.
Every finished episode appends one JSON line to --out, so the run is resumable and can be chunked: rerunning
the same command (or a larger --episodes) skips the indices already in the file, and --start/--episodes
select a chunk; several chunk files can be reported together (--report --out a.jsonl b.jsonl).

Checked per step: the observation is in `observation_space` and finite, `info["time"]` and route completion
are finite and in range. Per episode: the final metrics are finite, 0 <= RC <= 100, 0 <= IS <= 1,
DS = RC x IS, re-scoring the final `info["infractions"]` offline with `score_episode` gives the same
metrics, the episode ends within its route timeout, and stepping once more raises (the env contract).
Failures are counted by check; the first few are printed with the episode that reproduces them.
"""
from __future__ import annotations

import json
import math
import sys
import time
import traceback
from collections import Counter
from dataclasses import dataclass
from pathlib import Path

import gymnasium as gym
import numpy as np

import dos_envs
from dos_envs.plumbing.cli import option, parse_args
from dos_envs.scoring.metrics import Event, score_episode

POLICIES = ("uniform", "bang-bang", "full-lock", "reversing", "huge")
SCENARIOS = tuple(dos_envs.SCENARIOS)
NUMERIC_METRICS = ("route_completion", "infraction_score", "driving_score", "route_length_m", "distance_m",
                   "off_route_m", "duration_s")


class Policy:
    """An action policy for one episode, drawn from its own generator."""

    def __init__(self, name: str, rng: np.random.Generator) -> None:
        self.name, self.rng = name, rng
        self.held = rng.choice([-1.0, 1.0], size=2)
        self.lock = rng.choice([-1.0, 1.0])

    def __call__(self, step: int) -> np.ndarray:
        rng = self.rng
        if self.name == "uniform":
            action = rng.uniform(-1.0, 1.0, 2)
        elif self.name == "bang-bang":  # each component at ±1, switching now and then
            flip = rng.random(2) < 0.1
            self.held = np.where(flip, -self.held, self.held)
            action = self.held
        elif self.name == "full-lock":  # steering held at one stop, throttle random
            action = np.array([rng.uniform(0.0, 1.0), self.lock])
        elif self.name == "reversing":  # asks to reverse: full brake from standstill, steering swinging
            action = np.array([-1.0, math.sin(step / 7.0)])
        else:  # "huge": finite values far outside the action box (the env clips them)
            action = rng.choice([-1.0, 1.0], 2) * 10.0 ** rng.uniform(0, 30, 2)
        return np.asarray(action, dtype=np.float32 if self.name != "huge" else np.float64)


def episode_plan(i: int, seed: int) -> dict:
    """Scenario, policy and source of episode i: rotating so that any prefix covers every pair."""
    scenario = SCENARIOS[i % len(SCENARIOS)]
    policy = POLICIES[(i // len(SCENARIOS)) % len(POLICIES)]
    block = i // (len(SCENARIOS) * len(POLICIES))
    if block % 2 == 0:
        return {"i": i, "scenario": scenario, "policy": policy, "case": (block // 2) % dos_envs.NUM_CASES,
                "seed": seed + i}
    return {"i": i, "scenario": scenario, "policy": policy, "case": None, "seed": seed + i}


def _finite_obs(obs: dict) -> bool:
    return all(np.all(np.isfinite(v)) for v in obs.values() if np.asarray(v).dtype.kind == "f")


def run_episode(env: gym.Env, plan: dict) -> dict:
    """Drive one episode with its policy; return the plan with steps, termination and the failed checks."""
    base = env.unwrapped
    failures: list[str] = []
    options = None if plan["case"] is None else {"case": plan["case"]}
    obs, info = env.reset(seed=plan["seed"], options=options)
    policy = Policy(plan["policy"], np.random.default_rng([plan["seed"], 0xF022]))
    max_steps = math.ceil(base.timeout_s * base.config["policy_frequency"]) + 1
    steps, terminated, truncated = 0, False, False
    while not (terminated or truncated):
        if not env.observation_space.contains(obs):
            failures.append("obs_not_in_space")
        if not _finite_obs(obs) or not math.isfinite(info["time"]):
            failures.append("non_finite_obs")
        if not 0.0 <= info["route_completion"] <= 100.0:
            failures.append("route_completion_range")
        if steps >= max_steps:
            failures.append("episode_too_long")
            break
        obs, _, terminated, truncated, info = env.step(policy(steps))
        steps += 1
    out = {**plan, "steps": steps, "termination": None, "failures": failures}
    if not (terminated or truncated):
        return out
    metrics = info.get("metrics")
    if metrics is None:
        failures.append("no_metrics")
        return out
    out["termination"] = metrics["termination"]
    failures += check_metrics(metrics, info, base)
    try:
        env.step(np.zeros(2, np.float32))
        failures.append("step_after_end_accepted")
    except RuntimeError:
        pass
    return out


def check_metrics(metrics: dict, info: dict, base) -> list[str]:
    """The final metrics' consistency checks (see the module docstring)."""
    failures = []
    if not all(math.isfinite(metrics[k]) for k in NUMERIC_METRICS):
        failures.append("non_finite_metrics")
        return failures
    rc, is_, ds = metrics["route_completion"], metrics["infraction_score"], metrics["driving_score"]
    if not (0.0 <= rc <= 100.0 and 0.0 <= is_ <= 1.0):
        failures.append("metric_range")
    if not math.isclose(ds, rc * is_, rel_tol=1e-9, abs_tol=1e-9):
        failures.append("ds_not_rc_times_is")
    if metrics["duration_s"] > base.timeout_s + 1.0 / base.config["policy_frequency"] + 1e-6:
        failures.append("past_timeout")
    events = [Event(**e) for e in info["infractions"]]
    rescored = score_episode(
        events, metrics["route_length_m"], rc / 100.0 * metrics["route_length_m"], metrics["distance_m"],
        metrics["off_route_m"], metrics["duration_s"], blocked=metrics["blocked"], timeout=metrics["timeout"],
        termination=metrics["termination"],
    )
    for key, value in rescored.items():
        same = math.isclose(value, metrics[key], rel_tol=1e-9, abs_tol=1e-9) if isinstance(value, float) \
            else value == metrics[key]
        if not same:
            failures.append(f"rescore_differs:{key}")
    return failures


def read_results(paths: list[Path]) -> dict[int, dict]:
    results = {}
    for path in paths:
        if path.exists():
            for line in path.read_text().splitlines():
                try:
                    row = json.loads(line)
                except json.JSONDecodeError:  # a torn last line of a killed run: that episode runs again
                    continue
                results[row["i"]] = row
    return results


def report(results: dict[int, dict]) -> str:
    rows = list(results.values())
    modes = {r.get("sensors") for r in rows}
    sensors = "on" if modes == {True} else "off" if modes == {False} else "mixed"
    failed = [r for r in rows if r["failures"]]
    checks = Counter(f for r in rows for f in dict.fromkeys(r["failures"]))
    lines = [
        f"episodes {len(rows)} (sensors {sensors}), "
        f"steps {sum(r['steps'] for r in rows)}, episodes with a failed check {len(failed)}",
        "  by scenario: " + ", ".join(f"{k} {v}" for k, v in sorted(Counter(r["scenario"] for r in rows).items())),
        "  by policy:   " + ", ".join(f"{k} {v}" for k, v in sorted(Counter(r["policy"] for r in rows).items())),
        "  by source:   " + f"case {sum(r['case'] is not None for r in rows)}, "
                            f"procedural {sum(r['case'] is None for r in rows)}",
        "  terminations: " + ", ".join(f"{k} {v}" for k, v in Counter(r["termination"] for r in rows).most_common()),
        "  failed checks: " + (", ".join(f"{k} {v}" for k, v in checks.most_common()) or "none"),
    ]
    for r in failed[:5]:
        lines.append(f"  e.g. episode {r['i']}: {r['scenario']} {r['policy']} case={r['case']} seed={r['seed']}: "
                     f"{r['failures'][:3]}")
    return "\n".join(lines)


@dataclass
class Args:
    """Fuzz the DOS envs with hostile action policies (one chunk of episodes)."""

    episodes: int = option(200, "episodes of this chunk")
    start: int = option(0, "index of the chunk's first episode")
    seed: int = option(0, "seed the episode plans derive from")
    sensors: bool = option(False, "full sensor rig (off: sensors disabled)")
    out: list[Path] = option(help="JSONL results (the first is appended to; all are read to skip done episodes)",
                             default_factory=lambda: [Path("fuzz.jsonl")])
    report: bool = option(False, "only print the counts of --out")


def main(argv: list[str] | None = None) -> int:
    args = parse_args(Args, argv, description=__doc__)
    results = read_results(args.out)
    if args.report:
        print(report(results))
        return 0
    config = None if args.sensors else {"sensors": {"enabled": False}}
    envs = {name: gym.make(dos_envs.SCENARIOS[name][0], config=config) for name in SCENARIOS}
    todo = [i for i in range(args.start, args.start + args.episodes) if i not in results]
    print(f"{args.episodes - len(todo)} episodes already in {args.out[0]}, running {len(todo)}", file=sys.stderr)
    start = time.perf_counter()
    with open(args.out[0], "a") as f:
        for n, i in enumerate(todo, 1):
            plan = episode_plan(i, args.seed)
            try:
                row = run_episode(envs[plan["scenario"]], plan)
            except Exception as e:  # noqa: BLE001 (an exception is a finding, recorded with its episode)
                row = {**plan, "steps": 0, "termination": None,
                       "failures": [f"exception:{type(e).__name__}: {e}"], "traceback": traceback.format_exc()}
            row["sensors"] = args.sensors
            f.write(json.dumps(row) + "\n")
            f.flush()
            results[i] = row
            if n % 100 == 0:
                print(f"  {n}/{len(todo)} in {time.perf_counter() - start:.0f} s", file=sys.stderr)
    chunk = {i: results[i] for i in range(args.start, args.start + args.episodes) if i in results}
    print(report(chunk))
    return 1 if any(r["failures"] for r in chunk.values()) else 0


if __name__ == "__main__":
    sys.exit(main())
