"""dos-collect: drive a demonstrator (the privileged expert by default) through DOS scenarios and write the
training dataset (design §6).

    dos-collect --scenarios all --episodes 100 --workers 8 --out data/        # procedural variants
    dos-collect --scenarios all --episodes 0 --cases train --case-repeats 20 --out data/   # train cases 0-4
    dos-collect --backend ray --workers 32 ...                                # same dataset, on Ray
    dos-collect stats --out data/                                             # dataset statistics
    dos-collect --expert experts.baselines:TrackingSocialAgent ...            # another demonstrator

Collecting is the command `run`, the default: `dos-collect [run] [options]`; `dos-collect stats` reads the
index only.

The demonstrator is any `module:Class` Agent; it is handed what its `privileged` declaration entitles it to,
while the labels are always the ground truth. ReasonNet's CPU recipe uses `tracking+social`, whose every
decision follows from what the sensors saw (README "Training ReasonNet").

Episodes are defined by their seeds: episode `number` of `scenario` gets its environment and noise seeds
from (--seed, scenario, source, number, repeat) alone, so the dataset does not depend on the number of
workers, the backend or the order episodes finish in. Each finished episode becomes one shard, written
atomically; rerunning the same command skips the shards that exist and continues, so a killed collection
resumed ends identical to an uninterrupted one (a resume re-hashes every shard and collects the corrupt
ones again, see `index.py`). Only the train-split cases (0-4) can be collected; the eval cases (5-24) are
refused.

Every argument is checked (`check_args`) before anything is written, and a refusal is one line on stderr
(exit status 2). The output folder is held exclusively while a collection runs (`exclusive_folder`), so a
second collector on it is refused, and the pool workers die with the collector, however it ends.

Noise: from time to time (--noise-rate per step) a burst of --noise-duration seconds adds a triangular
ramp to a random peak offset to the executed controls; the recorded `expert_action` stays the expert's
clean action, so the data shows recoveries labelled with the expert's intention (see `recorder.py`).
"""
from __future__ import annotations

import dataclasses
import importlib
import json
import math
import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from tqdm import tqdm

from dos_envs import EVAL_CASES, SCENARIOS, TOWN, TRAIN_CASES, env_id, scenario_name, scenario_number
from dos_envs.plumbing.parallel import BACKENDS, imap_unordered
from dos_envs.plumbing.process import FolderError, exclusive_folder, run_command
from dos_envs.rollout import Step, rollout
from dos_envs.plumbing.cli import json_object, option, parse_command
from experts.dataset.index import SHARD_DIR, append_entry, read_index, reconcile, summarize
from experts.dataset.recorder import EpisodeRecorder
from experts.dataset.shard import SHARD_SUFFIX, remove_stale_tmp, write_shard
from experts.dataset.stats import StatsArgs, dataset_stats, format_stats

FORMAT_VERSION = 3  # 2: BEV heading as sin/cos (8 channels), occupancy_hidden; 3: bev_map_visible
SETTINGS_NAME = "dataset.json"
SOURCES = ("procedural", "case")


@dataclass
class Args:
    """Collect a demonstrator's driving (with recovery noise) into per-episode shards."""

    out: str = option("data", "dataset root (shards/, index.jsonl, dataset.json)")
    scenarios: str = option("all", f"'all' or a comma list of {', '.join(SCENARIOS)} (or env IDs: ParkedCars, "
                                   f"dos/ParkedCars-v0), or {TOWN} (procedural DOS-Town routes)")
    episodes: int = option(10, "procedural episodes per scenario (0 or more)")
    cases: str = option("", "'train' (cases 0-4) or a comma list of train cases")
    case_repeats: int = option(1, "episodes per train case (each with its own noise)")
    twins: bool = option(False, "also collect each episode's counterfactual twin: the same scene, seed and noise "
                                "without the hazard, so that frames alike before the occlusion carry different actions "
                                "after it")
    seed: int = option(0, "base seed all episode seeds derive from")
    workers: int = option(1, "parallel episode workers")
    backend: str = option("local", f"one of {BACKENDS}")
    ray_address: str | None = option(None, "Ray cluster address (none: a new local instance)")
    noise_rate: float = option(0.01, "probability per step that a noise burst starts, in [0, 1]")
    noise_duration: float = option(1.5, "longest noise burst (s)")
    noise_steer: float = option(0.4, "std of a burst's peak steering offset")
    noise_accel: float = option(0.4, "std of a burst's peak acceleration offset")
    record_visibility: bool = option(True, "store each actor's visible-to-ego flag (info['privileged']['visible'], "
                                           "one ray cast per frame)")
    max_steps: int = option(1000, "safety cap on steps per episode")
    env_config: str = option("{}", "JSON merged into every environment config")
    sensors_from: str = option("", "a train config (YAML) whose sensor rig decides what the demonstrator sees: its "
                                   "`sensors`, all off (only their visibility flags are cast), go into --env-config")
    env_factory: str = option("experts.dataset.collect:make_dos_env", "module:function(scenario, config) -> env")
    expert: str = option("experts.expert:PrivilegedExpert",
                         "module:Class of the demonstrator (an Agent; the privileged expert by default)")


# The settings that change what an episode contains; a dataset root holds one setting (dataset.json).
CONTENT_SETTINGS = ("seed", "noise_rate", "noise_duration", "noise_steer", "noise_accel", "record_visibility",
                    "max_steps", "env_config", "env_factory", "expert")


@dataclass(frozen=True)
class EpisodeSpec:
    """One episode: a procedural variant `number` of `scenario`, or `repeat` of train case `number`; its
    counterfactual twin (no hazard) when `twin`, with the original's seeds."""

    scenario: str
    source: str
    number: int
    repeat: int = 0
    twin: bool = False

    @property
    def name(self) -> str:
        tag = f"p{self.number:06d}" if self.source == "procedural" else f"c{self.number:02d}-r{self.repeat:04d}"
        return f"{self.scenario}-{tag}{'-twin' if self.twin else ''}"

    @property
    def relpath(self) -> str:
        return f"{SHARD_DIR}/{self.scenario}/{self.name}{SHARD_SUFFIX}"

    def seeds(self, base_seed: int) -> tuple[int, int]:
        """(environment seed, noise seed), a function of the spec and the base seed only."""
        entropy = [base_seed, scenario_number(self.scenario), SOURCES.index(self.source), self.number, self.repeat]
        env_seed, noise_seed = np.random.SeedSequence(entropy).generate_state(2)
        return int(env_seed >> 1), int(noise_seed)


@dataclass(frozen=True)
class Job:
    spec: EpisodeSpec
    settings: dict[str, Any]
    root: str


def make_dos_env(scenario: str, config: dict[str, Any]):
    import gymnasium as gym

    return gym.make(env_id(scenario), config=config)


class ArgumentError(ValueError):
    """Arguments that cannot make a collection; the message is the one line `dos-collect` prints."""


def load_object(path: str) -> Any:
    module, _, attr = path.partition(":")
    return getattr(importlib.import_module(module), attr)


def parse_cases(text: str) -> list[int]:
    if not text:
        return []
    try:
        cases = list(TRAIN_CASES) if text == "train" else [int(c) for c in text.split(",")]
    except ValueError:
        raise ArgumentError(f"--cases must be 'train' or a comma list of train cases {list(TRAIN_CASES)}, "
                            f"got {text!r}") from None
    bad = [c for c in cases if c not in TRAIN_CASES]
    if bad:
        kind = "eval-split" if all(c in EVAL_CASES for c in bad) else "unknown"
        raise ArgumentError(f"cases {bad} are {kind} cases; only the train split {list(TRAIN_CASES)} may be collected")
    return cases


def episode_specs(args: Args) -> list[EpisodeSpec]:
    try:
        names = list(SCENARIOS) if args.scenarios == "all" else [scenario_name(n) for n in args.scenarios.split(",")]
    except ValueError as err:
        raise ArgumentError(f"--scenarios: {err}") from None
    cases = parse_cases(args.cases)
    if cases and TOWN in names:  # its fixed routes are all the benchmark's
        raise ArgumentError("--cases: DOS-Town's fixed routes are its evaluation routes; collect procedural town "
                            "routes (--episodes, through the training towns) instead")
    specs = [EpisodeSpec(n, "procedural", i) for n in names for i in range(args.episodes)]
    specs += [EpisodeSpec(n, "case", c, r) for n in names for c in cases for r in range(args.case_repeats)]
    if args.twins:
        if TOWN in names:
            raise ArgumentError("--twins: DOS-Town's routes have no counterfactual twins")
        specs += [dataclasses.replace(spec, twin=True) for spec in specs]
    return specs


class ControlNoise:
    """Noise bursts on the executed action: a triangular ramp up to a random peak offset and back down.

    Called with the clean action, it returns the executed one; `active` says whether the last call added noise."""

    def __init__(self, rng: np.random.Generator, rate: float, max_steps: int, std: tuple[float, float]):
        self.rng, self.rate, self.max_steps, self.std = rng, rate, max_steps, np.asarray(std)
        self.profile = np.zeros((0, 2))
        self.active = False

    def __call__(self, action: np.ndarray) -> np.ndarray:
        if len(self.profile) == 0 and self.max_steps >= 2 and self.rng.random() < self.rate:
            steps = int(self.rng.integers(2, self.max_steps + 1))
            ramp = 1.0 - np.abs(np.linspace(-1.0, 1.0, steps + 2)[1:-1])
            self.profile = ramp[:, None] * self.rng.normal(0.0, self.std)
        self.active = len(self.profile) > 0
        if not self.active:
            return np.asarray(action, dtype=np.float32)
        offset, self.profile = self.profile[0], self.profile[1:]
        return np.clip(action + offset, -1.0, 1.0).astype(np.float32)


def run_episode(job: Job) -> dict[str, Any]:
    """Drive one episode, write its shard atomically, return its index entry (runs in a worker).

    The expert is handed what its `privileged` declaration entitles it to (`dos_envs.rollout`); the recorder
    reads the env's full info, since the labels are ground truth whatever the expert saw."""
    spec, s = job.spec, job.settings
    env_seed, noise_seed = spec.seeds(s["seed"])
    expert_cls = load_object(s["expert"])
    env_config = {**getattr(expert_cls, "env_config", {}), **json.loads(s["env_config"])}
    env = load_object(s["env_factory"])(spec.scenario, env_config)
    frame_rate = float(getattr(env.unwrapped, "config", {}).get("policy_frequency", 10))
    noise = ControlNoise(np.random.default_rng(noise_seed), s["noise_rate"],
                         int(round(s["noise_duration"] * frame_rate)), (s["noise_accel"], s["noise_steer"]))
    recorder = EpisodeRecorder(frame_rate, s["record_visibility"])

    def record(step: Step) -> None:
        recorder.add(step.info["privileged"], step.action, step.executed, noise.active)

    result = rollout(env, expert_cls(), case=spec.number if spec.source == "case" else None, seed=env_seed,
                     twin=spec.twin, max_steps=s["max_steps"], control=noise, on_step=record)
    arrays = recorder.finish(env.unwrapped.roadmap)
    env.close()
    meta = {**dataclasses.asdict(spec), "name": spec.name, "case": spec.number if spec.source == "case" else None,
            "seed": env_seed, "noise_seed": noise_seed, "frame_rate": frame_rate, "terminated": result.terminated,
            "format_version": FORMAT_VERSION, "settings": s, "metrics": _jsonable(result.info.get("metrics"))}
    path = Path(job.root) / spec.relpath
    sha = write_shard(path, arrays, meta)
    return summarize(meta, arrays, spec.relpath, sha, path.stat().st_size)


def _jsonable(value: Any) -> Any:
    try:
        return json.loads(json.dumps(value, default=float))
    except (TypeError, ValueError):
        return None


def check_settings(root: Path, settings: dict[str, Any]) -> None:
    """Record the content settings in a new root; refuse to extend a root collected with other settings."""
    path = root / SETTINGS_NAME
    if path.exists():
        stored = json.loads(path.read_text())
        if stored != settings:
            diff = {k: (stored.get(k), settings.get(k)) for k in settings if stored.get(k) != settings.get(k)}
            raise ArgumentError(f"{root} holds a dataset collected with other settings (stored, asked): {diff}")
    else:
        path.write_text(json.dumps(settings, indent=1, sort_keys=True) + "\n")


def check_args(args: Args) -> list[EpisodeSpec]:
    """Check every argument (nothing is written); returns the episodes asked. Raises ArgumentError."""

    def number(name: str, low: float, high: float = math.inf, integer: bool = False) -> None:
        value = getattr(args, name)
        kind = int if integer else (int, float)
        if isinstance(value, bool) or not isinstance(value, kind) or not (math.isfinite(value) and low <= value <= high):
            allowed = f"an integer >= {low}" if integer else (f"a number in [{low}, {high}]" if high < math.inf
                                                              else f"a number >= {low}")
            raise ArgumentError(f"--{name.replace('_', '-')} must be {allowed}, got {value!r}")

    number("episodes", 0, integer=True)
    number("case_repeats", 1, integer=True)
    number("workers", 1, integer=True)
    number("max_steps", 1, integer=True)
    number("noise_rate", 0.0, 1.0)
    for name in ("noise_duration", "noise_steer", "noise_accel"):
        number(name, 0.0)
    if args.backend not in BACKENDS:
        raise ArgumentError(f"--backend must be one of {', '.join(BACKENDS)}, got {args.backend!r}")
    if args.ray_address is not None and args.backend != "ray":
        raise ArgumentError("--ray-address needs --backend ray")
    try:
        env_config = json_object(args.env_config, "--env-config")
    except ValueError as err:
        raise ArgumentError(str(err)) from None
    if args.sensors_from:
        env_config["sensors"] = {"enabled": False, **train_config_sensors(args.sensors_from)}
        args.env_config = json.dumps(env_config)  # what dataset.json records
    try:
        expert_cls = load_object(args.expert)
        load_object(args.env_factory)
    except (ImportError, AttributeError, ValueError) as err:
        raise ArgumentError(f"--expert or --env-factory cannot be loaded: {err}") from None
    if args.env_factory == Args.env_factory:  # the DOS envs: check the config with their schema now
        from dos_envs.envs.base import resolve_env_config  # noqa: PLC0415

        try:
            resolve_env_config({**getattr(expert_cls, "env_config", {}), **env_config})
        except ValueError as err:
            raise ArgumentError(f"--env-config: {err}") from None
    return episode_specs(args)


def train_config_sensors(path: str) -> dict[str, Any]:
    """The `sensors` of the train config at `path` (ArgumentError naming the file when it has none)."""
    import yaml  # noqa: PLC0415

    try:
        sensors = (yaml.safe_load(Path(path).read_text()) or {}).get("sensors")
    except (OSError, yaml.YAMLError) as err:
        raise ArgumentError(f"--sensors-from: cannot read {path}: {err}") from None
    if not isinstance(sensors, dict):
        raise ArgumentError(f"--sensors-from: {path} has no `sensors` section (a stage-1 train config has one)")
    return sensors


def collect(args: Args) -> dict[str, dict[str, Any]]:
    """Collect every episode of `args` not yet in `args.out`; returns the final index (name -> entry).

    Raises ArgumentError (nothing written) for bad arguments, FolderError when the output folder cannot be
    written or another collection holds it."""
    specs = check_args(args)
    with exclusive_folder(args.out) as root:
        return _collect(args, root, specs)


def _collect(args: Args, root: Path, specs: list[EpisodeSpec]) -> dict[str, dict[str, Any]]:
    settings = {k: getattr(args, k) for k in CONTENT_SETTINGS} | {"format_version": FORMAT_VERSION}
    check_settings(root, settings)
    remove_stale_tmp(root)
    done = reconcile(root)
    todo = [Job(spec, settings, str(root)) for spec in specs if spec.name not in done]
    print(f"{len(specs)} episodes asked, {len(specs) - len(todo)} already in {root}, collecting {len(todo)} "
          f"with {args.workers} worker(s) on {args.backend}", file=sys.stderr)
    frames, start = 0, time.perf_counter()
    with tqdm(total=len(todo), unit="ep", dynamic_ncols=True) as bar:
        for entry in imap_unordered(run_episode, todo, args.backend, args.workers, args.ray_address):
            append_entry(root, entry)
            frames += entry["frames"]
            bar.set_postfix(frames=frames, fps=f"{frames / (time.perf_counter() - start):.1f}")
            bar.update()
    return reconcile(root, verify=False)  # the new shards were hashed as they were written


def main(argv: Sequence[str] | None = None) -> int:
    """The `dos-collect` command; returns the exit status (2: refused, 130: interrupted, rerun to resume)."""
    command, args = parse_command({"run": Args, "stats": StatsArgs}, argv, prog="dos-collect",
                                  description=__doc__.split("\n\n")[1], default="run")
    if command == "stats":
        print(format_stats(dataset_stats(read_index(args.out))))
        return 0
    return run_command("dos-collect", args.out, (ArgumentError, FolderError), lambda: collect(args))[1]


if __name__ == "__main__":
    sys.exit(main())
