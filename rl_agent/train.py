"""`dos-rl`: train a stable-baselines3 agent on the procedural variants of DOS scenarios, then benchmark it.

    dos-rl                                                    # PPO, kinematics observation, all four scenarios
    dos-rl --observation bev --timesteps 2000000 --out runs/ppo_bev
    dos-rl --scenarios ParkedCars,LeftTurn --reward '{"progress": 0.5}'

Each training episode is the procedural variant of a random seed in a random chosen scenario (never one of
the 25 fixed cases, which stay for evaluation); the env ends an episode at a collision
(`collision_terminates`), so a crash costs the rest of the route's reward. Outputs in `--out`:

- `tb/`: TensorBoard logs (SB3's losses, plus `dos/` episode metrics: DS, RC, SR, reward per scenario);
- `learning_curve.csv` and `learning_curve.png`: episode return and DS against environment steps;
- `checkpoints/`: the model every `--checkpoint-every` steps; a rerun on the same `--out` resumes from the
  newest one (the step count goes on), so an interrupted run loses at most that many steps;
- `last.zip`, the model at the end of training, and `model.zip` + `model.json` (the env config the model
  observes with, the training budget), which `dos-bench --agent sb3:<out>/model.zip` reads. With `--select
  train` (the default) `model.zip` is the checkpoint with the best DS over the train cases 0-4 (`dos-bench
  --split train`, into `select/`, as SB3's EvalCallback keeps its best model; the eval cases never choose
  it); then `dos-bench` on the eval split, into `bench/<model>-<hash>/`.
"""
from __future__ import annotations

import csv
import hashlib
import json
import os
import shutil
import time
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

from dos_envs.plumbing.cli import json_object, option, parse_args

ALGORITHMS = ("PPO", "A2C", "SAC", "TD3")


@dataclass
class Args:
    """Train a stable-baselines3 agent on DOS's procedural variants and benchmark it on the eval split."""

    scenarios: str = option("all", "comma-separated scenarios or env IDs, or all")
    observation: str = option("kinematics", "observation type: kinematics, bev or sensors")
    reward: str = option("{}", "JSON object of reward weights over the defaults (dos_envs.scoring.rewards)")
    env_config: str = option("{}", "JSON object of further env config overrides")
    algorithm: str = option("PPO", f"one of {', '.join(ALGORITHMS)}")
    timesteps: int = option(600_000, "environment steps to train for in all")
    envs: int = option(2, "parallel envs (worker processes with --vec subproc)")
    vec: str = option("subproc", "subproc (one process per env) or dummy (in process)")
    seed: int = option(0, "seed of the model and of the procedural variants")
    learning_rate: float = option(3e-4, "optimizer step size")
    n_steps: int = option(1024, "PPO/A2C: steps per env between updates")
    batch_size: int = option(256, "PPO/SAC/TD3 minibatch size")
    net: str = option("256,256", "hidden layer sizes of the policy and value MLPs")
    threads: int = option(1, "torch threads of the learner process")
    checkpoint_every: int = option(50_000, "steps between checkpoints")
    out: str = option("runs/ppo_kinematics", "output folder; a rerun resumes in it")
    select: str = option("train", "the model kept: train (the checkpoint with the best DS on the train cases 0-4) "
                                  "or last")
    eval_workers: int = option(2, "dos-bench workers for the selection and the final evaluation (0: skip both, "
                                  "keep the last model)")


def observe_config(args: Args) -> dict[str, Any]:
    """The env config the model observes with, in training and in the benchmark: its observation type (for
    the kinematics and BEV types no image is rendered; the paper rig's rays decide what is seen)."""
    config: dict[str, Any] = {"observation": {"type": args.observation}}
    if args.observation != "sensors":
        config["sensors"] = {"enabled": False}
    return config


def training_config(args: Args) -> dict[str, Any]:
    """`observe_config` plus the reward weights, the end of an episode at a collision (the benchmark goes
    on after one), and the user's overrides."""
    return {**observe_config(args), "reward": _json(args.reward, "--reward"), "collision_terminates": True,
            **_json(args.env_config, "--env-config")}


class ScenarioMix(gym.Env):
    """One env per chosen scenario; every reset picks one at random and its procedural variant of a random
    seed. All scenarios share the observation and action spaces of the chosen observation type."""

    metadata = {"render_modes": []}
    # what the learner reads of a step's info; the rest (the ground-truth view) would only cost pickling
    INFO_KEYS = ("metrics", "reward_terms")

    def __init__(self, env_ids: list[str], config: dict[str, Any]) -> None:
        self.envs = [gym.make(env_id, config=config).unwrapped for env_id in env_ids]
        self.env_ids = env_ids
        self.observation_space = self.envs[0].observation_space
        self.action_space = self.envs[0].action_space
        self.current = self.envs[0]

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        self.current = self.envs[int(self.np_random.integers(len(self.envs)))]
        obs, info = self.current.reset(seed=int(self.np_random.integers(2**31)), options=options)
        return obs, {k: info[k] for k in self.INFO_KEYS if k in info}

    def step(self, action):
        obs, reward, terminated, truncated, info = self.current.step(action)
        return obs, reward, terminated, truncated, {k: info[k] for k in self.INFO_KEYS if k in info}


def make_env(env_ids: list[str], config: dict[str, Any], rank: int, seed: int):
    def build() -> gym.Env:
        env = ScenarioMix(env_ids, config)
        env.reset(seed=seed + 1000 * rank)
        return env
    return build


def scenario_ids(text: str) -> list[str]:
    import dos_envs
    from dos_envs.benchmark.runner import RunSpec

    return [dos_envs.env_id(name) for name in RunSpec(scenarios=text, workers=1).scenarios]


def train(args: Args) -> Path:
    """Train (resuming from the newest checkpoint in `args.out`), save the model and its sidecar, return
    the model's path."""
    os.environ.setdefault("OMP_NUM_THREADS", "1")  # the env workers are numpy-only; keep them single-threaded
    import stable_baselines3
    import torch
    from stable_baselines3.common.callbacks import CallbackList, CheckpointCallback
    from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv, VecMonitor

    if args.algorithm not in ALGORITHMS:
        raise ValueError(f"--algorithm must be one of {', '.join(ALGORITHMS)}, got {args.algorithm!r}")
    if args.select not in ("train", "last"):
        raise ValueError(f"--select must be train or last, got {args.select!r}")
    if args.vec not in ("subproc", "dummy"):
        raise ValueError(f"--vec must be subproc or dummy, got {args.vec!r}")
    torch.set_num_threads(args.threads)
    out = Path(args.out)
    (out / "checkpoints").mkdir(parents=True, exist_ok=True)
    config = training_config(args)
    ids = scenario_ids(args.scenarios)
    gym.make(ids[0], config=config)  # a bad config fails here, naming its key, before any worker starts
    builders = [make_env(ids, config, rank, args.seed) for rank in range(args.envs)]
    vec = VecMonitor(SubprocVecEnv(builders) if args.vec == "subproc" else DummyVecEnv(builders),
                     info_keywords=())
    algorithm = getattr(stable_baselines3, args.algorithm)
    latest = newest_checkpoint(out / "checkpoints")
    if latest is not None:
        model = algorithm.load(latest, env=vec, device="cpu", tensorboard_log=str(out / "tb"))
        print(f"dos-rl: resuming from {latest} at step {model.num_timesteps}")
    else:
        net = [int(n) for n in args.net.split(",") if n.strip()]
        kwargs: dict[str, Any] = {"learning_rate": args.learning_rate, "seed": args.seed, "device": "cpu",
                                  "tensorboard_log": str(out / "tb"), "verbose": 0}
        if args.algorithm in ("PPO", "A2C"):
            kwargs["n_steps"] = args.n_steps
            kwargs["policy_kwargs"] = {"net_arch": {"pi": net, "vf": net}, "log_std_init": -0.5}
        else:
            kwargs["policy_kwargs"] = {"net_arch": net}
        if args.algorithm != "A2C":
            kwargs["batch_size"] = args.batch_size
        model = algorithm("MultiInputPolicy", vec, **kwargs)
    curve = LearningCurve(out / "learning_curve.csv", total=args.timesteps)
    checkpoints = CheckpointCallback(max(args.checkpoint_every // args.envs, 1), str(out / "checkpoints"), "model")
    remaining = args.timesteps - model.num_timesteps
    started = time.time()
    if remaining > 0:
        model.learn(remaining, callback=CallbackList([checkpoints, curve.callback()]), reset_num_timesteps=False,
                    tb_log_name="run", progress_bar=False)
    vec.close()
    model.save(out / "last.zip")
    wall = round(time.time() - started, 1)
    curve.plot(out / "learning_curve.png", title=f"{args.algorithm} on DOS ({args.observation}), {', '.join(ids)}")
    candidates = {"last": out / "last.zip"}
    if args.select == "train" and args.eval_workers > 0:
        candidates.update((p.stem, p) for p in newest_first(out / "checkpoints"))
    scores = select(candidates, observe_config(args), ids, args.eval_workers, out / "select") if len(candidates) > 1 else {}
    chosen = max(scores, key=scores.get) if scores else "last"
    path = out / "model.zip"
    shutil.copyfile(candidates[chosen], path)
    record = {"env_config": observe_config(args), "training_env_config": config, "scenarios": ids,
              "algorithm": args.algorithm, "trained_timesteps": int(model.num_timesteps), "chosen": chosen,
              "train_cases_ds": scores, "wall_s_this_run": wall, "args": asdict(args)}
    path.with_suffix(".json").write_text(json.dumps(record, indent=2) + "\n")
    return path


def select(candidates: dict[str, Path], env_config: dict[str, Any], scenarios: list[str], workers: int,
           out: Path) -> dict[str, float]:
    """DS over the train cases (0-4) of the trained scenarios of each candidate model, by dos-bench (resumable)."""
    from dos_envs.benchmark.runner import RunSpec, run_benchmark

    scores = {}
    for name, model in candidates.items():
        model.with_suffix(".json").write_text(json.dumps({"env_config": env_config}) + "\n")  # what SB3Agent reads
        summary = run_benchmark(RunSpec(agent=f"sb3:{model}", scenarios=scenarios, split="train", workers=workers,
                                        out=out / tag(model)))
        scores[name] = round(next(row.stats["DS"].mean for row in summary.rows if row.scenario == "all"), 2)
        print(f"dos-rl: {name}: DS {scores[name]:.1f} on the train cases", flush=True)
    return scores


def tag(model: Path) -> str:
    """A model file's name and content hash: the dos-bench folder of its results (records resume by folder, so
    a retrained model at the same path must not find its predecessor's)."""
    return f"{model.stem}-{hashlib.sha256(model.read_bytes()).hexdigest()[:10]}"


def newest_first(folder: Path) -> list[Path]:
    """The checkpoints, most steps first (CheckpointCallback names them model_<steps>_steps.zip)."""
    return [p for _, p in sorted(((int(p.stem.split("_")[1]), p) for p in folder.glob("model_*_steps.zip")), reverse=True)]


def newest_checkpoint(folder: Path) -> Path | None:
    found = newest_first(folder)
    return found[0] if found else None


class LearningCurve:
    """Finished episodes' return and metrics, appended to a CSV (it survives a resume) and to TensorBoard,
    with a progress line every ~1 % of the budget."""

    COLUMNS = ("timesteps", "wall_s", "scenario", "return", "length", "driving_score", "route_completion", "success")

    def __init__(self, path: Path, total: int) -> None:
        self.path, self.total = path, total
        if not path.exists():
            path.write_text(",".join(self.COLUMNS) + "\n")
        self.started = time.time()

    def callback(self):
        from stable_baselines3.common.callbacks import BaseCallback

        curve = self

        class _Callback(BaseCallback):
            def _on_training_start(self) -> None:
                self.window: list[tuple[float, float]] = []
                self.next_report = self.num_timesteps

            def _on_step(self) -> bool:
                rows = []
                for info in self.locals["infos"]:
                    if "episode" in info and "metrics" in info:
                        m = info["metrics"]
                        rows.append((self.num_timesteps, round(time.time() - curve.started, 1), m["scenario"],
                                     round(info["episode"]["r"], 3), info["episode"]["l"], round(m["driving_score"], 2),
                                     round(m["route_completion"], 2), int(m["success"])))
                        self.logger.record_mean("dos/driving_score", m["driving_score"])
                        self.logger.record_mean("dos/route_completion", m["route_completion"])
                        self.logger.record_mean("dos/success", float(m["success"]))
                        self.logger.record_mean(f"dos/{m['scenario']}/driving_score", m["driving_score"])
                        self.window = (self.window + [(info["episode"]["r"], m["driving_score"])])[-100:]
                if rows:
                    with curve.path.open("a", newline="") as f:
                        csv.writer(f).writerows(rows)
                if self.num_timesteps >= self.next_report and self.window:
                    ret, ds = np.mean(self.window, axis=0)
                    print(f"dos-rl: {self.num_timesteps}/{curve.total} steps ({100 * self.num_timesteps / curve.total:.0f} %), "
                          f"{time.time() - curve.started:.0f} s; last {len(self.window)} episodes: return {ret:.1f}, DS {ds:.1f}",
                          flush=True)
                    self.next_report = self.num_timesteps + max(curve.total // 100, 1)
                return True

        return _Callback()

    def plot(self, path: Path, title: str) -> None:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        with self.path.open() as f:
            rows = list(csv.DictReader(f))
        if not rows:
            return
        steps = np.array([float(r["timesteps"]) for r in rows])
        fig, axes = plt.subplots(1, 2, figsize=(10, 3.6))
        for ax, key, label in ((axes[0], "return", "episode return"), (axes[1], "driving_score", "driving score (DS)")):
            for scenario in sorted({r["scenario"] for r in rows}):
                pick = np.array([r["scenario"] == scenario for r in rows])
                values = np.array([float(r[key]) for r in rows])[pick]
                ax.plot(steps[pick], _smooth(values), label=scenario, lw=1.2)
            ax.set_xlabel("environment steps")
            ax.set_ylabel(label + " (moving mean of 50 episodes)")
            ax.grid(alpha=0.3)
        axes[1].legend(fontsize=8)
        fig.suptitle(title, fontsize=10)
        fig.tight_layout()
        fig.savefig(path, dpi=110)
        plt.close(fig)


def _smooth(values: np.ndarray, window: int = 50) -> np.ndarray:
    cumulative = np.cumsum(np.r_[0.0, values])
    lo = np.maximum(np.arange(1, len(values) + 1) - window, 0)
    return (cumulative[1:] - cumulative[lo]) / (np.arange(1, len(values) + 1) - lo)


def _json(text: str, flag: str) -> dict[str, Any]:
    try:
        return json_object(text, flag)
    except ValueError as err:
        raise SystemExit(f"dos-rl: {err}") from None


def evaluate(model: Path, scenarios: list[str], workers: int, out: Path) -> None:
    from dos_envs.benchmark.runner import RunSpec, run_benchmark

    summary = run_benchmark(RunSpec(agent=f"sb3:{model}", scenarios=scenarios, split="eval", workers=workers, out=out))
    print(summary.table())


def main(argv=None) -> int:
    args = parse_args(Args, argv, prog="dos-rl")
    try:
        model = train(args)
    except ValueError as err:
        raise SystemExit(f"dos-rl: {err}")
    print(f"dos-rl: saved {model} and {model.with_suffix('.json')}")
    if args.eval_workers > 0:
        evaluate(model, scenario_ids(args.scenarios), args.eval_workers, Path(args.out) / "bench" / tag(model))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
