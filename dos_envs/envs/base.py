"""`DOSEnv`: what the four scenarios share — config, cases, stepping, scoring, observation, rendering.

A scenario subclass only says how to sample its parameters (`sample_params`) and how to build the world
from them (`build`). Fixed benchmark cases and procedural variants come from the same sampler with
separate random streams, so they are the same family but never the same scene.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from dos_envs.contract import (COMMANDS, LIGHT_LABEL_RANGE, MAX_ACCELERATION, MAX_DECELERATION, MAX_STEERING,
                               NUM_CASES, STOP_SIGN_LABEL_RANGE, action_to_controls)
from dos_envs.observations import OBSERVATION_SCHEMA, make_observation
from dos_envs.plumbing.schema import Flag, Integer, Number, Positive, Section
from dos_envs.scoring.criteria import MinimumSpeed, StopSign, Tick, build_criteria
from dos_envs.scoring.metrics import Event, score_episode
from dos_envs.scoring.rewards import REWARD_SCHEMA, Reward, RewardStep
from dos_envs.sensors import SensorSuite
from dos_envs.sensors.config import SENSOR_NAMES, SENSOR_SCHEMA
from dos_envs.sensors.top_down import render_top_down
from dos_envs.simulation.path import Path
from dos_envs.simulation.scene import LightState
from dos_envs.simulation.world import World
from dos_envs.views import PrivilegedView

if TYPE_CHECKING:  # DOS-Town's events; the base class needs nothing of the town at run time
    from dos_envs.envs.town_scenarios import Instance


@dataclass
class Episode:
    """What a scenario builds for one episode: the world plus the route bookkeeping the env needs."""

    world: World
    free_speed: float  # the route's free-flow speed [m/s], sets the timeout and the expert's cruise speed
    # the route's junctions in order: (route s where the junction starts, the command given near it: "left",
    # "right" or "straight"); none on a plain street
    junctions: tuple[tuple[float, str], ...] = ()
    # the events placed along a long route; a DOS scenario is one event and lists none
    scenarios: tuple["Instance", ...] = ()


# The env config: every key's default, type and range (see dos_envs.plumbing.schema). Ranges are wide but
# physical: a zero or negative limit would end every episode at its first step, speeds beyond the
# observation space's 50 m/s could not be observed, and so on.
ENV_SCHEMA = Section({
    "simulation_frequency": Integer(20, 1, 1000),  # [Hz]
    "policy_frequency": Integer(10, 1, 1000),  # [Hz], the paper records at 10 Hz
    # the sensor rig (dos_envs.sensors.config.SENSOR_SCHEMA) and its master switch: {"enabled": False} turns all off
    "sensors": Section({"enabled": Flag(True), **SENSOR_SCHEMA.fields}),
    "max_acceleration": Positive(MAX_ACCELERATION, 50.0),  # [m/s^2] at action[0] = +1
    "max_deceleration": Positive(MAX_DECELERATION, 50.0),  # [m/s^2] at action[0] = -1
    "max_steering": Number(MAX_STEERING, 0.0, 1.5, open_low=True),  # [rad] front wheel angle at action[1] = ±1
    "max_speed": Positive(15.0, 50.0),  # [m/s] the ego's speed limiter (54 km/h, urban); the route's own limit is lower
    "collision_terminates": Flag(False),  # CARLA continues the route after a collision
    "blocked_speed": Positive(0.1, 5.0),  # [m/s] below this the ego counts as standing
    "blocked_time": Positive(25.0, 3600.0),  # [s] standing this long ends the route as blocked
    "timeout_factor": Positive(2.5, 100.0),  # route timeout = factor × free-flow time + 10 s
    "off_route_distance": Positive(3.0, 100.0),  # [m] lateral distance from the route counted as off-route driving
    "max_route_deviation": Positive(12.0, 1000.0),  # [m] beyond this the route ends ("far off route")
    "target_lookahead": Positive(15.0, 100.0),  # [m] the target point lies this far ahead along the route
    "command_distance": Positive(25.0, 1000.0),  # [m] the turn command is given this far before the junction
    # the minimum-speed rule (dos_envs.scoring.criteria.MinimumSpeed): segment length, the ratio of the reference pace
    # below which a segment is an infraction, how fast the reference pace rises after the ego was held, and
    # how long after a hold the ego may still take to go on [s]: a reaction time, too short to hide a deliberate wait
    "min_speed": Section({"segment": Positive(20.0, 10000.0), "ratio": Number(0.85, 0.0, 1.0),
                          "launch_accel": Positive(1.5, 20.0), "grace": Number(1.0, 0.0, 60.0)}),
    # the speed-limit rule (dos_envs.scoring.criteria.SpeedLimit): over the route's free-flow speed by more than
    # `tolerance` of it for `min_duration` seconds is a "speeding" infraction
    "speed_limit": Section({"tolerance": Number(0.1, 0.0, 10.0), "min_duration": Number(1.0, 0.0, 60.0)}),
    "render": Section({"size": Integer(480, 16, 4096), "meters": Positive(64.0, 10000.0)}),
    # what the agent observes (dos_envs.observations) and the training reward's weights (dos_envs.scoring.rewards)
    "observation": OBSERVATION_SCHEMA,
    "reward": REWARD_SCHEMA,
})


def resolve_env_config(config: dict | None) -> dict:
    """`config` merged into the defaults and checked (ValueError naming key, value and allowed range).

    `config["sensors"]` comes back as the full sensor config; its master switch `enabled: False` turns off
    every sensor the override does not itself enable."""
    resolved = ENV_SCHEMA.resolve(config)
    sim_hz, pol_hz = resolved["simulation_frequency"], resolved["policy_frequency"]
    if sim_hz % pol_hz:
        raise ValueError(f"config 'simulation_frequency' ({sim_hz}) must be a multiple of policy_frequency ({pol_hz})")
    sensors = resolved["sensors"]
    if not sensors.pop("enabled"):
        asked = (config or {}).get("sensors") or {}
        for name in SENSOR_NAMES:
            sensors[name]["enabled"] = bool(asked.get(name, {}).get("enabled", False))
    return resolved


class DOSEnv(gym.Env):
    """Base class of the DOS scenarios. Subclasses set `scenario`, `sample_params` and `build`."""

    metadata = {"render_modes": ["rgb_array"], "render_fps": 10}
    scenario: str = ""
    scenario_index: int = 0  # the paper's number (#1..#4), also seeds the case streams
    case_option: str = "case"  # the reset option that picks a fixed case (DOS-Town's are its routes)
    num_cases: int = NUM_CASES
    # [s] added to the timeout per junction on the route: a long route waits at some of its lights and signs
    junction_allowance_s: float = 0.0

    @classmethod
    def default_config(cls) -> dict:
        """The default config (the defaults of `ENV_SCHEMA`)."""
        return ENV_SCHEMA.defaults()

    def __init__(self, config: dict | None = None, render_mode: str | None = None):
        super().__init__()
        self.config = resolve_env_config(config)
        if render_mode not in (None, "rgb_array"):
            raise ValueError(f"render_mode must be None or 'rgb_array', got {render_mode!r}")
        self.render_mode = render_mode
        self.sensors = SensorSuite(self.config["sensors"])
        self.observer = make_observation(self.config["observation"], self.sensors.observation_space)
        self.observation_space = self.observer.space
        self.action_space = spaces.Box(-1.0, 1.0, (2,), np.float32)
        self.episode: Episode | None = None

    # -- cases ---------------------------------------------------------------------------------------
    def sample_params(self, rng: np.random.Generator, case: int | None) -> dict:
        raise NotImplementedError

    def build(self, params: dict) -> Episode:
        raise NotImplementedError

    def case_params(self, case: int) -> dict:
        """Parameters of fixed case `case` (0-24): a reserved random stream, stratified by the case index."""
        if isinstance(case, bool) or not isinstance(case, (int, np.integer)) or not 0 <= case < self.num_cases:
            split = " (0-4 train, 5-24 eval)" if self.num_cases == NUM_CASES else ""
            raise ValueError(f"{self.case_option} must be an integer in 0..{self.num_cases - 1}{split}, got {case!r}")
        return self.sample_params(np.random.default_rng([self.scenario_index, 0xCA5E, int(case)]), int(case))

    def procedural_params(self, seed: int) -> dict:
        """A procedural variant; resampled in the (measure-zero) event that it equals a fixed case."""
        fixed = {_params_key(self.case_params(k)) for k in range(self.num_cases)}
        rng = np.random.default_rng([self.scenario_index, 0x5EED, seed])
        while True:
            params = self.sample_params(rng, None)
            if _params_key(params) not in fixed:
                return params

    # -- gym API --------------------------------------------------------------------------------------
    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        if options is not None and not isinstance(options, dict):
            raise ValueError(f"reset options must be a dict such as {{'case': 5}} (or None), got {options!r}")
        options = dict(options or {})
        case = options.pop(self.case_option, None)
        twin = options.pop("twin", False)
        if options:
            raise ValueError(f"unknown reset option(s) {sorted(options)}; valid: [{self.case_option!r}, 'twin']")
        if not isinstance(twin, (bool, np.bool_)):
            raise ValueError(f"reset option 'twin' must be True or False, got {twin!r}")
        if case is not None:
            self.params = self.case_params(case)
        else:
            self.params = self.procedural_params(int(self.np_random.integers(2**31)) if seed is None else seed)
        self.case = None if case is None else int(case)  # a numpy integer would not serialise in the metrics
        self.twin = bool(twin)
        self.episode = self.build(self.params)
        world = self.episode.world
        if self.twin:
            remove_hazards(world)
        world.ego.MAX_SPEED = self.config["max_speed"]  # highway-env's Vehicle enforces it softly
        self.route: Path = world.route
        self.roadmap = world.layout.roadmap
        self.events: list[Event] = []
        self._start_s = world.ego_s
        self.criteria = build_criteria(world, self.route, world.ego_s, self.episode.free_speed, self.config)
        self._tick: Tick | None = None
        self._distance = 0.0
        self._stop_served: set[str] = set()
        self._steps = 0
        self._done_reason = ""
        self._ended = False
        self.timeout_s = (self.config["timeout_factor"] * self.route_length / self.episode.free_speed + 10.0
                          + self.junction_allowance_s * len(self.episode.junctions))
        cfg = self.config
        self.reward = Reward(cfg["reward"], self.route, self.episode.free_speed, self.criteria.rule(MinimumSpeed).profile,
                             cfg["off_route_distance"], 1.0 / cfg["policy_frequency"])
        self._stop_sign = self.criteria.rule(StopSign)
        self._previous_action = np.zeros(2)
        return self._observe()

    @property
    def route_length(self) -> float:
        return self.route.length - self._start_s

    def step(self, action):
        """One policy step. Once the episode has ended (terminated or truncated), stepping again raises
        RuntimeError until `reset()`: the route is scored at its end, so a longer drive would give metrics
        that differ from the ones reported in the final `info["metrics"]`."""
        if self.episode is None:
            raise RuntimeError("call reset() before step()")
        if self._ended:
            raise RuntimeError(f"the episode has ended ({self._done_reason}); call reset() before step()")
        action = np.asarray(action, dtype=np.float64)
        if action.shape != (2,):
            raise ValueError(f"action must have shape (2,) = (acceleration/brake, steering), got shape {action.shape}")
        if not np.all(np.isfinite(action)):
            raise ValueError(f"action contains NaN or inf: {action.tolist()}")
        cfg = self.config
        accel, steer = action_to_controls(action, cfg["max_acceleration"], cfg["max_deceleration"], cfg["max_steering"])
        world = self.episode.world
        progress = self.criteria.progress
        before = (len(self.events), progress.progress, progress.off_route_so_far)
        terminated = False
        for _ in range(cfg["simulation_frequency"] // cfg["policy_frequency"]):
            prev = world.ego.position.copy()
            world.step(accel, steer)
            terminated = self._update_progress(prev) or terminated
            if terminated:
                break
        self._steps += 1
        truncated = False
        if not terminated and world.time >= self.timeout_s:
            truncated, self._done_reason = True, "timeout"
        if terminated or truncated:
            self.criteria.finish(self._tick, self.events)
        reward, terms = self._reward(before, np.clip(action, -1.0, 1.0))
        obs, info = self._observe()
        info["reward_terms"] = terms
        if terminated or truncated:
            self._ended = True
            info["metrics"] = self.metrics()
        return obs, reward, terminated, truncated, info

    def _reward(self, before: tuple[int, float, float], action: np.ndarray) -> tuple[float, dict[str, float]]:
        """The training reward of the step just taken (dos_envs.scoring.rewards); the benchmark ignores it."""
        n_events, progress_m, off_route_m = before
        progress = self.criteria.progress
        stop_d, approach = self._next_stop()
        step = RewardStep(
            world=self.episode.world, progress_m=progress.progress - progress_m,
            off_route_m=progress.off_route_so_far - off_route_m, events=self.events[n_events:],
            lateral=self._tick.lateral, action=action, previous_action=self._previous_action,
            stop_line_distance=stop_d, stop_approach=approach,
            stop_sign_served=approach is not None and self._stop_sign.stopped_at(approach),
            ended_blocked=self._done_reason == "blocked")
        self._previous_action = action
        return self.reward(step)

    # -- bookkeeping per simulation step ----------------------------------------------------------------
    def _update_progress(self, prev_position: np.ndarray) -> bool:
        """Judge one simulation step by every criterion (dos_envs.scoring.criteria); True when the route ends."""
        world, cfg = self.episode.world, self.config
        ego = world.ego
        s_arr, lat_arr = self.route.project(ego.position[None])
        s, lat = float(s_arr[0]), float(lat_arr[0])
        front_prev = world.ego_s + ego.LENGTH / 2
        world.ego_s = max(world.ego_s, s) if abs(lat) < cfg["max_route_deviation"] else world.ego_s
        front = world.ego_s + ego.LENGTH / 2
        crossed = [(s_line, a) for s_line, a in world.ego_stop_points
                   if front_prev < s_line <= front and a not in self._stop_served]
        self._stop_served.update(a for _, a in crossed)
        self._tick = Tick(world, s, lat, float(np.linalg.norm(ego.position - prev_position)), front, crossed)
        self._distance += self._tick.step_length
        reason = self.criteria.update(self._tick, self.events)
        if reason is None:
            return False
        self._done_reason = reason
        return True

    def metrics(self) -> dict:
        """The route's metrics so far (final at the episode's end)."""
        progress = self.criteria.progress
        m = score_episode(
            self.events, self.route_length, progress.progress - self._start_s, self._distance, progress.off_route_m,
            self.episode.world.time, blocked=self._done_reason == "blocked", timeout=self._done_reason == "timeout",
            termination=self._done_reason or "running",
        )
        m.update(scenario=self.scenario, case=self.case, twin=self.twin)
        return m

    # -- observation ------------------------------------------------------------------------------------
    def _navigation(self, scene) -> tuple[int, np.ndarray, float]:
        """Command index, target point in the ego frame, distance to the junction along the route."""
        world, junctions = self.episode.world, self.episode.junctions
        s = world.ego_s
        # the junction the ego is in or comes to next (after the last one: the last one, behind it)
        upcoming = [(js, t) for js, t in junctions if js - s > -30.0]
        junction_s, turn = (upcoming or list(junctions[-1:]) or [(np.inf, "follow")])[0]
        to_junction = junction_s - s
        command = turn if -30.0 < to_junction < self.config["command_distance"] else "follow"
        target = self.route.position(min(s + self.config["target_lookahead"], self.route.length + 5.0))
        return COMMANDS.index(command), scene.to_ego_frame(target), float(to_junction)

    def _next_stop(self) -> tuple[float, str | None]:
        """Route distance from the ego's front to the next stop line not yet crossed, and its approach."""
        world = self.episode.world
        front = world.ego_s + world.ego.LENGTH / 2
        for s_line, approach in world.ego_stop_points:
            if approach not in self._stop_served and s_line >= front - 0.5:
                return s_line - front, approach
        return np.inf, None

    def _observe(self):
        world = self.episode.world
        scene = world.scene()
        if self.observer.renders_sensors and self.sensors.observation_space.spaces:
            sensor_obs, visible = self.sensors.observe_with_visibility(scene, self.roadmap)
        else:  # no images: visibility is cast only if someone asks for it (the perception view does)
            sensor_obs, visible = {}, None
        command, target, to_junction = self._navigation(scene)
        stop_d, approach = self._next_stop()
        light = world.light_state(approach) if approach is not None else LightState.NONE
        stop_sign = approach in world.signals.stop_sign_approaches and approach is not None
        privileged = PrivilegedView(
            scene=scene,
            ego_speed=float(world.ego.speed),
            route=self.route,
            route_s=float(world.ego_s),
            target_point=target,
            command=command,
            junction_distance=to_junction,
            stop_line_distance=stop_d,
            light_state=int(light) if stop_d < LIGHT_LABEL_RANGE else int(LightState.NONE),
            light_id=world.actors.light_id(approach) if approach is not None else None,
            stop_sign=bool(stop_sign and stop_d < STOP_SIGN_LABEL_RANGE),
            free_speed=self.episode.free_speed,
            # the sensors' flags when they rendered, else a ray cast of the default rig on first access
            visibility=(lambda: visible) if visible is not None else (lambda: self.sensors.visible(scene)),
        )
        obs = self.observer.observe(privileged, self.roadmap, sensor_obs)
        # No top-level light state: the true state is ground truth, only in the privileged view.
        info = {
            "privileged": privileged,
            "route_completion": min(100.0, 100.0 * (self.criteria.progress.progress - self._start_s) / self.route_length),
            "infractions": [{"type": e.type, "time": e.time, "actor_id": e.actor_id, "value": e.value} for e in self.events],
            "time": world.time,
        }
        return obs, info

    def render(self):
        if self.render_mode != "rgb_array" or self.episode is None:
            return None
        scene = self.episode.world.scene()
        return render_top_down(scene, self.roadmap, self.route, self.sensors.visible(scene), **self.config["render"])


def remove_hazards(world: World) -> None:
    """Make `world` its scene's counterfactual twin: the same scene with its hazard road users taken out.

    Everything else is built as in the original (layout, occluders, background traffic, triggers, seeds), and
    the hazards keep their actor ids, so no other actor is renumbered: while a hazard is hidden, no sensor,
    label of a seen actor or perception view can tell the twin from the original (design §3, "Twins"). Actors
    that react to a hazard (the trucks that brake for #2's pedestrians and #4's runner) simply have nothing to
    react to."""
    world.actors.moving = [a for a in world.actors.moving if not a.hazard]


def _params_key(params: dict) -> tuple:
    return tuple(sorted((k, round(float(v), 6) if isinstance(v, (int, float, np.floating)) else repr(v))
                        for k, v in params.items()))
