"""Probe agents: the `visible` baseline plus one trick that involves no reasoning about what is hidden.

They are kept as registered agents (`dos-bench --agent probe-...`) so that anyone can check that the
benchmark does not reward the trick: under the DOS scoring each must fail most cases of every scenario
(README, "Results on DOS"). Each is a small override of the rule planner (`experts.expert.RuleAgent`),
on the same perception view as `visible`. The kinds of trick: blanket caution (a speed cap), caution keyed to
a scene feature that comes with the hazard (large vehicles, parked vans, a truck standing in the box, stop
lines), timing (a wait at every line, a wait after every green, a hard or a blind launch) and speed (the
limiter's top speed).
"""
from __future__ import annotations

import dataclasses

import numpy as np

from dos_envs.contract import COMFORT_DECEL, MAX_ACCELERATION
from dos_envs.simulation.scene import ActorKind, LightState, Scene
from dos_envs.views import PerceptionView
from experts.baselines import VisibleRulesAgent


class CappedSpeedProbe(VisibleRulesAgent):
    """`visible` that never drives faster than `cap` m/s: blanket caution."""

    def __init__(self, cap: float = 6.0, **kw):
        super().__init__(**kw)
        self.cap = cap

    def caution_speed(self, scene: Scene, route, s: float) -> float:
        return min(super().caution_speed(scene, route, s), self.cap)


class SlowNearOccludersProbe(VisibleRulesAgent):
    """`visible` that drops to `slow` m/s while a large vehicle (a van or truck, `min_length` m or longer) is
    near its path ahead or beside (`near` m ahead, `lateral` m across), or a stop line is within `line` m:
    caution keyed to where occlusions tend to be, not to any evidence of a hidden road user."""

    def __init__(self, slow: float = 4.0, near: float = 30.0, lateral: float = 8.0, line: float = 30.0,
                 min_length: float = 5.0, standing: bool | None = None, **kw):
        """`standing`: True counts only standing vehicles (parked vans, a truck waiting in the box), False only
        moving ones (a platoon beside the ego), None both."""
        super().__init__(**kw)
        self.slow, self.near, self.lateral, self.line, self.min_length = slow, near, lateral, line, min_length
        self.standing = standing
        self._stop_line_distance = np.inf

    def plan(self, view: PerceptionView) -> tuple[float, float]:
        self._stop_line_distance = view.stop_line_distance
        return super().plan(view)

    def caution_speed(self, scene: Scene, route, s: float) -> float:
        own = super().caution_speed(scene, route, s)
        a = scene.actors
        big = ((a.kind == ActorKind.CAR) | (a.kind == ActorKind.TRUCK)) & (a.length >= self.min_length)
        if self.standing is not None:
            big &= (np.hypot(*a.velocity.T) < 0.5) == self.standing
        rel = scene.to_ego_frame(a.position[big])
        near = (rel[:, 0] > -5.0) & (rel[:, 0] < self.near) & (np.abs(rel[:, 1]) < self.lateral)
        if near.any() or self._stop_line_distance < self.line:
            return min(own, self.slow)
        return own


class HardLaunchProbe(VisibleRulesAgent):
    """`visible` that, once it stood (at a line or behind anything), launches at full throttle up to
    `launch_speed` m/s, giving way only to what it sees that calls for more than comfortable braking."""

    def __init__(self, launch_speed: float = 10.0, **kw):
        super().__init__(**kw)
        self.launch_speed = launch_speed

    def reset(self) -> None:
        super().reset()
        self._launching = False

    def plan(self, view: PerceptionView) -> tuple[float, float]:
        accel, steer = super().plan(view)
        v = view.ego_speed
        if v < 0.5 and accel > 0.0:
            self._launching = True
        if self._launching and (v >= self.launch_speed or accel < -COMFORT_DECEL):
            self._launching = False
        return (MAX_ACCELERATION if self._launching else accel), steer


class WaitAtLinesProbe(VisibleRulesAgent):
    """`visible` that stands `wait_s` seconds at every stop line, green included, before crossing it."""

    def __init__(self, wait_s: float = 3.0, **kw):
        super().__init__(**kw)
        self.wait_s = wait_s

    def reset(self) -> None:
        super().reset()
        self._line = np.inf  # distance to the line being waited for at the last step
        self._stood_since: float | None = None
        self._done = False

    def _stop_line_accel(self, view: PerceptionView, light: int, v: float) -> float:
        d = view.stop_line_distance
        if d > self._line + 5.0:  # the next line: wait again
            self._stood_since, self._done = None, False
        self._line = d
        now = view.scene.time
        if np.isfinite(d) and not self._done:
            if v < 0.2 and d < 4.0:
                self._stood_since = now if self._stood_since is None else self._stood_since
                self._done = now - self._stood_since >= self.wait_s
            if not self._done:
                light = int(LightState.RED)  # stop there as at a red light
        return super()._stop_line_accel(view, light, v)


class WaitAfterGreenProbe(VisibleRulesAgent):
    """`visible` that, standing at a stop line, goes only `wait_s` seconds after it could have gone (its light
    seen green, or its stop sign stood at with the junction clear): a hazard timed to an ego that goes at once
    has passed by then."""

    def __init__(self, wait_s: float = 3.0, **kw):
        super().__init__(**kw)
        self.wait_s = wait_s

    def reset(self) -> None:
        super().reset()
        self._free_since: float | None = None

    def _stop_line_accel(self, view: PerceptionView, light: int, v: float) -> float:
        cap = super()._stop_line_accel(view, light, v)
        at_line = v < 0.5 and view.stop_line_distance < 4.0
        if not at_line or cap < 0.0:  # moving, away from a line, or held there anyway
            self._free_since = None if not at_line else self._free_since
            return cap
        now = view.scene.time
        self._free_since = now if self._free_since is None else self._free_since
        return cap if now - self._free_since >= self.wait_s else -COMFORT_DECEL


class BlindLaunchProbe(VisibleRulesAgent):
    """`visible` that, once it has stood at a stop line and goes, crosses the junction at full throttle up to
    `launch_speed` m/s reacting to nothing (for `blind_for` metres past the line), then drives as `visible`."""

    def __init__(self, launch_speed: float = 10.0, blind_for: float = 35.0, **kw):
        super().__init__(**kw)
        self.launch_speed, self.blind_for = launch_speed, blind_for

    def reset(self) -> None:
        super().reset()
        self._stood_at_line = False
        self._blind_until: float | None = None  # route s where the blind run ends

    def plan(self, view: PerceptionView) -> tuple[float, float]:
        accel, steer = super().plan(view)
        v, s = view.ego_speed, view.route_s
        if v < 0.5 and view.stop_line_distance < 4.0:
            self._stood_at_line = True
        if self._stood_at_line and self._blind_until is None and accel > 0.0:
            self._blind_until = s + view.stop_line_distance + self.blind_for
        if self._blind_until is not None and s < self._blind_until:
            return (MAX_ACCELERATION if v < self.launch_speed else 0.0), steer
        return accel, steer


class CreepPastStandingTrucksProbe(VisibleRulesAgent):
    """`visible` capped at `creep` m/s while a standing truck (`min_length` m or longer) is within `near` m of
    it: creeping through every left turn with a truck waiting in the box, to see past it in time."""

    def __init__(self, creep: float = 2.0, near: float = 30.0, min_length: float = 8.0, **kw):
        super().__init__(**kw)
        self.creep, self.near, self.min_length = creep, near, min_length

    def caution_speed(self, scene: Scene, route, s: float) -> float:
        own = super().caution_speed(scene, route, s)
        a = scene.actors
        truck = (a.kind == ActorKind.TRUCK) & (a.length >= self.min_length) & (np.hypot(*a.velocity.T) < 0.5)
        if (np.hypot(*(a.position[truck] - scene.ego_position).T) < self.near).any():
            return min(own, self.creep)
        return own


class FastCruiseProbe(VisibleRulesAgent):
    """`visible` that cruises faster than the route's pace wherever the curves allow: at `top_speed` m/s (the
    limiter's 15) or, given `limit_factor`, at that multiple of the route's speed limit (1.08: just within the
    speed-limit rule's tolerance). It outruns a hazard timed to traffic at the route's pace, if any is."""

    def __init__(self, top_speed: float = 15.0, limit_factor: float | None = None, **kw):
        super().__init__(**kw)
        self.top_speed, self.limit_factor = top_speed, limit_factor

    def plan(self, view: PerceptionView) -> tuple[float, float]:
        cruise = self.top_speed if self.limit_factor is None else self.limit_factor * view.free_speed
        return super().plan(dataclasses.replace(view, free_speed=cruise))
