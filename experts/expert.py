"""The rule-based expert: `RuleAgent` plans on the view its agent is handed, and `PrivilegedExpert`, the
benchmark's expert, is it on the privileged view (the true state of every actor, hidden ones included).

Lateral: pure pursuit on the route. Longitudinal: the highest acceleration among a few candidates whose
roll-out along the route (4 s) keeps the ego's safety box clear of every actor's constant-velocity
prediction (and, for moving vehicles, of the same vehicle speeding up), capped by the route's curvature
speed, red lights and stop signs (IDM-style stopping at the line). This yields to pedestrians, oncoming
traffic on the unprotected left turn and red-light runners with one rule, and drives at the free-flow
speed otherwise.
"""
from __future__ import annotations

from typing import Any

import numpy as np

from dos_envs.agent import Agent
from dos_envs.contract import (COMFORT_DECEL, EGO_LENGTH, EGO_WIDTH, LATERAL_ACCEL, LINE_EASE_DECEL,
                               MAX_DECELERATION, PEDESTRIAN_LATERAL, controls_to_action)
from dos_envs.simulation.geometry import box_corners, boxes_overlap
from dos_envs.simulation.path import Path
from dos_envs.simulation.scene import ActorKind, LightState, Scene
from dos_envs.views import PerceptionView, PrivilegedView

HORIZON = np.arange(0.0, 4.01, 0.25)  # roll-out times [s]
CANDIDATE_ACCELS = np.array([2.0, 1.0, 0.5, 0.0, -1.0, -2.0, -3.0, -4.5, -6.0, -8.0])  # [m/s^2]
PASS_SPEED = 4.0  # [m/s] from which the ego stops within about a metre
# [m/s^2] a moving vehicle is also predicted speeding up at this rate (a car approaching a junction may
# well do so), so that the ego does not enter a conflict it could clear only if the car keeps its speed
OTHERS_SPEED_UP = 2.0
JUNCTION_REACH = 10.0  # [m] a junction's box, about: its centre this far past the stop line, this radius


def pass_slowly(points: np.ndarray, route: Path, s: float, lateral: float, speed: float,
                lead: float | np.ndarray = 5.0) -> float:
    """Speed cap that brakes comfortably to `speed` `lead` metres before any of `points` within `lateral`
    of the route ahead, and holds it while passing."""
    if len(points) == 0:
        return np.inf
    s_pt, lat = route.project(points)
    ahead = s_pt - s
    near = (np.abs(lat) < lateral) & (ahead > -3.0)
    if not near.any():
        return np.inf
    d = np.maximum((ahead - lead)[near], 0.0)
    return float(np.sqrt(speed**2 + 2 * 2.5 * d).min())


class RuleAgent(Agent):
    """The expert's rules over the view the agent is entitled to (`Agent.view`): the privileged view for the
    expert, the perception view for the rule baselines. The planner reads only the attributes both views
    share (scene, route, route_s, ego_speed, free_speed, light_state, stop_line_distance, stop_sign)."""

    def __init__(self, lookahead: float = 6.0, margin: float = 0.6):
        self.lookahead = lookahead
        self.margin = margin
        self.reset()

    def reset(self) -> None:
        self._stopped_at_sign = False

    def act(self, obs: dict, info: dict[str, Any]) -> np.ndarray:
        accel, steer = self.plan(self.view(info))
        return controls_to_action(accel, steer)

    # -- planning -------------------------------------------------------------------------------------
    def perceive(self, view: PrivilegedView | PerceptionView) -> tuple[Scene, int]:
        """The scene this agent plans on and the light state it believes in: the view's own. The reasoning
        baselines override this to add what memory and inference give them."""
        return view.scene, view.light_state

    def plan(self, view: PrivilegedView | PerceptionView) -> tuple[float, float]:
        scene, light = self.perceive(view)
        route: Path = view.route
        s, v = view.route_s, view.ego_speed
        steer = self._pursuit(scene, route, s, v)
        v_ref = min(self._speed_limit(route, s, view.free_speed), self.caution_speed(scene, route, s))
        a_max = float(np.clip(2.0 * (v_ref - v), -COMFORT_DECEL, 2.0))
        a_max = min(a_max, self._stop_line_accel(view, light, v))
        return self._safe_accel(scene, route, s, v, v_ref, a_max), steer

    def caution_speed(self, scene: Scene, route: Path, s: float) -> float:
        """Pass pedestrians standing in the roadway next to the route (e.g. between parked cars) slowly."""
        peds = scene.actors.kind == ActorKind.PEDESTRIAN
        return pass_slowly(scene.actors.position[peds], route, s, PEDESTRIAN_LATERAL, PASS_SPEED)

    def _pursuit(self, scene: Scene, route: Path, s: float, v: float) -> float:
        ld = max(self.lookahead, 0.9 * v)
        x, y = scene.to_ego_frame(route.position(s + ld))
        curvature = 2.0 * y / (x * x + y * y + 1e-6)
        return float(np.arctan(curvature * EGO_LENGTH))

    @staticmethod
    def _speed_limit(route: Path, s: float, free_speed: float) -> float:
        """Free-flow speed, lowered ahead of curves so that the ego can brake comfortably into them."""
        ds = np.arange(0.0, 40.0, 2.0)
        _, h = route.poses(s + ds)
        curvature = np.abs(np.angle(np.exp(1j * np.diff(h)))) / 2.0
        v_curve = np.sqrt(LATERAL_ACCEL / np.maximum(curvature, 1e-4))
        v_ok = np.sqrt(v_curve**2 + 2 * COMFORT_DECEL * ds[1:])
        return float(min(free_speed, v_ok.min()))

    def _stop_line_accel(self, view: PrivilegedView | PerceptionView, light: int, v: float) -> float:
        """Acceleration cap that stops the ego's front at the next stop line when it must stop there."""
        d = view.stop_line_distance - 0.5
        if not np.isfinite(d):
            return np.inf
        must_stop = light == LightState.RED or (light == LightState.YELLOW and d > v * v / (2 * COMFORT_DECEL))
        if view.stop_sign:
            if v < 0.2 and d < 4.0:
                self._stopped_at_sign = True
            must_stop = must_stop or not self._stopped_at_sign or (d < 4.0 and self._junction_busy(view, d))
        else:  # past it (the view shows a sign only within 30 m of its line): the next sign is a new one
            self._stopped_at_sign = False
        if not must_stop or d < -0.5 or d > v * v / (2 * LINE_EASE_DECEL) + 10.0:  # no stop needed, passed, or still far
            return np.inf
        if d <= 0.3:
            return -MAX_DECELERATION
        if v < 1.0 and d > 2.0:  # stopped short of the line: creep up to it
            return 0.5
        return float(max(-v * v / (2 * d), -MAX_DECELERATION))  # constant deceleration that ends at the line

    @staticmethod
    def _junction_busy(view: PrivilegedView | PerceptionView, d: float) -> bool:
        """A vehicle moving in the junction past the stop line: at a stop sign the ego goes only once the box
        is clear (an all-way stop's rule), since a vehicle turning in it may turn into the ego's way."""
        actors = view.scene.actors
        vehicles = (actors.kind == ActorKind.CAR) | (actors.kind == ActorKind.TRUCK)
        moving = np.hypot(*actors.velocity.T) > 0.5
        centre = view.route.position(view.route_s + EGO_LENGTH / 2 + d + JUNCTION_REACH)
        inside = np.hypot(*(actors.position - centre).T) < JUNCTION_REACH
        return bool((vehicles & moving & inside).any())

    def _safe_accel(self, scene: Scene, route: Path, s: float, v: float, v_ref: float, a_max: float) -> float:
        """Highest candidate acceleration (<= a_max) whose roll-out stays clear of every predicted actor."""
        cands = np.unique(np.r_[np.minimum(CANDIDATE_ACCELS, a_max), a_max])[::-1]
        cands = cands[np.isfinite(cands)]
        cands = cands[cands >= -MAX_DECELERATION]
        t = HORIZON
        # ego roll-out along the route: s(t), v(t) with 0 <= v <= max(v_ref, v)
        v_cap = max(v_ref, v)
        vt = np.clip(v + cands[:, None] * t[None], 0.0, v_cap)  # (A, T)
        st = s + np.concatenate([np.zeros((len(cands), 1)), np.cumsum((vt[:, 1:] + vt[:, :-1]) / 2 * np.diff(t), 1)], 1)
        actors = scene.actors
        relevant = (actors.kind != ActorKind.TRAFFIC_LIGHT) & (actors.kind != ActorKind.STOP_SIGN)
        near = np.hypot(*(actors.position - scene.ego_position).T) < 15.0 + v_cap * t[-1] + 20.0
        idx = np.nonzero(relevant & near)[0]
        if len(idx) == 0:
            return float(cands[0])
        a = actors.subset(idx)
        # predicted actor boxes (T, N), pedestrians grown for their unpredictability
        grow = np.where(a.kind == ActorKind.PEDESTRIAN, 0.8, 0.3)
        speed = np.hypot(*a.velocity.T)
        pos_t = a.position[None] + a.velocity[None] * t[:, None, None]  # (T, N, 2)
        faster = np.nonzero((a.kind != ActorKind.PEDESTRIAN) & (speed > 2.0))[0]
        if len(faster):  # the speeding-up hypothesis: extra actors along the same headings
            extra = 0.5 * OTHERS_SPEED_UP * t**2  # (T,)
            unit = a.velocity[faster] / speed[faster, None]
            pos_t = np.concatenate([pos_t, pos_t[:, faster] + extra[:, None, None] * unit[None]], 1)
            a, grow = a.subset(np.r_[np.arange(len(a.kind)), faster]), np.r_[grow, grow[faster]]
        length, width = a.length + grow, a.width + grow
        # ego boxes along the roll-out (A, T), lengthened ahead by a speed-dependent safety distance
        centres, heads = route.poses(st)
        front_extra = 1.0 + 0.35 * vt
        centres = centres + np.stack([np.cos(heads), np.sin(heads)], -1) * (front_extra / 2)[..., None]
        ego_len, ego_wid = EGO_LENGTH + front_extra, EGO_WIDTH + self.margin
        # broad phase on bounding circles, exact oriented-box test only for the pairs that may touch
        r_ego = np.hypot(ego_len, ego_wid) / 2  # (A, T)
        r_act = np.hypot(length, width) / 2  # (N,)
        dist = np.linalg.norm(centres[:, :, None] - pos_t[None], axis=-1)  # (A, T, N)
        close = dist < r_ego[..., None] + r_act[None, None]
        hit = np.zeros_like(close)
        if close.any():
            ai, ti, ni = np.nonzero(close)
            ego_c = box_corners(centres[ai, ti], heads[ai, ti], ego_len[ai, ti], np.full(len(ai), ego_wid))
            act_c = box_corners(pos_t[ti, ni], a.heading[ni], length[ni], width[ni])
            hit[ai, ti, ni] = boxes_overlap(ego_c, act_c)
        # only actors ahead can be avoided by braking; one behind us must not freeze the plan. A vehicle in the
        # lane beside, going our way, can be let by: braking is how the ego merges behind it (a lane change)
        local = scene.to_ego_frame(a.position)
        ahead = local[:, 0] > EGO_LENGTH / 2 - 0.5
        alongside = np.abs(np.angle(np.exp(1j * (a.heading - scene.ego_heading)))) < 0.35
        beside = (a.kind != ActorKind.PEDESTRIAN) & alongside & (np.abs(local[:, 1]) > 2.0) & (local[:, 0] > -12.0)
        hit &= (ahead | beside)[None, None, :]
        safe = ~hit.any(axis=(1, 2))
        if safe.any():
            return float(cands[np.argmax(safe)])
        return -MAX_DECELERATION


class PrivilegedExpert(RuleAgent):
    """The rules on `info["privileged"]` (ground truth, hidden actors included); needs no sensors."""

    privileged = True
    env_config = {"sensors": {"enabled": False}}
