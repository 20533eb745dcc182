"""Reference baselines for the DOS benchmark: simple agents that bound what a learned agent must beat."""
from __future__ import annotations

import math
from dataclasses import replace
from typing import Any

import numpy as np

from dos_envs.agent import Agent
from dos_envs.simulation.scene import Actors, ActorKind, LightState, Scene
from dos_envs.views import PerceptionView
from experts.expert import RuleAgent, pass_slowly


class ConstantSpeedAgent(Agent):
    """Follows the route at a constant target speed and never brakes for anything it sees.

    Longitudinal: a P-controller on the measured speed. Lateral: pure pursuit on the route's target point
    (ego frame, x forward, y left; positive steering turns left). The defaults match the DOS ego: highway-env's
    kinematic bicycle, whose curvature is about tan(steering) / car length (4.6 m), and the env's default
    `max_steering` of 0.6 rad at action ±1; they are constructor arguments for other vehicle models.
    """

    # Reads only the observation's measurements (speed, target point), which the env gives with sensors off.
    privileged = False
    # It looks at no camera or LiDAR, so the env need not render them (the measurements stay in the obs).
    env_config: dict[str, Any] = {"sensors": {"enabled": False}}

    def __init__(
        self,
        target_speed: float = 8.0,
        speed_gain: float = 0.5,
        wheelbase_m: float = 4.6,
        max_steer_rad: float = 0.6,
    ) -> None:
        self.target_speed = target_speed
        self.speed_gain = speed_gain  # action units per m/s of speed error
        self.wheelbase_m = wheelbase_m
        self.max_steer_rad = max_steer_rad

    def act(self, obs: dict[str, np.ndarray], info: dict[str, Any]) -> np.ndarray:
        speed = float(np.asarray(obs["speed"]).reshape(-1)[0])
        x, y = (float(c) for c in np.asarray(obs["target_point"]).reshape(-1)[:2])
        throttle = self.speed_gain * (self.target_speed - speed)
        distance_sq = x * x + y * y
        # Pure pursuit: the arc through the ego position, tangent to the heading, that reaches the target point.
        curvature = 2.0 * y / distance_sq if distance_sq > 1e-6 else 0.0
        steer = math.atan(self.wheelbase_m * curvature) / self.max_steer_rad
        return np.clip(np.array([throttle, steer], dtype=np.float32), -1.0, 1.0)


class VisibleRulesAgent(RuleAgent):
    """The expert's rules applied to what the ego's sensors see *now* (no memory, no inference).

    Non-privileged: it plans on `info["perception"]`, i.e. only the actors whose sensors' visibility flag is
    set (the exact set the cameras and LiDAR see, from the same ray caster), the traffic-light state only
    while that light is visible, and the navigation/ego measurements. This is the `visible` baseline;
    `tracking` and `social` add one reasoning rule each.
    """

    privileged = False
    env_config: dict[str, Any] = {"sensors": {"enabled": False}}  # visibility flags come from the same rig


class TrackingAgent(VisibleRulesAgent):
    """`visible` plus memory: actors seen within the last `memory_s` seconds but hidden now are kept.
    A hidden vehicle may have slowed where the ego cannot see it, so it is kept as one ghost per speed
    hypothesis (`speed_fractions` of its last-seen speed, along its last-seen heading); the ego plans clear of
    all of them, i.e. it waits until even the slowest one has passed. Pedestrians stop and go, so a hidden one
    is kept where it was last seen, with a reach that grows at walking speed; while such a pedestrian may be
    near the route, the ego passes it at a speed from which it can still stop (`pass_speed`)."""

    def __init__(self, memory_s: float = 8.0, pass_speed: float = 3.5, caution_lateral: float = 8.0,
                 walking_speed: float = 1.5, speed_fractions: tuple[float, ...] = (1.0, 0.75, 0.5), **kw):
        super().__init__(**kw)
        self.memory_s, self.pass_speed, self.caution_lateral = memory_s, pass_speed, caution_lateral
        self.walking_speed = walking_speed
        self.speed_fractions = tuple(speed_fractions)

    def reset(self) -> None:
        super().reset()
        self._tracks: dict[int, tuple[float, Actors]] = {}  # id -> (time last seen, its state then)
        self._hidden_pedestrians: list[tuple[np.ndarray, float]] = []  # (last-seen position, reach [m])

    def perceive(self, view: PerceptionView) -> tuple[Scene, int]:
        scene, light = super().perceive(view)
        return self._remember(scene), light

    def _remember(self, scene: Scene) -> Scene:
        seen, now = scene.actors, scene.time
        for k in range(len(seen)):
            self._tracks[int(seen.id[k])] = (now, seen.subset(np.arange(len(seen)) == k))
        self._hidden_pedestrians = []
        for actor_id, (t_seen, state) in list(self._tracks.items()):
            age = now - t_seen
            if age > self.memory_s:
                del self._tracks[actor_id]
            elif age > 0 and state.kind[0] == ActorKind.PEDESTRIAN:
                self._hidden_pedestrians.append((state.position[0], self.walking_speed * age))
            elif age > 0:
                fractions = self.speed_fractions if np.hypot(*state.velocity[0]) > 0.5 else (1.0,)
                for k, fraction in enumerate(fractions):
                    ghost = Actors(**{name: v.copy() for name, v in state.__dict__.items()})
                    ghost.velocity = ghost.velocity * fraction
                    ghost.position = ghost.position + ghost.velocity * age
                    # a negative id per (actor, hypothesis): not an actor seen now, so no rule reads it as one
                    ghost.id = np.array([-(actor_id * len(self.speed_fractions) + k + 1)])
                    seen = seen.concat(ghost)
        return replace(scene, actors=seen)

    def caution_speed(self, scene: Scene, route, s: float) -> float:
        own = super().caution_speed(scene, route, s)
        if not self._hidden_pedestrians:
            return own
        points = np.array([pos for pos, _ in self._hidden_pedestrians])
        reach = np.array([r for _, r in self._hidden_pedestrians])
        return min(own, pass_slowly(points, route, s, self.caution_lateral, self.pass_speed, lead=5.0 + reach))


class SocialAgent(VisibleRulesAgent):
    """`visible` plus people-as-sensors: a visible vehicle ahead or beside that brakes hard (or stands)
    with no visible cause in front of it implies a hidden hazard there. It is modelled as an obstacle
    across the road just in front of that vehicle, held while the vehicle brakes or stands and
    `hold_s` seconds after (a reaction time: once the vehicle goes on, so does a careful driver beside it;
    waiting longer is a wait the minimum-speed rule's one-second grace does not excuse). Braking is the
    observed loss of speed between two sightings, so a parked car
    (seen standing, never slowing) raises no alarm without any ground-truth `parked` flag."""

    def __init__(self, brake_threshold: float = 2.5, hold_s: float = 1.0, react_after_s: float = 0.0, **kw):
        super().__init__(**kw)
        # react_after_s: an alarm is acted on once it is this old (0: at once); how late a learned agent may
        # read the braking and still pass (README, "A motion cue")
        self.brake_threshold, self.hold_s, self.react_after_s = brake_threshold, hold_s, react_after_s

    def reset(self) -> None:
        super().reset()
        self._speeds: dict[int, tuple[float, float]] = {}  # id -> (time, speed) of the last observation
        self._alarms: dict[int, tuple[float, np.ndarray, float]] = {}  # id -> (until, position, heading)
        self._raised: dict[int, float] = {}  # id -> when its current alarm was raised

    def perceive(self, view: PerceptionView) -> tuple[Scene, int]:
        scene, light = super().perceive(view)
        return self._infer(scene, light), light

    def _infer(self, scene: Scene, light: int) -> Scene:
        seen, now = scene.actors, scene.time
        vehicles = np.nonzero((seen.kind == ActorKind.CAR) | (seen.kind == ActorKind.TRUCK))[0]
        rel = scene.to_ego_frame(seen.position)
        for k in vehicles:
            actor_id, speed = int(seen.id[k]), float(np.hypot(*seen.velocity[k]))
            t_prev, v_prev = self._speeds.get(actor_id, (now, speed))
            self._speeds[actor_id] = (now, speed)
            decel = (v_prev - speed) / (now - t_prev) if now > t_prev else 0.0
            beside_or_ahead = rel[k, 0] > -5.0 and abs(rel[k, 1]) < 8.0 and np.hypot(*rel[k]) < 50.0
            if not beside_or_ahead or light == LightState.RED:
                continue
            if decel > self.brake_threshold and not self._visible_cause(seen, k):
                h = float(seen.heading[k])
                front = seen.position[k] + (seen.length[k] / 2 + 2.5) * np.array([np.cos(h), np.sin(h)])
                self._alarms[actor_id] = (now + self.hold_s, front, h)
            elif actor_id in self._alarms and speed < 1.0:  # still standing: the hazard is still there
                until, front, h = self._alarms[actor_id]
                self._alarms[actor_id] = (max(until, now + 0.5), front, h)
        self._alarms = {i: a for i, a in self._alarms.items() if a[0] >= now}
        self._raised = {i: self._raised.get(i, now) for i in self._alarms}
        acted = [a for i, a in self._alarms.items() if now - self._raised[i] >= self.react_after_s - 1e-9]
        if not acted:
            return scene
        # a hazard across the road: 3 m deep along the braking vehicle's heading, 14 m wide
        rows = [dict(id=-1 - i, kind=ActorKind.PEDESTRIAN, position=pos, heading=h, length=3.0, width=14.0,
                     height=1.5) for i, (_, pos, h) in enumerate(acted)]
        return replace(scene, actors=seen.concat(Actors.from_rows(rows)))

    @staticmethod
    def _visible_cause(seen: Actors, k: int) -> bool:
        """A visible actor in vehicle k's path within 20 m ahead explains its braking."""
        h = seen.heading[k]
        d = seen.position - seen.position[k]
        along = d[:, 0] * np.cos(h) + d[:, 1] * np.sin(h)
        across = -d[:, 0] * np.sin(h) + d[:, 1] * np.cos(h)
        ahead = (along > seen.length[k] / 2) & (along < 20.0) & (np.abs(across) < 2.5)
        ahead[k] = False
        return bool(ahead.any())


class TrackingSocialAgent(TrackingAgent, SocialAgent):
    """Both reasoning rules: memory of hidden actors and hazards inferred from other vehicles' braking."""

    def __init__(self, **kw):
        super().__init__(**kw)

    def perceive(self, view: PerceptionView) -> tuple[Scene, int]:
        scene, light = VisibleRulesAgent.perceive(self, view)
        return self._infer(self._remember(scene), light), light
