"""DOS environment speed: simulated seconds per wall-clock (and CPU) second on one core.

Run: `python diagnostics/env_speed.py [--cases 5 6 7 8 9] [--repeats 1] [--sensor-cases 5,6] [--sections 1 2 3 4]`
(a list takes spaces or commas).

1. Sensors off, each scenario driven by the PrivilegedExpert (it needs no sensors), next to stock highway-env
   `intersection-v1` with random actions (sim time = steps / policy_frequency). "env" rates count only the time
   spent in reset()/step(); "+expert" adds the expert's planning.
2. Sensors on (the paper rig, default config), same expert, plus milliseconds per step of each sensor alone
   (a one-sensor SensorSuite replayed on scenes recorded from the episodes, as diagnostics/sensor_speed.py does)
   and of the full suite's `observe_with_visibility` as called by the env.

3. Per observation type (`observation: {"type": ...}`, sensors rendered only for "sensors"): the same expert
   episodes, env-only sim-s per second on one core; and vectorised steps per second of
   `gym.make_vec(..., vectorization_mode="async")` with `--vec-workers` worker processes, driven by a
   route-following pursuit on the observation's own target point.

4. DOS-Town (`dos/Town-v0`): the expert on `--town-routes` (whole routes, sensors off; and the first
   `--town-sensor-steps` steps with the paper rig), next to section 1's DOS median per step when section 1
   ran: the town may cost at most TARGET_TOWN_SLOWDOWN times a DOS step.

Everything runs in this one process (section 3's vector envs aside) with BLAS/OpenMP pinned to one thread. On a shared machine wall-clock
rates are noisy; CPU-time (time.process_time) rates are less sensitive to load.
"""
from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "NUMEXPR_NUM_THREADS",
             "VECLIB_MAXIMUM_THREADS", "BLIS_NUM_THREADS"):
    os.environ[_var] = "1"  # before numpy is imported

import sys  # noqa: E402
import time  # noqa: E402
import warnings  # noqa: E402
from dataclasses import dataclass  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # run from a checkout without installing

import gymnasium as gym  # noqa: E402

import dos_envs  # noqa: E402
from dos_envs.plumbing.cli import option, parse_args  # noqa: E402
from dos_envs.contract import EGO_LENGTH, MAX_STEERING  # noqa: E402
from dos_envs.sensors import SENSOR_NAMES, SensorSuite  # noqa: E402
from experts.expert import PrivilegedExpert  # noqa: E402

TARGET_OFF = 20.0  # sim-s/s, median over scenarios, sensors off
TARGET_RATIO = 3.0  # × intersection-v1, sensors off
TARGET_ON = 10.0  # sim-s/s, sensors on
TARGET_KINEMATICS = 60.0  # sim-s/s, kinematics observation (RL lives on env speed)
TARGET_TOWN_SLOWDOWN = 2.0  # a DOS-Town step (1.5 km route, its traffic) against the DOS median step, sensors off


@dataclass
class Options:
    """Time the DOS environments (the sections of this script's docstring)."""

    cases: list[int] = option(help="fixed cases, sensors off", default_factory=lambda: [5, 6, 7, 8, 9])
    sensor_cases: list[int] = option(help="fixed cases, sensors on", default_factory=lambda: [5, 6])
    repeats: int = option(1, "passes over the cases")
    intersection_steps: int = option(150, "random-action steps of intersection-v1 (1 sim-s each at its 1 Hz policy)")
    replay_scenes: int = option(30, "recorded scenes per scenario for the per-sensor breakdown")
    scenarios: list[str] = option(help="scenarios", default_factory=lambda: list(dos_envs.SCENARIOS))
    sections: list[int] = option(help="which of the sections run", default_factory=lambda: [1, 2, 3, 4])
    town_routes: list[int] = option(help="DOS-Town routes (5: 1.51 km), section 4", default_factory=lambda: [5])
    town_sensor_steps: int = option(300, "policy steps of a town route with every sensor on, section 4")
    vec_workers: int = option(2, "worker processes of the vectorised rate (section 3)")
    vec_steps: int = option(1500, "vector steps per observation type (each steps every worker's env)")


@dataclass
class Clock:
    """Accumulated simulated, wall and CPU seconds."""

    sim: float = 0.0
    wall: float = 0.0
    cpu: float = 0.0
    steps: int = 0

    def rate(self) -> tuple[float, float]:
        return self.sim / max(self.wall, 1e-12), self.sim / max(self.cpu, 1e-12)


class Timed:
    """Context manager adding its wall and CPU time to a Clock."""

    def __init__(self, clock: Clock):
        self.clock = clock

    def __enter__(self):
        self.w, self.c = time.perf_counter(), time.process_time()

    def __exit__(self, *exc):
        self.clock.wall += time.perf_counter() - self.w
        self.clock.cpu += time.process_time() - self.c


def run_expert(env_id: str, config: dict, cases: list[int], repeats: int, record: int = 0, max_steps: int | None = None):
    """Expert episodes (each cut after `max_steps` policy steps if given); returns (env clock, expert clock,
    episodes, successes, recorded scenes, sensor clock)."""
    env = gym.make(env_id, config=config)
    base = env.unwrapped
    sensor_clock = Clock()
    observe = base.sensors.observe_with_visibility

    def timed_observe(scene, roadmap):
        with Timed(sensor_clock):
            return observe(scene, roadmap)

    base.sensors.observe_with_visibility = timed_observe  # instance attribute: times the env's own calls
    expert = PrivilegedExpert()
    env_clock, expert_clock = Clock(), Clock()
    scenes, episodes, successes = [], 0, 0
    for _ in range(repeats):
        for case in cases:
            expert.reset()
            with Timed(env_clock):
                obs, info = env.reset(options={base.case_option: case})
            for step in range(1, (max_steps or 10**9) + 1):
                with Timed(expert_clock):
                    action = expert.act(obs, info)
                with Timed(env_clock):
                    obs, _, terminated, truncated, info = env.step(action)
                env_clock.steps += 1
                if record and env_clock.steps % 5 == 0 and len(scenes) < record:
                    scenes.append((info["privileged"].scene, base.roadmap))
                if terminated or truncated:
                    break
            env_clock.sim += info["time"]
            episodes += 1
            successes += bool("metrics" in info and info["metrics"]["success"])
    sensor_clock.steps = env_clock.steps + episodes  # one observation per step and per reset
    env.close()
    return env_clock, expert_clock, episodes, successes, scenes, sensor_clock


def run_intersection(steps: int) -> Clock:
    import highway_env  # noqa: F401, PLC0415  (registers intersection-v1)

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # "intersection-v1 is out of date"
        env = gym.make("intersection-v1")
    policy_hz = env.unwrapped.config["policy_frequency"]
    env.action_space.seed(0)
    clock = Clock()
    with Timed(clock):
        env.reset(seed=0)
    for _ in range(steps):
        action = env.action_space.sample()
        with Timed(clock):
            _, _, terminated, truncated, _ = env.step(action)
            if terminated or truncated:
                env.reset()
        clock.steps += 1
    clock.sim = clock.steps / policy_hz
    env.close()
    return clock


def sensor_breakdown(scenes: list) -> dict[str, float]:
    """Median CPU ms of one observation per single-sensor suite, plus the visibility-only query."""
    off = {name: {"enabled": False} for name in SENSOR_NAMES}
    suites = {name: SensorSuite({**off, name: {"enabled": True}}) for name in SENSOR_NAMES}
    out = {}
    for name, suite in suites.items():
        suite.observe(*scenes[0])  # warm-up
        cpu = []
        for scene, roadmap in scenes:
            c = time.process_time()
            suite.observe(scene, roadmap)
            cpu.append(time.process_time() - c)
        out[name] = 1e3 * float(np.median(cpu))
    full = SensorSuite()
    cpu = []
    for scene, _ in scenes:
        c = time.process_time()
        full.visible(scene)
        cpu.append(time.process_time() - c)
    out["visible()"] = 1e3 * float(np.median(cpu))
    return out


def observation_config(obs_type: str) -> dict:
    """Section 3's env config: the observation type; only the sensors type renders (the paper rig, off)."""
    return {"observation": {"type": obs_type}, "sensors": {"enabled": False}}


def pursuit(obs: dict) -> np.ndarray:
    """(n, 2) actions for a batch of observations: hold about 7 m/s, steer at the route's target point."""
    if "ego" in obs:
        from dos_envs.observations import EGO_FEATURE_NAMES, SCALES  # noqa: PLC0415

        ego = np.asarray(obs["ego"])
        speed = ego[:, EGO_FEATURE_NAMES.index("speed")] * SCALES["speed"]
        target = ego[:, [EGO_FEATURE_NAMES.index("target_x"), EGO_FEATURE_NAMES.index("target_y")]] * SCALES["target"]
    else:
        speed, target = np.asarray(obs["speed"])[:, 0], np.asarray(obs["target_point"])
    curvature = 2.0 * target[:, 1] / np.maximum((target**2).sum(1), 1.0)  # pure pursuit
    steer = np.arctan(curvature * EGO_LENGTH) / MAX_STEERING  # the wheel angle, as the action's fraction
    return np.stack([np.clip(7.0 - speed, -1, 1), np.clip(steer, -1, 1)], 1).astype(np.float32)


def run_vector(env_id: str, obs_type: str, workers: int, steps: int) -> float:
    """Vector steps x workers per wall second of an async vector env (after its start and first reset)."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        vec = gym.make_vec(env_id, num_envs=workers, vectorization_mode="async", config=observation_config(obs_type))
    obs, _ = vec.reset(seed=list(range(workers)))
    start = time.perf_counter()
    for _ in range(steps):
        obs, *_ = vec.step(pursuit(obs))
    rate = steps * workers / (time.perf_counter() - start)
    vec.close()
    return rate


def verdict(value: float, target: float) -> str:
    return "ok" if value >= target else "BELOW"


def main(argv=None) -> None:
    opt = parse_args(Options, argv, description=__doc__)
    ids = {name: dos_envs.SCENARIOS[name][0] for name in opt.scenarios}
    print(f"DOS env speed, one core (OMP_NUM_THREADS=1); load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} CPUs")
    print(f"options: {opt}")
    warm_up(ids)

    dos_step_ms = sensors_off(opt, ids) if 1 in opt.sections else None
    if 2 in opt.sections:
        sensors_on(opt, ids)
    if 3 in opt.sections:
        observation_types(opt, ids)
    if 4 in opt.sections:
        town(opt, dos_step_ms)


def warm_up(ids: dict[str, str]) -> None:
    """A few steps of every env type before any clock runs: the compiled kernels (design §4) load from their
    cache, or compile on a fresh install (several seconds), outside the figures."""
    for env_id in (*ids.values(), "dos/Town-v0"):
        for obs_type in ("sensors", "kinematics", "bev"):
            env = gym.make(env_id, config={"observation": {"type": obs_type}})
            env.reset(options={env.unwrapped.case_option: 5})
            for _ in range(3):
                env.step(np.zeros(2))
            env.close()


def sensors_off(opt: Options, ids: dict[str, str]) -> float:
    """Section 1; returns the DOS median wall milliseconds per env step (section 4 compares the town with it)."""
    inter = run_intersection(opt.intersection_steps)
    iw, ic = inter.rate()
    print(f"\n[1] sensors off, PrivilegedExpert, cases {opt.cases} x {opt.repeats}; sim-s per second (wall | cpu)")
    head = (f"  {'scenario':<18s}{'eps':>4s}{'SR':>5s}{'sim s':>7s}{'wall ms':>8s}   {'env wall':>8s}{'env cpu':>8s}"
            f"   {'+exp wall':>9s}{'+exp cpu':>9s}   {'x inter wall':>12s}{'x inter cpu':>12s}")
    print(head)
    rows_off, step_ms = {}, {}
    for name, env_id in ids.items():
        env_c, exp_c, eps, ok, _, _ = run_expert(env_id, {"sensors": {"enabled": False}}, opt.cases, opt.repeats)
        ew, ec = env_c.rate()
        both = Clock(env_c.sim, env_c.wall + exp_c.wall, env_c.cpu + exp_c.cpu)
        bw, bc = both.rate()
        rows_off[name] = (ew, ec)
        step_ms[name] = 1e3 * env_c.wall / env_c.steps
        print(f"  {name:<18s}{eps:>4d}{100 * ok / eps:>4.0f}%{env_c.sim:>7.1f}{1e3 * env_c.wall / env_c.steps:>8.2f}"
              f"   {ew:>8.1f}{ec:>8.1f}   {bw:>9.1f}{bc:>9.1f}   {ew / iw:>12.2f}{ec / ic:>12.2f}")
    print(f"  {'intersection-v1':<18s}{'':>4s}{'':>5s}{inter.sim:>7.1f}{1e3 * inter.wall / inter.steps:>8.2f}"
          f"   {iw:>8.1f}{ic:>8.1f}   {'(random actions, 1 Hz policy)':>30s}")
    med_w = float(np.median([r[0] for r in rows_off.values()]))
    med_c = float(np.median([r[1] for r in rows_off.values()]))
    print(f"  {'median (DOS)':<18s}{'':>24s}   {med_w:>8.1f}{med_c:>8.1f}   {'':>18s}   "
          f"{med_w / iw:>12.2f}{med_c / ic:>12.2f}")
    print(f"  target: median >= {TARGET_OFF:.0f} sim-s/s -> wall {verdict(med_w, TARGET_OFF)}, cpu {verdict(med_c, TARGET_OFF)};"
          f"  >= {TARGET_RATIO:.0f}x intersection-v1 -> wall {verdict(med_w / iw, TARGET_RATIO)}, "
          f"cpu {verdict(med_c / ic, TARGET_RATIO)}")
    return float(np.median(list(step_ms.values())))



def sensors_on(opt: Options, ids: dict[str, str]) -> None:
    print(f"\n[2] sensors on (default paper rig), PrivilegedExpert, cases {opt.sensor_cases} x {opt.repeats}")
    print(f"  {'scenario':<18s}{'eps':>4s}{'sim s':>7s}{'wall ms':>8s}   {'env wall':>8s}{'env cpu':>8s}"
          f"   {'suite ms (cpu)':>14s}{'share':>7s}")
    breakdowns, rows_on = {}, {}
    for name, env_id in ids.items():
        env_c, _, eps, _, scenes, sens_c = run_expert(env_id, {}, opt.sensor_cases, opt.repeats, record=opt.replay_scenes)
        ew, ec = env_c.rate()
        rows_on[name] = (ew, ec)
        suite_ms = 1e3 * sens_c.cpu / sens_c.steps
        print(f"  {name:<18s}{eps:>4d}{env_c.sim:>7.1f}{1e3 * env_c.wall / env_c.steps:>8.2f}   {ew:>8.1f}{ec:>8.1f}"
              f"   {suite_ms:>14.2f}{100 * sens_c.cpu / env_c.cpu:>6.0f}%")
        breakdowns[name] = sensor_breakdown(scenes)
    med_w = float(np.median([r[0] for r in rows_on.values()]))
    med_c = float(np.median([r[1] for r in rows_on.values()]))
    print(f"  {'median':<18s}{'':>19s}   {med_w:>8.1f}{med_c:>8.1f}")
    worst = min(rows_on.items(), key=lambda kv: kv[1][1])
    print(f"  target: >= {TARGET_ON:.0f} sim-s/s with sensors on -> median wall {verdict(med_w, TARGET_ON)}, "
          f"cpu {verdict(med_c, TARGET_ON)}; slowest scenario {worst[0]} cpu {worst[1][1]:.1f} "
          f"({verdict(worst[1][1], TARGET_ON)})")

    cols = [*SENSOR_NAMES, "visible()"]
    print(f"\n  per-sensor CPU ms per step (single-sensor suite on {opt.replay_scenes} recorded scenes, median)")
    print(f"  {'scenario':<18s}" + "".join(f"{c:>10s}" for c in cols) + f"{'sum':>10s}")
    for name, b in breakdowns.items():
        print(f"  {name:<18s}" + "".join(f"{b[c]:>10.2f}" for c in cols) + f"{sum(b[c] for c in SENSOR_NAMES):>10.2f}")




def observation_types(opt: Options, ids: dict[str, str]) -> None:
    from dos_envs.observations import OBSERVATION_TYPES  # noqa: PLC0415

    print(f"\n[3] observation types (sensors type: the sensors off), PrivilegedExpert, cases {opt.cases} x {opt.repeats};"
          f" env sim-s per second on one core (wall | cpu), and async vector env steps/s with {opt.vec_workers} workers")
    print(f"  {'type':<12s}" + "".join(f"{name[:14]:>16s}" for name in ids) + f"{'median':>14s}{f'vec x{opt.vec_workers}':>12s}")
    for obs_type in OBSERVATION_TYPES:
        rates = [run_expert(env_id, observation_config(obs_type), opt.cases, opt.repeats)[0].rate() for env_id in ids.values()]
        vec_rate = float(np.median([run_vector(env_id, obs_type, opt.vec_workers, opt.vec_steps // len(ids))
                                    for env_id in ids.values()]))
        med_w, med_c = (float(np.median([r[k] for r in rates])) for k in (0, 1))
        print(f"  {obs_type:<12s}" + "".join(f"{w:>8.1f} |{c:>6.1f}" for w, c in rates) + f"{med_w:>7.1f} |{med_c:>5.1f}"
              f"{vec_rate:>12.0f}")
        if obs_type == "kinematics":
            kin = (med_w, med_c)
    print(f"  target: kinematics median >= {TARGET_KINEMATICS:.0f} sim-s/s on one core -> wall {verdict(kin[0], TARGET_KINEMATICS)},"
          f" cpu {verdict(kin[1], TARGET_KINEMATICS)}")



def town(opt: Options, dos_step_ms: float | None) -> None:
    print(f"\n[4] DOS-Town, PrivilegedExpert, routes {opt.town_routes}; sim-s per second (wall | cpu)")
    print(f"  {'sensors':<18s}{'eps':>4s}{'SR':>5s}{'sim s':>7s}{'wall ms':>8s}   {'env wall':>8s}{'env cpu':>8s}   actors")
    env = gym.make(dos_envs.TOWN_ENV_ID, config={"sensors": {"enabled": False}})
    env.reset(options={"route": opt.town_routes[0]})
    actors = len(env.unwrapped.episode.world.actors.moving) + len(env.unwrapped.episode.world.actors.static)
    off_ms = None
    for label, config, steps in (("off", {"sensors": {"enabled": False}}, None), ("on (paper rig)", {}, opt.town_sensor_steps)):
        env_c, _, eps, ok, _, _ = run_expert(dos_envs.TOWN_ENV_ID, config, opt.town_routes, 1, max_steps=steps)
        ew, ec = env_c.rate()
        ms = 1e3 * env_c.wall / env_c.steps
        off_ms = ms if off_ms is None else off_ms
        sr = f"{100 * ok / eps:>4.0f}%" if steps is None else f"{'-':>5s}"
        print(f"  {label:<18s}{eps:>4d}{sr}{env_c.sim:>7.1f}{ms:>8.2f}   {ew:>8.1f}{ec:>8.1f}   {actors}")
    if dos_step_ms is None:
        print("  (run with section 1 for the town's slowdown against a DOS step)")
        return
    slowdown = off_ms / dos_step_ms
    print(f"  sensors off: {off_ms:.2f} ms per step against the DOS median {dos_step_ms:.2f} ms = {slowdown:.2f}x; target "
          f"<= {TARGET_TOWN_SLOWDOWN:.0f}x -> {'ok' if slowdown <= TARGET_TOWN_SLOWDOWN else 'MISSED'}")


if __name__ == "__main__":
    main()
