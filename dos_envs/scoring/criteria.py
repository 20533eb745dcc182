"""The benchmark's rules, one small class each, judged at every simulation step (design §3).

In the manner of scenario_runner's atomic criteria: the env builds one `Tick` per simulation step (where
the ego is, what it crossed) and hands it to every criterion; a criterion appends `Event`s for the
infractions it sees and may end the route (its `update` returns the termination reason). Adding a rule is
adding a class to `build_criteria`. Scoring the events is `dos_envs.scoring.metrics.score_episode`'s job.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import TypeVar

import numpy as np

from dos_envs.contract import COMFORT_DECEL, LATERAL_ACCEL, LINE_EASE_DECEL, PEDESTRIAN_LATERAL, SAFE_LATERAL_ACCEL
from dos_envs.scoring.metrics import Event
from dos_envs.simulation.actors import MovingActor
from dos_envs.simulation.path import Path
from dos_envs.simulation.scene import ActorKind, Ground, LightState
from dos_envs.simulation.world import World

HORIZON = 4.0  # [s] a vehicle crossing the route this far ahead in time is acted on
# [m] a vehicle farther than this from where its path crosses the route is not yet on its way across it (a
# town vehicle's path may cross the route again far along it)
CROSSING_APPROACH = 100.0
CROSSING_CULL = 15.0  # [m] generous beside any actor's reach: the cull only skips points that cannot cross


@dataclass
class Tick:
    """One simulation step as the criteria see it."""

    world: World
    s: float  # the ego's projection on the route now [m]
    lateral: float  # its signed distance from the route's centre line [m]
    step_length: float  # distance driven this step [m]
    front: float  # route s of the ego's front (monotone: the world's ego_s + half a length)
    crossed: list[tuple[float, str]]  # stop lines (route s, approach) the ego's front crossed this step

    @property
    def time(self) -> float:
        return self.world.time


class Criterion:
    """A rule. `update` sees every simulation step; `finish` is called once when the route ends."""

    def update(self, tick: Tick, events: list[Event]) -> str | None:
        """Append infractions to `events`; return a termination reason to end the route, else None."""
        return None

    def finish(self, tick: Tick, events: list[Event]) -> None:
        """The route has ended (completed, terminated or timed out)."""


C = TypeVar("C", bound=Criterion)


class RouteProgress(Criterion):
    """Route completion along the route, and off-route driving.

    Driving more than `off_route_distance` from the route's centre line is off-route: that distance is
    counted (it scales the infraction score) and progress does not grow meanwhile. Back on the route, progress
    resumes where the ego rejoined it; a stretch of route it skipped counts as off-route too (at least as long
    as the stretch), so cutting a corner off the route never pays. The route ends "route_completed" within a
    metre of its end."""

    def __init__(self, route: Path, start_s: float, off_route_distance: float):
        self.route, self.off_route_distance = route, off_route_distance
        self.progress = start_s
        self.off_route_m = 0.0
        self._away = 0.0  # driven off route since the ego left it

    def update(self, tick: Tick, events: list[Event]) -> str | None:
        if abs(tick.lateral) > self.off_route_distance:
            self._away += tick.step_length
            return None
        s = min(tick.s, self.route.length)
        if self._away > 0.0 or s > self.progress + 5.0:  # rejoining, or arriving from a shortcut
            self.off_route_m += max(self._away, s - self.progress if s > self.progress + 5.0 else 0.0)
            self._away = 0.0
        self.progress = max(self.progress, s)
        if self.progress >= self.route.length - 1.0:
            self.progress = self.route.length
            return "route_completed"
        return None

    @property
    def off_route_so_far(self) -> float:
        """Off-route metres counted so far, the stretch the ego is still away on included."""
        return self.off_route_m + self._away

    def finish(self, tick: Tick, events: list[Event]) -> None:
        self.off_route_m += self._away  # still off the route at the end
        self._away = 0.0


class RouteDeviation(Criterion):
    """Farther than `max_route_deviation` from the route ends it ("off_route")."""

    def __init__(self, max_route_deviation: float):
        self.max_route_deviation = max_route_deviation

    def update(self, tick: Tick, events: list[Event]) -> str | None:
        return "off_route" if abs(tick.lateral) > self.max_route_deviation else None


class Collisions(Criterion):
    """Collisions with vehicles, pedestrians and the layout (parked cars, poles, building lots), counted at
    contact onset; a hit vehicle stops where it is and a hit pedestrian is knocked out of the scene."""

    KINDS = {ActorKind.PEDESTRIAN: "collision_pedestrian", ActorKind.CAR: "collision_vehicle",
             ActorKind.TRUCK: "collision_vehicle"}
    BUILDING = -1  # the contact key of the building lots

    def __init__(self, terminates: bool):
        self.terminates = terminates
        self._contact: dict[int, float] = {}  # actor id -> last time in contact

    def update(self, tick: Tick, events: list[Event]) -> str | None:
        world, now = tick.world, tick.time
        contacts = world.contacts.with_ego()
        for actor_id, kind, _ in contacts:
            if self._onset(actor_id, now, world.dt):
                events.append(Event(self.KINDS.get(kind, "collision_layout"), now, actor_id))
                world.contacts.crash(actor_id)
        if _on_building(world):
            if self._onset(self.BUILDING, now, world.dt):
                events.append(Event("collision_layout", now, None))
        return "collision" if contacts and self.terminates else None

    def _onset(self, key: int, now: float, dt: float) -> bool:
        onset = now - self._contact.get(key, -np.inf) > dt * 1.5
        self._contact[key] = now
        return onset


class RedLight(Criterion):
    """Crossing a stop line with the ego's front while its light is red."""

    def update(self, tick: Tick, events: list[Event]) -> str | None:
        for _, approach in tick.crossed:
            if tick.world.light_state(approach) == LightState.RED:
                events.append(Event("red_light", tick.time, tick.world.actors.light_id(approach)))
        return None


class StopSign(Criterion):
    """Crossing a stop-sign line without having stood (speed below `stopped_speed`) within `zone` metres
    before it: a rolling stop is an infraction."""

    def __init__(self, zone: float = 8.0, stopped_speed: float = 0.5):
        self.zone, self.stopped_speed = zone, stopped_speed
        self._slowest: dict[str, float] = {}  # approach -> lowest speed in its zone

    def update(self, tick: Tick, events: list[Event]) -> str | None:
        world = tick.world
        signs = world.signals.stop_sign_approaches
        for s_line, approach in world.ego_stop_points:
            if approach in signs and s_line - self.zone < tick.front <= s_line + 1.0:
                self._slowest[approach] = min(self._slowest.get(approach, np.inf), world.ego.speed)
        for _, approach in tick.crossed:
            if approach in signs and self._slowest.get(approach, np.inf) > self.stopped_speed:
                events.append(Event("stop_sign", tick.time, None))
        return None

    def stopped_at(self, approach: str) -> bool:
        return self._slowest.get(approach, np.inf) <= self.stopped_speed


class SpeedLimit(Criterion):
    """Driving faster than the road allows by more than `tolerance` of it for `min_duration` seconds or
    longer: one "speeding" event per spell, as traffic law judges it (and nuPlan's speed-limit compliance).
    The road allows the route's speed limit (its free-flow speed, which the perception view gives as map
    knowledge) and, in a curve, the speed at SAFE_LATERAL_ACCEL (the basic speed law; `safe_speed_profile`).
    Without it, an ego at the limiter's top speed outruns hazards timed to traffic at the route's pace, and
    a full-throttle dash through #3's turn beats a car that meets any lawful launch; with it, the hazards
    need only meet the speeds a lawful ego can drive."""

    def __init__(self, route: Path, limit: float, tolerance: float = 0.1, min_duration: float = 1.0):
        self.threshold = (1.0 + tolerance) * safe_speed_profile(route, limit)
        self.min_duration = min_duration
        self._over_since: float | None = None
        self._counted = False  # this spell has its event

    def update(self, tick: Tick, events: list[Event]) -> str | None:
        s_index = int(np.clip(tick.s, 0, len(self.threshold) - 1))
        if tick.world.ego.speed <= self.threshold[s_index]:
            self._over_since, self._counted = None, False
            return None
        now = tick.time
        self._over_since = now if self._over_since is None else self._over_since
        if not self._counted and now - self._over_since >= self.min_duration - 1e-9:
            events.append(Event("speeding", now, None))
            self._counted = True
        return None


class Blocked(Criterion):
    """Standing (below `blocked_speed`) for `blocked_time` seconds ends the route as "blocked"."""

    def __init__(self, blocked_speed: float, blocked_time: float):
        self.blocked_speed, self.blocked_time = blocked_speed, blocked_time
        self.standing = 0.0

    def update(self, tick: Tick, events: list[Event]) -> str | None:
        world = tick.world
        self.standing = self.standing + world.dt if world.ego.speed < self.blocked_speed else 0.0
        return "blocked" if self.standing >= self.blocked_time else None


@dataclass
class _Crossing:
    """Where a moving actor's path crosses the ego's route: its path s and the route s."""

    actor: MovingActor
    actor_s: float
    route_s: float


@dataclass
class _Segment:
    end: float  # route s where the segment ends
    driven: float = 0.0  # integral of min(ego speed, reference) dt over the counted steps [m]
    reference: float = 0.0  # integral of the reference speed dt [m]


class MinimumSpeed(Criterion):
    """A route driven far below the traffic's pace is not a success (after the CARLA leaderboard 2.0's
    minimum-speed infraction, with a reference pace instead of the background traffic's mean speed, since
    DOS's traffic paces itself on the ego).

    The route is cut into `segment` metre stretches. In each, the ego's speed is compared step by step with
    a reference: the route's free-flow speed, lowered for curves (comfortable cornering, braked for in
    advance) and, after the ego was held, rising from the ego's speed at `launch_accel`. A step counts as
    `min(ego speed, reference)` against the reference, so speeding in one place buys nothing elsewhere. Steps
    where the ego is *held* are left out and restart the reference from the ego's speed: a stop line it must
    stop at (red or yellow light, a stop sign not yet stood at, or stood at and still within its zone), from
    where a careful driver eases off toward it (the free-flow speed's stopping distance at LINE_EASE_DECEL,
    plus 10 m); a vehicle with any part in its lane ahead; a moving vehicle on its way across the route ahead
    (within HORIZON seconds at the free-flow speed); a pedestrian in or beside the roadway ahead (within PEDESTRIAN_LATERAL of the route) — each within the
    distance at which a careful driver acts on it (at least the braking distance from the free-flow speed at
    COMFORT_DECEL, plus 10 m) — and for `grace` seconds after a hold, the time a careful driver takes to make
    sure the hazard has passed before it goes on. When a segment ends (or the route ends) with at least
    `segment / 4` metres of reference in it, a ratio below `ratio` is a "min_speed" infraction with that ratio
    as its value; its penalty grows with the shortfall (`dos_envs.scoring.metrics.penalty`). A segment with
    less reference (the ego was held through most of it) is not judged on its own but joins the next one."""

    def __init__(self, world: World, route: Path, start_s: float, free_speed: float, stop_sign: StopSign,
                 segment: float = 20.0, ratio: float = 0.85, launch_accel: float = 1.5, grace: float = 1.0):
        self.route, self.free_speed, self.stop_sign = route, free_speed, stop_sign
        self.segment_length, self.ratio, self.launch_accel, self.grace = segment, ratio, launch_accel, grace
        self.reach = free_speed**2 / (2 * COMFORT_DECEL) + 10.0  # where a careful driver starts acting
        self.line_reach = free_speed**2 / (2 * LINE_EASE_DECEL) + 10.0
        self.vehicle_reach = max(self.reach, HORIZON * free_speed)
        self._held_until = -np.inf  # the end of the last hold plus the grace time
        self.profile = free_flow_profile(route, free_speed)
        self.v_ref = world.ego.speed
        self.segment = _Segment(start_s + segment)
        self.crossings = [c for a in world.actors.moving for c in _crossings(a, route)]

    def update(self, tick: Tick, events: list[Event]) -> str | None:
        world, dt = tick.world, tick.world.dt
        v = world.ego.speed
        if self._held(tick):
            self._held_until = world.time + self.grace
        ego_s = tick.front - world.ego.LENGTH / 2
        if world.time <= self._held_until:
            self.v_ref = v
        else:
            s_index = int(np.clip(ego_s, 0, len(self.profile) - 1))
            self.v_ref = min(self.profile[s_index], max(self.v_ref, v) + self.launch_accel * dt)
            self.segment.driven += min(v, self.v_ref) * dt
            self.segment.reference += self.v_ref * dt
        if ego_s >= self.segment.end:
            if self.segment.reference >= self.segment_length / 4:
                self._judge(tick, events)
                self.segment = _Segment(self.segment.end + self.segment_length)
            else:  # mostly held: too little to judge, it joins the next segment
                self.segment.end += self.segment_length
        return None

    def finish(self, tick: Tick, events: list[Event]) -> None:
        if self.segment.reference >= self.segment_length / 4:
            self._judge(tick, events)

    def _judge(self, tick: Tick, events: list[Event]) -> None:
        ratio = self.segment.driven / self.segment.reference
        if ratio < self.ratio:
            events.append(Event("min_speed", tick.time, None, value=round(float(ratio), 4)))

    def _held(self, tick: Tick) -> bool:
        world = tick.world
        ego = world.ego
        v = ego.speed
        for s_line, approach in world.ego_stop_points:
            d = s_line - tick.front
            if -0.5 <= d <= self.line_reach:
                state = world.light_state(approach)
                # a stop sign holds until the ego has stood at it, and then while it is still in the sign's zone
                # (it has stopped, looks, and goes)
                sign = approach in world.signals.stop_sign_approaches and \
                    (not self.stop_sign.stopped_at(approach) or d <= self.stop_sign.zone)
                if sign or state == LightState.RED or (state == LightState.YELLOW and d > v * v / (2 * COMFORT_DECEL)):
                    return True
        ego_s = tick.front - ego.LENGTH / 2
        for c in self.crossings:  # a vehicle on its way across the route ahead
            a = c.actor
            if a.crashed or a.speed <= 0.5 or a.absent:
                continue
            clear = c.actor_s + ego.WIDTH / 2 + 1.0  # its rear past the ego's side of the route
            on_its_way = c.actor_s - CROSSING_APPROACH <= a.s and a.s - a.size[0] / 2 <= clear
            if -ego.LENGTH <= c.route_s - tick.front <= self.vehicle_reach and on_its_way:
                return True
        # the pedestrians and leaders that can hold the ego are within reach of it (and within 20 m of the route)
        present = world.present_near(max(self.reach, 2.0 * max(v, self.v_ref) + 5.0) + 20.0)
        return self._pedestrian_near(present, tick.front) or self._leader(world, present, ego_s, v)

    def _pedestrian_near(self, present: list[MovingActor], front: float) -> bool:
        """A pedestrian in or beside the roadway (within PEDESTRIAN_LATERAL of the route) ahead within reach."""
        peds = [a.position for a in present if a.kind == ActorKind.PEDESTRIAN and not a.crashed]
        if not peds:
            return False
        s, lat = self.route.project(np.array(peds))
        return bool(((np.abs(lat) < PEDESTRIAN_LATERAL) & (s - front > -1.0) & (s - front < self.reach)).any())

    def _leader(self, world: World, present: list[MovingActor], ego_s: float, v: float) -> bool:
        """A vehicle ahead in the ego's lane (any part of it: one pulling into the lane counts) within two
        seconds' headway (and 5 m) sets the pace."""
        vehicles = [a for a in present if a.kind in (ActorKind.CAR, ActorKind.TRUCK)]
        if not vehicles:
            return False
        s, lat = self.route.project(np.array([a.position for a in vehicles]))
        size = np.array([a.size[:2] for a in vehicles])
        gap = s - ego_s - size[:, 0] / 2 - world.ego.LENGTH / 2
        in_lane = (np.abs(lat) < 1.5 + size[:, 1] / 2) & (gap > -1.0) & (gap < 2.0 * max(v, self.v_ref) + 5.0)
        return bool(in_lane.any())


def _curve_speed(route: Path, free_speed: float, lateral_accel: float, step: float = 1.0) -> np.ndarray:
    """`free_speed` at every `step` metres of the route, lowered in curves to the speed at `lateral_accel`."""
    s = np.arange(0.0, route.length + step, step)
    _, heading = route.poses(s)
    turn = np.abs(np.angle(np.exp(1j * np.diff(heading, append=heading[-1])))) / step
    return np.minimum(free_speed, np.sqrt(lateral_accel / np.maximum(turn, 1e-4)))


def safe_speed_profile(route: Path, limit: float) -> np.ndarray:
    """The fastest lawful speed at every metre of the route: its speed limit, lowered in curves to the speed
    at SAFE_LATERAL_ACCEL."""
    return _curve_speed(route, limit, SAFE_LATERAL_ACCEL)


def free_flow_profile(route: Path, free_speed: float, step: float = 1.0) -> np.ndarray:
    """The free-flow speed at every metre of the route: `free_speed`, lowered for curves (lateral
    acceleration `LATERAL_ACCEL`) and braked for in advance at `COMFORT_DECEL`."""
    v = _curve_speed(route, free_speed, LATERAL_ACCEL, step)
    for k in range(len(v) - 2, -1, -1):  # brake ahead of the curves
        v[k] = min(v[k], np.sqrt(v[k + 1] ** 2 + 2 * COMFORT_DECEL * step))
    return v


def _crossings(actor: MovingActor, route: Path, clearance: float = 0.5) -> list[_Crossing]:
    """Where `actor`'s path comes within half the two widths (+ clearance) of the route's centre line at a real
    angle (paths along the route, e.g. the lane beside it, do not cross it), or joins it from elsewhere (a
    vehicle turning into the route's lane ahead, or changing into it): the first such point of each crossing,
    20 m or more apart along the path (a town vehicle's path may cross the route at several junctions)."""
    reach = (actor.size[1] + 1.9) / 2 + clearance
    candidates = np.nonzero(route.maybe_near(actor.path.points, CROSSING_CULL))[0]  # long town paths: cull first
    s_route, lat = route.project(actor.path.points[candidates])
    near = (np.abs(lat) < reach) & (s_route > 0.0) & (s_route < route.length)
    out: list[_Crossing] = []
    previous = None
    for k, s_r in zip(candidates[near], s_route[near]):
        joins = k > 0 and k - 1 != previous  # the first point of a stretch along the route, not its path's start
        previous = k
        if out and actor.path.s[k] - out[-1].actor_s < 20.0:
            continue  # the same crossing
        if joins or abs(np.sin(actor.path.heading_at(float(actor.path.s[k])) - route.heading_at(float(s_r)))) > 0.5:
            out.append(_Crossing(actor, float(actor.path.s[k]), float(s_r)))
    return out


def _on_building(world: World) -> bool:
    """The ego's front corners over a building lot (OFFROAD beyond the sidewalk)."""
    ego = world.ego
    c, s = math.cos(ego.heading), math.sin(ego.heading)
    half_length, half_width = ego.LENGTH / 2, ego.WIDTH / 2
    front = ego.position + np.array([c * half_length, s * half_length])  # box_corners' corners 0 and 3
    left = np.array([-s * half_width, c * half_width])
    return bool((world.layout.roadmap.lookup(np.stack([front + left, front - left])) == Ground.OFFROAD).any())


@dataclass
class Criteria:
    """The rules of one route, in the order their terminations take precedence."""

    progress: RouteProgress
    rules: list[Criterion] = field(default_factory=list)

    def update(self, tick: Tick, events: list[Event]) -> str | None:
        reasons = [rule.update(tick, events) for rule in self.rules]
        return next((r for r in reasons if r is not None), None)

    def finish(self, tick: Tick, events: list[Event]) -> None:
        for rule in self.rules:
            rule.finish(tick, events)

    def rule(self, kind: type[C]) -> C:
        """The route's rule of class `kind` (the env's reward reads the stop-sign and minimum-speed rules)."""
        return next(r for r in self.rules if isinstance(r, kind))


def build_criteria(world: World, route: Path, start_s: float, free_speed: float, config: dict) -> Criteria:
    """The benchmark's criteria for one route, from the env config."""
    progress = RouteProgress(route, start_s, config["off_route_distance"])
    stop_sign = StopSign()
    min_speed = MinimumSpeed(world, route, start_s, free_speed, stop_sign, **config["min_speed"])
    rules = [progress, Collisions(config["collision_terminates"]), Blocked(config["blocked_speed"], config["blocked_time"]),
             RouteDeviation(config["max_route_deviation"]), RedLight(), stop_sign, min_speed,
             SpeedLimit(route, free_speed, **config["speed_limit"])]
    return Criteria(progress, rules)
