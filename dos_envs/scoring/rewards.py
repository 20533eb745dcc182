"""The training reward, configured under the env config's `reward` key: one weight per term.

The benchmark does not use it: DS / RC / IS / SR stay its measure (`dos_envs.scoring.metrics`). The reward is
for RL, and like CARLA-Roach's it may read ground truth (the hidden actors, the true light state): it only
shapes training, the policy still sees only its observation. Each policy step the reward is
`sum(weight * term)` over the terms below, and `info["reward_terms"]` holds every `weight * term`, so they
sum to the step's reward. A term's raw value:

- `progress`: route metres gained this step over the metres the free-flow speed covers in a step (about 1
  per step at the route's pace, 0 standing; off-route driving gains nothing).
- `speed`: `1 - |v - v_desired| / max(v_desired, 1 m/s)`, clipped to [-1, 1] (after Roach's speed reward, but
  scaled by the desired speed: standing where the ego should move costs the whole term, so waiting for
  nothing never pays), with `v_desired` the route's free-flow
  pace at the ego (lowered for curves, `dos_envs.scoring.criteria.free_flow_profile`), capped so that the ego could
  still stop comfortably (COMFORT_DECEL) behind the nearest actor in its path and at a stop line it must
  stop at (red or catchable yellow light, a stop sign not yet stood at), and at PASS_SPEED while a
  pedestrian stands within PEDESTRIAN_LATERAL of the route ahead. Every actor counts, hidden ones too.
- `lateral`: `-|distance from the route's centre line| / off_route_distance`.
- `heading`: `-|heading error to the route| / pi`.
- `action_change`: `-|a_t - a_(t-1)|_1 / 2`, against jerky control.
- one term per infraction type of the benchmark (`collision_pedestrian`, `collision_vehicle`,
  `collision_layout`, `red_light`, `stop_sign`, `min_speed`, `speeding`): minus the number of such events this step,
  and `min_speed` minus its shortfall `1 - ratio` per slow segment;
- `off_route`: minus the metres driven off the route this step;
- `blocked`: -1 on the step the route ends as blocked.

Weights are free (0 turns a term off); the defaults are those `dos-rl` trains with.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from dos_envs.contract import COMFORT_DECEL, EGO_LENGTH, EGO_WIDTH, PEDESTRIAN_LATERAL
from dos_envs.plumbing.schema import Number, Section
from dos_envs.scoring.metrics import PENALTIES, Event
from dos_envs.simulation.path import Path
from dos_envs.simulation.scene import ActorKind, LightState
from dos_envs.simulation.world import World

PASS_SPEED = 4.0  # [m/s] past a pedestrian at the roadway (the expert's pace there)
MIN_DESIRED = 1.0  # [m/s] the speed term's scale where the desired speed is lower (at a stop line)
INFRACTIONS = tuple(PENALTIES)  # one reward term per infraction type the benchmark scores
_W = lambda default: Number(default, -1e6, 1e6)  # noqa: E731
REWARD_SCHEMA = Section({
    "progress": _W(1.0), "speed": _W(1.0), "lateral": _W(0.5), "heading": _W(0.5), "action_change": _W(0.05),
    "collision_pedestrian": _W(10.0), "collision_vehicle": _W(10.0), "collision_layout": _W(5.0),
    "red_light": _W(5.0), "stop_sign": _W(3.0), "min_speed": _W(2.0), "speeding": _W(2.0), "off_route": _W(0.2),
    "blocked": _W(5.0),
})
TERMS: tuple[str, ...] = tuple(REWARD_SCHEMA.fields)


@dataclass(frozen=True)
class RewardStep:
    """What one policy step gives the reward: what changed, and the ego's state at its end."""

    world: World
    progress_m: float  # route progress gained [m]
    off_route_m: float  # driven off the route [m]
    events: list[Event]  # infractions recorded this step
    lateral: float  # [m] from the route's centre line
    action: np.ndarray
    previous_action: np.ndarray
    stop_line_distance: float  # from the ego's front to the next stop line not yet crossed [m]
    stop_approach: str | None
    stop_sign_served: bool  # the ego has stood at that stop line's stop sign
    ended_blocked: bool


class Reward:
    """The reward of one route: `__call__(step)` -> (reward, {term: weighted value})."""

    def __init__(self, weights: dict[str, float], route: Path, free_speed: float, profile: np.ndarray,
                 off_route_distance: float, policy_dt: float) -> None:
        self.weights, self.route, self.free_speed = weights, route, free_speed
        self.profile = profile  # the free-flow pace at every route metre (dos_envs.scoring.criteria.free_flow_profile)
        self.off_route_distance, self.policy_dt = off_route_distance, policy_dt

    def __call__(self, step: RewardStep) -> tuple[float, dict[str, float]]:
        ego = step.world.ego
        heading_error = np.angle(np.exp(1j * (self.route.heading_at(step.world.ego_s) - ego.heading)))
        raw = {
            "progress": step.progress_m / (self.free_speed * self.policy_dt),
            "speed": self.speed_term(ego.speed, self.desired_speed(step)),
            "lateral": -abs(step.lateral) / self.off_route_distance,
            "heading": -abs(float(heading_error)) / np.pi,
            "action_change": -float(np.abs(step.action - step.previous_action).sum()) / 2.0,
            **{name: -float(sum(e.type == name for e in step.events)) for name in INFRACTIONS if name != "min_speed"},
            "min_speed": -float(sum(1.0 - e.value for e in step.events if e.type == "min_speed")),
            "off_route": -step.off_route_m,
            "blocked": -float(step.ended_blocked),
        }
        terms = {name: self.weights[name] * raw[name] for name in TERMS}
        return float(sum(terms.values())), terms

    @staticmethod
    def speed_term(speed: float, desired: float) -> float:
        """1 at the desired speed, 0 standing where the ego should move (or at twice the desired speed), -1
        at most: standing without a reason costs the whole term, however slow the desired pace."""
        return float(np.clip(1.0 - abs(speed - desired) / max(desired, MIN_DESIRED), -1.0, 1.0))

    def desired_speed(self, step: RewardStep) -> float:
        """The pace a careful driver who knows every actor would drive at now (module docstring)."""
        world = step.world
        ego_s = world.ego_s
        v = float(self.profile[int(np.clip(ego_s, 0, len(self.profile) - 1))])
        if np.isfinite(step.stop_line_distance) and step.stop_approach is not None:
            state = world.light_state(step.stop_approach)
            sign = step.stop_approach in world.signals.stop_sign_approaches and not step.stop_sign_served
            d = step.stop_line_distance
            catchable = d > world.ego.speed**2 / (2 * COMFORT_DECEL)
            if sign or state == LightState.RED or (state == LightState.YELLOW and catchable):
                v = min(v, _stopping_speed(d - 0.5))
        actors = world.present_near(60.0)  # all that is within 40 m ahead; a hit vehicle stands where it was hit
        if actors:
            s, lat = self.route.project(np.array([a.position for a in actors]))
            ahead, lat = s - ego_s, np.abs(lat)
            size = np.array([a.size[:2] for a in actors])
            pedestrian = np.array([a.kind == ActorKind.PEDESTRIAN for a in actors])
            if (pedestrian & (ahead > -1.0) & (ahead < 30.0) & (lat < PEDESTRIAN_LATERAL)).any():
                v = min(v, PASS_SPEED)
            in_path = (ahead > 0.0) & (ahead < 40.0) & (lat < (EGO_WIDTH + size[:, 1]) / 2 + 0.5)
            if in_path.any():
                v = min(v, _stopping_speed(float(np.min(ahead[in_path] - (EGO_LENGTH + size[in_path, 0]) / 2)) - 2.0))
        return v


def _stopping_speed(gap: float) -> float:
    """The speed from which braking at COMFORT_DECEL stops within `gap` metres."""
    return float(np.sqrt(2.0 * COMFORT_DECEL * max(gap, 0.0)))
