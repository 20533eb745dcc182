"""`dos-bench`: evaluate an agent on the DOS cases and print the paper's table.

The command-line arguments are the fields of one dataclass, `RunSpec` (parsed by `dos_envs.plumbing.cli`, as
every command is); notebooks call the same thing with
`run_benchmark(RunSpec(agent="constant-speed", split="train"))`, which returns a `Summary`.

Episodes run in `--workers` local processes (`--backend local`, the default) or as Ray tasks
(`--backend ray`, with Ray installed: `pip install 'dos-reasonnet[ray]'`) on a new local Ray instance, or on
the cluster at `--ray-address` (or $RAY_ADDRESS), e.g. `dos-bench --backend ray --ray-address auto` on a
cluster node. Both write the same records, so either can resume the other's run. See `pool.py`.
"""
from __future__ import annotations

import math
import os
import re
import sys
from collections.abc import Sequence
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

from tqdm import tqdm

import dos_envs
from dos_envs.envs.town import NUM_ROUTES
from dos_envs.benchmark.agents import AGENTS, AgentError, AgentRecipe, resolve_agent
from dos_envs.benchmark.pool import run_episodes
from dos_envs.benchmark.records import AgentIdentity, Episode, RecordStore, RunError, code_version
from dos_envs.benchmark.summary import Summary, table_row
from dos_envs.plumbing.cli import option, parse_args
from dos_envs.plumbing.parallel import BACKENDS
from dos_envs.plumbing.process import run_command
from dos_envs.plumbing.provenance import recorded_run

SPLITS: dict[str, tuple[int, ...]] = {
    "train": tuple(dos_envs.TRAIN_CASES),
    "eval": tuple(dos_envs.EVAL_CASES),
    "all": tuple(range(dos_envs.NUM_CASES)),
}
ALL = "all"
# `--split variants`: procedural variants (scenes no fixed case holds), to choose settings on without the eval
# cases. Variant i is the scene of seed VARIANT_SEED + --seed + i; dos-collect's procedural episodes take 31-bit
# hashed seeds (`experts.dataset.collect`), so a dataset almost surely holds none of these scenes.
VARIANTS = "variants"
VARIANT_SEED = 5000
# Which members of each counterfactual pair run (design §3, "Twins"): both (pair scoring, the benchmark's), or
# one of them alone, e.g. `hazard` for the paper's cases without their twins.
MEMBERS = {"both": (False, True), "hazard": (False,), "twin": (True,)}
DEFAULT_EPISODE_TIMEOUT_S = 900.0  # an expert episode takes seconds; a slow learned agent with sensors, minutes


DESCRIPTION = """Evaluate an agent on the DOS occlusion benchmark and print the paper's table
(DS, RC, IS, CR, Red, Blocked, SR: mean ± std over repeats). Reruns on the same --out resume."""


def folder_name(agent: str) -> str:
    """The agent's name as a folder name (`results/<folder_name>` is a run's default --out)."""
    return re.sub(r"[^\w.-]+", "_", agent)


def default_workers() -> int:
    return min(2, os.cpu_count() or 1)


@dataclass
class RunSpec:
    """One benchmark run. `__post_init__` checks every field and resolves "all" and the split, so that
    `scenarios`, `cases` and `video` hold exactly what will run. Lists may also be given as comma-separated
    strings, as on the command line."""

    agent: str = option("expert", f"{', '.join(AGENTS)}; or module:Class; or sb3:[ALGO:]model.zip")
    agent_kwargs: dict[str, Any] = option(help="JSON object of agent constructor arguments", default_factory=dict)
    scenarios: Sequence[str] = option(
        (ALL,), f"comma-separated: {', '.join(dos_envs.SCENARIOS)} (or env IDs: ParkedCars, dos/ParkedCars-v0); or "
        f"all (the four); or {dos_envs.TOWN} (DOS-Town's {NUM_ROUTES} routes, whatever the split)"
    )
    split: str = option("eval", f"case split: train (0-4), eval (5-24) or all (0-24); or {VARIANTS}: --variants "
                        "procedural variants per scenario, to choose settings on without the eval cases",
                        choices=(*SPLITS, VARIANTS))
    variants: int = option(20, f"with --split {VARIANTS}: variants per scenario; variant i is the scene of seed "
                           f"{VARIANT_SEED} + --seed + i")
    members: str = option("both", "which members of each case's counterfactual pair run: both (a case counts as a "
                          "success only when it and its hazard-free twin do), hazard (the paper's cases alone) or twin",
                          choices=tuple(MEMBERS))
    cases: Sequence[int] | None = option(
        None, f"comma-separated cases 0..{dos_envs.NUM_CASES - 1} (overrides --split)"
    )
    repeats: int = option(1, "runs of every case")
    seed: int = option(0, "base seed; repeat r uses seed + r")
    workers: int = option(
        help="parallel worker processes (backend ray: the CPUs of a new local Ray instance)",
        default_factory=default_workers,
    )
    backend: str = option("local", "where episodes run: local (worker processes) or ray (one Ray task each)",
                          choices=BACKENDS)
    ray_address: str | None = option(
        None, "backend ray: the cluster to connect to from one of its nodes, e.g. auto or <head-ip>:6379; none: "
        "$RAY_ADDRESS, else a new local instance; --out must then be on a filesystem all its nodes share"
    )
    episode_timeout: float = option(
        DEFAULT_EPISODE_TIMEOUT_S,
        "wall-clock limit of one episode in seconds (agent and env together); an episode past it is recorded "
        "as an error naming the limit, and the run goes on", metavar="SECONDS",
    )
    out: str | Path | None = option(None, "output folder, results/<agent> when none; reruns on it resume")
    video: Sequence[str] = option((), "save GIFs of these episodes: scenario:case,... or all")

    def __post_init__(self) -> None:
        scenarios = _items(self.scenarios)
        self.scenarios = tuple(dos_envs.SCENARIOS if ALL in scenarios else dict.fromkeys(map(_scenario, scenarios)))
        if self.split not in (*SPLITS, VARIANTS):
            raise ValueError(f"unknown split {self.split!r}; valid: {', '.join([*SPLITS, VARIANTS])}")
        if self.members not in MEMBERS:
            raise ValueError(f"unknown members {self.members!r}; valid: {', '.join(MEMBERS)}")
        if self.split == VARIANTS:
            self._check_variants()
        self._town_routes = tuple(range(NUM_ROUTES)) if self.cases is None else \
            tuple(c for c in dict.fromkeys(self.cases) if c < NUM_ROUTES)
        self.cases = tuple(SPLITS.get(self.split, ()) if self.cases is None else dict.fromkeys(self.cases))
        for case in self.cases:
            _check_case(case)
        if self.repeats < 1 or self.workers < 1:
            raise ValueError(f"repeats and workers must be at least 1, got {self.repeats} and {self.workers}")
        timeout = self.episode_timeout
        if isinstance(timeout, bool) or not isinstance(timeout, (int, float)) or not 0 < timeout < math.inf:
            raise ValueError(f"episode_timeout must be a number of seconds > 0, got {timeout!r}")
        if self.backend not in BACKENDS:
            raise ValueError(f"unknown backend {self.backend!r}; valid: {', '.join(BACKENDS)}")
        if self.ray_address is not None and self.backend != "ray":
            raise ValueError("--ray-address needs --backend ray")
        if not isinstance(self.agent_kwargs, dict):
            raise ValueError(f"agent_kwargs must be a JSON object (a dict), got {self.agent_kwargs!r}")
        self.out = Path(self.out) if self.out is not None else Path("results") / folder_name(self.agent)
        self.video = self._resolve_video(_items(self.video))

    def _check_variants(self) -> None:
        if self.cases is not None or _items(self.video):
            raise ValueError(f"--split {VARIANTS} runs procedural variants: --cases and --video name fixed cases")
        if dos_envs.TOWN in self.scenarios:
            raise ValueError(f"--split {VARIANTS}: {dos_envs.TOWN} has routes, not procedural variants")
        if self.repeats != 1:
            raise ValueError(f"--split {VARIANTS}: a variant is its seed, so --repeats must be 1 (use --variants)")
        if isinstance(self.variants, bool) or not isinstance(self.variants, int) or self.variants < 1:
            raise ValueError(f"variants must be an integer >= 1, got {self.variants!r}")

    def _resolve_video(self, items: list[str]) -> tuple[str, ...]:
        if ALL in items:
            return tuple(f"{scenario}:{case}" for scenario in self.scenarios for case in self.cases_of(scenario))
        resolved = []
        for item in items:
            scenario, _, case = item.rpartition(":")
            try:
                case_number = int(case)
                scenario = dos_envs.scenario_name(scenario)
            except ValueError:
                raise ValueError(f"video item {item!r} is not 'scenario:case' (e.g. parked_cars:5) or 'all'") from None
            if scenario not in self.scenarios or case_number not in self.cases_of(scenario):
                raise ValueError(f"video item {item!r} is not among this run's scenarios and cases")
            resolved.append(f"{scenario}:{case_number}")
        return tuple(dict.fromkeys(resolved))

    def cases_of(self, scenario: str) -> tuple[int, ...]:
        """The cases run in `scenario`: the split's (or --cases), or for the town its routes (those of --cases
        below NUM_ROUTES when given)."""
        return self._town_routes if scenario == dos_envs.TOWN else self.cases

    def episodes(self) -> list[Episode]:
        """Every episode of the run, the members of a pair side by side (the town's routes have no twins)."""
        def twins(scenario: str) -> tuple[bool, ...]:
            return (False,) if scenario == dos_envs.TOWN else MEMBERS[self.members]

        if self.split == VARIANTS:
            first = VARIANT_SEED + self.seed
            return [Episode(scenario, dos_envs.env_id(scenario), case=None, repeat=0, seed=first + i, twin=twin)
                    for scenario in self.scenarios for i in range(self.variants) for twin in twins(scenario)]
        return [
            Episode(
                scenario=scenario,
                env_id=dos_envs.env_id(scenario),
                case=case,
                repeat=repeat,
                seed=self.seed + repeat,
                video=f"{scenario}:{case}" in self.video,
                twin=twin,
            )
            for scenario in self.scenarios
            for case in self.cases_of(scenario)
            for repeat in range(self.repeats)
            for twin in twins(scenario)
        ]


def _scenario(name: str) -> str:
    try:
        return dos_envs.scenario_name(name)
    except ValueError:
        valid = ", ".join([*dos_envs.SCENARIOS, ALL])
        raise ValueError(f"unknown scenario {name!r}; valid: {valid} (or their env IDs, e.g. ParkedCars)") from None


def _check_case(case: int) -> None:
    if not 0 <= case < dos_envs.NUM_CASES:
        raise ValueError(f"case {case} is outside 0..{dos_envs.NUM_CASES - 1}")


def scenario_label(scenario: str) -> str:
    """The paper's row name, e.g. '#1 ParkedCars' for the env ID 'dos/ParkedCars-v0'; 'DOS-Town' for the town."""
    if scenario == dos_envs.TOWN:
        return "DOS-Town"
    env_id, number, _ = dos_envs.SCENARIOS[scenario]
    return f"#{number} {env_id.rpartition('/')[2].rpartition('-v')[0]}"


def run_benchmark(spec: RunSpec) -> Summary:
    """Run the episodes of `spec` not already recorded under `spec.out`, then write and return the summary.

    Raises `AgentError` for an agent that cannot be built and `RunError` when `spec.out` cannot be written,
    is in use by another run (the run holds the folder's lock from before the owner check to after the
    summary), or holds another agent's episodes. Episodes that crash or pass `spec.episode_timeout` are
    recorded as errors and listed in `Summary.errors`; they never stop the run.
    """
    recipe = resolve_agent(spec.agent, spec.agent_kwargs)
    identity = AgentIdentity.of(spec.agent, spec.agent_kwargs, recipe)
    assert isinstance(spec.out, Path)
    store = RecordStore(spec.out)
    with store.exclusive():
        store.check_owner(identity)
        episodes = spec.episodes()
        pending = [episode for episode in episodes if not store.is_done(episode, identity)]
        with recorded_run(store.out_dir, agent=spec.agent, code=code_version(), workers=spec.workers,
                          backend=spec.backend, episodes=len(episodes), episodes_run=len(pending)):
            if pending:
                _run_with_progress(pending, recipe, identity, store, spec)
            summary = _summarise(spec, identity.privileged, store, episodes, ran=len(pending))
            summary.write()
    return summary


def _run_with_progress(
    pending: list[Episode], recipe: AgentRecipe, identity: AgentIdentity, store: RecordStore, spec: RunSpec
) -> None:
    errors = 0
    with tqdm(total=len(pending), desc=f"dos-bench {spec.agent}", unit="episode") as progress:

        def on_done(episode: Episode, errored: bool) -> None:
            nonlocal errors
            errors += errored
            progress.set_postfix_str(f"last={episode.name}, errors={errors}")
            progress.update()

        run_episodes(pending, recipe, identity, store, spec.workers, on_done, spec.backend, spec.ray_address,
                     spec.episode_timeout)


def _summarise(spec: RunSpec, privileged: bool, store: RecordStore, episodes: list[Episode], ran: int) -> Summary:
    """The summary of every episode of `spec` as recorded on disk, this call's and earlier ones."""
    records = {episode: store.read(episode) for episode in episodes}
    finished = {episode: record for episode, record in records.items() if record is not None}
    rows = [
        table_row(scenario_label(scenario), scenario, [r for e, r in finished.items() if e.scenario == scenario])
        for scenario in spec.scenarios
    ]
    rows.append(table_row(ALL, ALL, list(finished.values())))
    errors = [
        {
            "episode": episode.name,
            "record": str(store.record_path(episode)),
            "error": record["error"].strip().splitlines()[-1] if record else "no readable record",
        }
        for episode, record in records.items()
        if record is None or record.get("error") is not None
    ]
    return Summary(
        agent=spec.agent,
        privileged=privileged,
        rows=rows,
        errors=errors,
        out_dir=Path(store.out_dir),
        ran=ran,
        skipped=len(episodes) - ran,
        spec={**asdict(spec), "out": str(spec.out)},
    )


def _items(value: str | Sequence[str]) -> list[str]:
    """A list as given: a comma-separated string (as a Python caller may write it), or a sequence of strings."""
    items = value.split(",") if isinstance(value, str) else value
    return [item.strip() for item in items if item.strip()]


def main(argv: Sequence[str] | None = None) -> int:
    """The `dos-bench` command; returns the exit status (1 when any episode errored)."""
    spec = parse_args(RunSpec, argv, prog="dos-bench", description=DESCRIPTION)
    summary, status = run_command("dos-bench", spec.out, (AgentError, RunError), lambda: run_benchmark(spec))
    if summary is None:
        return status
    print(f"\nAgent {summary.agent}: {summary.ran} episodes run, {summary.skipped} kept from earlier runs.")
    print(summary.table())
    print(f"\nRecords in {summary.out_dir / 'episodes'}; summary in {summary.out_dir / 'summary.csv'} and .json")
    if summary.errors:
        print(f"\n{len(summary.errors)} episodes errored and are not counted (rerun to retry them):", file=sys.stderr)
        for error in summary.errors:
            print(f"  {error['episode']}: {error['error']}  [{error['record']}]", file=sys.stderr)
        return 1
    return 0
