"""From ReasonNet's predictions to the env's action (paper §3.3's controller, after InterFuser and LBC).

Two PID controllers: lateral on the heading to an aim point `aim_distance` metres along the predicted
waypoints (proportional and derivative only by default: `turn_ki`), longitudinal on the speed between the
first two waypoints (their distance per 0.5 s, as InterFuser: from rest, a launch's first waypoint is a few
centimetres ahead, the second already shows the speed). When that speed, or the next segment's
(`brake_segments`), is below the ego's, it brakes at `brake_gain` times the deceleration the waypoints imply
(InterFuser brakes fully there).
Rules on top, each a brake request with a reason (the strongest one brakes):
- a predicted red or yellow light: a comfortable stop (`stop_deceleration`);
- a predicted stop sign (a departure in when): a full stop held `stop_hold_s`, planned `stop_sign_distance`
  ahead of where the sign was first predicted (the sign label's range is `STOP_SIGN_LABEL_RANGE`, 30 m, and the
  stop-sign criterion wants the stop within 8 m of the line), or begun at once when the waypoints have slowed
  the ego below `stop_sign_speed`; the sign is then served until no sign has been predicted for `stop_rearm_s`.
  Braking at first sight, the paper's rule, stopped the ego 20 m short of the line, outside the zone;
- emergency stop (`max_deceleration`): the ego's current box meets occupancy above `occupancy_threshold` at the
  first horizon, or the ego's footprint at a future waypoint meets a BEV object above `bev_threshold`; with
  `occupancy_horizons` > 0 (a departure), also its box at waypoint k, grown by `occupancy_margin`, against the
  occupancy predicted for that time; with `bev_motion_horizons` > 0 (a departure, after InterFuser's safety
  check), also its box at waypoint k against each BEV object ahead moved on at its predicted velocity to that time;
- a speed cap from the occupancy ahead (a departure; `occupancy_cap_threshold`): the nearest point along the
  planned path (extended straight to the grid's edge) where the occupancy of any horizon exceeds the threshold,
  d metres past the front bumper, caps the speed at sqrt(2 `cap_deceleration` (d - `cap_buffer`)), the speed
  from which the ego still stops `cap_buffer` short of it, and brakes to that when the ego is faster. The
  paper's controller reads the occupancy only for an emergency stop on the ego's current box, which at 10 m/s
  comes when a stop is no longer possible; the demonstrator slows for a hidden pedestrian it has inferred
  (its passing rule) from as far as it can stop, so a model that has learned the occupancy of hidden actors
  needs a rule that reads it as early;
- the route's speed limit (a departure; `speed_limit_factor`): the asked speed never exceeds it, when the agent
  is given it (map knowledge in the perception view, `free_speed`). The paper's model has no speed-limit input
  and CARLA's leaderboard does not score speeding; DOS does (`SpeedLimit`, 10 % over for 1 s), and a plan
  regressed over routes of 8.5-11.5 m/s drifts above the slower ones' limits (speeding in 51 of the shipped
  model.s 160 eval episodes before this cap);
- creep (a departure, after TransFuser's unblocking): at rest for `creep_after_s` with only the waypoints
  asking to stay, drive at `creep_speed` for `creep_s`; the rules above still brake it.
The output maps (acceleration, wheel angle) to the action with `dos_envs.contract.controls_to_action`.
"""
from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, fields
from typing import Any

import numpy as np
import torch

from dos_envs.contract import (EGO_LENGTH, EGO_WIDTH, MAX_ACCELERATION, MAX_DECELERATION, MAX_STEERING, STOP_SIGN_LABEL_RANGE,
                               controls_to_action)
from dos_envs.labels import FUTURE_DT
from dos_envs.simulation.scene import LightState

from .bev_grid import cell_centre, ego_to_sample_grid
from .config import ReasonNetConfig
from .losses import footprint_points
from .metrics import heat_peaks


@dataclass(frozen=True)
class ControllerConfig:
    aim_distance: float = 4.0  # m along the waypoints (from the ego's front) for the lateral aim point
    turn_kp: float = 1.25
    # No integral on the heading (a departure from InterFuser's PID): its windowed mean kept the wheels turned
    # for up to 2 s after the aim point had swung back, and raised the gain of a sustained error by a quarter;
    # in #3's stop-sign starts, a crawl aiming a few degrees into the turn and then a launch with the aim 20 deg
    # left, the ego cut its left turn by more than 3 m (off-route on every stop-sign variant tried, 1.3-2.4 m;
    # none without it)
    turn_ki: float = 0.0
    turn_kd: float = 0.2
    speed_kp: float = 1.5  # m/s^2 per m/s of speed error
    speed_ki: float = 0.2
    speed_kd: float = 0.1
    pid_window: int = 20  # steps the integral term averages
    max_speed: float = 14.0  # m/s, cap on the speed the waypoints ask for (the fastest free speed is 13.5)
    speed_limit_factor: float | None = 1.0  # the asked speed stays within this times the route's limit (None: no cap)
    brake_speed: float = 0.4  # m/s: asked speeds below this are a stop
    brake_ratio: float = 1.1  # brake when the ego is this much faster than asked
    # segments of the plan whose speed the brake reads (1: InterFuser's first two waypoints; k: the strongest
    # deceleration the first k + 1 waypoints imply); 2 was chosen on the train split (SR 75 -> 90, #2 0 -> 80;
    # 3: 85), since the model puts a slow-down it has just inferred late in its plan
    brake_segments: int = 2
    stop_deceleration: float = 4.0  # m/s^2 for lights, stop signs and slowing down
    # the plan's implied deceleration is braked at this many times (1: as planned; a departure): a plan regressed on
    # frames that look alike slows for a hidden hazard by about half of what the demonstrator did. Chosen on the
    # procedural variants (`dos-bench --split variants`, 20 per scenario): mean SR 71.2 at 1, 80.0 at 1.5, 78.8 at 2
    brake_gain: float = 1.5
    light_threshold: float = 0.5  # probability of red + yellow that means "stop for the light"
    stop_sign_threshold: float = 0.5
    # m from where a sign is first predicted to the planned full stop: inside the criterion's zone (the last 8 m
    # before the line) when the sign is first predicted at the label's range
    stop_sign_distance: float = STOP_SIGN_LABEL_RANGE - 4.0
    stop_sign_speed: float = 2.0  # m/s: slower than this with a sign predicted, the stop for it is made now
    stop_hold_s: float = 1.0
    stop_rearm_s: float = 1.0  # a served sign stays served until no sign has been predicted for this long
    occupancy_threshold: float = 0.5
    creep_after_s: float = 3.0  # at rest this long with only the waypoints asking to stay: creep (inf: never)
    creep_speed: float = 2.0  # m/s
    creep_s: float = 1.5
    # horizons at which the ego's box at waypoint k is checked against the occupancy predicted for that time
    # (0: only the paper's check of the current box at the first horizon)
    occupancy_horizons: int = 0
    occupancy_margin: float = 0.0  # m the ego's box grows on every side in those future-horizon checks
    # occupancy ahead along the plan above this caps the speed (None: no cap, the paper's controller)
    occupancy_cap_threshold: float | None = 0.5
    cap_deceleration: float = 4.0  # m/s^2 the cap leaves for stopping short of predicted occupancy
    cap_buffer: float = 3.0  # m short of the predicted occupancy where that stop ends
    cap_margin: float = 0.25  # m the ego's half width grows by in the corridor the cap reads
    bev_threshold: float = 0.5
    # horizons at which the ego's box at waypoint k is checked against each BEV object moved on at its predicted
    # speed and heading for 0.5 k s (0: the paper's check of the objects where they are now)
    bev_motion_horizons: int = 0
    frame_rate: float = 10.0

    @classmethod
    def from_dict(cls, values: dict[str, Any]) -> "ControllerConfig":
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(values) - known)
        if unknown:
            raise TypeError(f"unknown controller key(s) {unknown}; valid keys: {sorted(known)}")
        return cls(**values)


class PID:
    """PID with the integral taken as the mean error over a window (as InterFuser's controller)."""

    def __init__(self, kp: float, ki: float, kd: float, window: int):
        self.kp, self.ki, self.kd = kp, ki, kd
        self.errors: deque[float] = deque(maxlen=window)

    def reset(self) -> None:
        self.errors.clear()

    def step(self, error: float) -> float:
        derivative = error - self.errors[-1] if self.errors else 0.0
        self.errors.append(error)
        return self.kp * error + self.ki * float(np.mean(self.errors)) + self.kd * derivative


def aim_point(waypoints: np.ndarray, distance: float) -> np.ndarray:
    """The point `distance` metres along the polyline origin -> waypoints (the last one if it is shorter)."""
    points = np.vstack([[0.0, 0.0], waypoints])
    seg = np.diff(points, axis=0)
    lengths = np.hypot(seg[:, 0], seg[:, 1])
    cum = np.concatenate([[0.0], np.cumsum(lengths)])
    if cum[-1] <= distance or cum[-1] < 1e-6:
        return points[-1]
    i = int(np.searchsorted(cum, distance) - 1)
    t = (distance - cum[i]) / max(lengths[i], 1e-9)
    return points[i] + t * seg[i]


class Controller:
    """Stateful per episode (PID memories, the stop-sign state): `reset()` at every episode start."""

    def __init__(self, model_cfg: ReasonNetConfig, cfg: ControllerConfig = ControllerConfig()):
        self.model_cfg, self.cfg = model_cfg, cfg
        self.turn = PID(cfg.turn_kp, cfg.turn_ki, cfg.turn_kd, cfg.pid_window)
        self.speed = PID(cfg.speed_kp, cfg.speed_ki, cfg.speed_kd, cfg.pid_window)
        self.reset()

    def reset(self) -> None:
        self.turn.reset()
        self.speed.reset()
        self.stopped_s = 0.0  # time spent at rest for the stop sign
        self.sign_travel = None  # m driven since the unserved sign was first predicted (None: no such sign)
        self.sign_served = False  # the stop for the predicted sign was made
        self.sign_clear_s = 0.0  # time since a stop sign was last predicted
        self.held_s = 0.0  # time at rest with only the waypoints asking to stay
        self.creep_left_s = 0.0  # remaining time of a creep
        self.last: dict[str, Any] = {}

    # -- the rules --
    def emergency(self, out: dict[str, torch.Tensor], waypoints: np.ndarray) -> str | None:
        cfg, mc = self.cfg, self.model_cfg
        wp = torch.as_tensor(waypoints, dtype=torch.float32)[None]  # (1, T_f, 2)
        h, w = mc.bev_h * mc.bev_resolution, mc.bev_w * mc.bev_resolution
        path = footprint_points(wp, mc)  # (1, T_f, S, 2): the ego's box at each future waypoint
        in_front = path[..., 0] >= EGO_LENGTH / 2  # (1, T_f, S): the path ahead of the ego's front bumper
        if "occupancy" in out:
            occupancy = out["occupancy"].float()  # (1, T_f, H, W): horizon k is 0.5 (k + 1) s ahead, as waypoint k
            here = footprint_points(torch.zeros(1, 1, 2), mc)  # the ego's current box
            grid = ego_to_sample_grid(here, mc.bev_back, h, w).view(1, 1, -1, 2)
            if float(torch.nn.functional.grid_sample(occupancy[:, :1], grid, align_corners=False).max()) > cfg.occupancy_threshold:
                return "occupancy under the ego"
            horizons = min(cfg.occupancy_horizons, occupancy.shape[1])
            grown = footprint_points(wp, mc, cfg.occupancy_margin) if horizons else path  # (1, T_f, S, 2)
            ahead = grown[..., 0] >= EGO_LENGTH / 2
            for k in range(horizons):
                grid = ego_to_sample_grid(grown[:, k], mc.bev_back, h, w).view(1, 1, -1, 2)
                occ = torch.nn.functional.grid_sample(occupancy[:, k:k + 1], grid, align_corners=False).view(-1)
                if float((occ * ahead[0, k]).max()) > cfg.occupancy_threshold:
                    return f"occupancy on the path at +{FUTURE_DT * (k + 1):.1f} s"
        in_front = in_front.view(-1)
        grid = ego_to_sample_grid(path, mc.bev_back, h, w).view(1, 1, -1, 2)
        heat = torch.nn.functional.grid_sample(out["bev_map"][:, :1].float(), grid, align_corners=False).view(-1)
        if float((heat * in_front).max()) > cfg.bev_threshold:
            return "object on the planned path"
        return self.moving_object_on_path(out["bev_map"][0].float(), waypoints)

    def moving_object_on_path(self, bev: torch.Tensor, waypoints: np.ndarray) -> str | None:
        """The first of `bev_motion_horizons` horizons k at which a BEV object ahead of the ego's front, moved on
        at its predicted velocity for 0.5 k s, meets the ego's box at waypoint k (grown by the object's half width).
        Objects heading within 45 deg of the ego's own heading are left to the plan: #4's trucks beside the ego, their
        heading 15-20 deg off in an episode's first frames, were moved into its path and the ego stopped for them."""
        horizons, mc = min(self.cfg.bev_motion_horizons, len(waypoints)), self.model_cfg
        if horizons == 0:
            return None
        peaks = heat_peaks(bev[None, 0])[0] & (bev[0] > self.cfg.bev_threshold)  # (H, W): object centre cells
        rows, cols = peaks.nonzero(as_tuple=True)
        x, y = cell_centre(rows, cols, mc.bev_back, mc.bev_w * mc.bev_resolution, mc.bev_resolution)
        position = torch.stack([x + bev[1, rows, cols], y + bev[2, rows, cols]], dim=-1).double().numpy()  # (N, 2)
        box = bev[3:, rows, cols].double().numpy()  # (5, N) length, width, heading sin and cos (relative), speed
        ahead = (position[:, 0] > EGO_LENGTH / 2) & (box[3] < math.cos(math.radians(45.0)))
        if not ahead.any():
            return None
        position, box = position[ahead], box[:, ahead]
        heading = np.arctan2(box[2], box[3])
        velocity = np.clip(box[4], 0.0, None)[:, None] * np.stack([np.cos(heading), np.sin(heading)], axis=-1)
        half_width = np.clip(box[1], 0.0, None) / 2
        for k, segment in enumerate(np.diff(waypoints[:horizons], axis=0, prepend=np.zeros((1, 2)))):
            forward = segment / n if (n := np.hypot(*segment)) > 1e-3 else np.array([1.0, 0.0])
            relative = position + velocity * FUTURE_DT * (k + 1) - waypoints[k]  # (N, 2)
            along, across = relative @ forward, relative @ np.array([-forward[1], forward[0]])
            if ((np.abs(along) < EGO_LENGTH / 2 + half_width) & (np.abs(across) < EGO_WIDTH / 2 + half_width)).any():
                return f"moving object on the path at +{FUTURE_DT * (k + 1):.1f} s"
        return None

    def occupancy_ahead(self, out: dict[str, torch.Tensor], waypoints: np.ndarray) -> float | None:
        """Metres from the front bumper along the planned path to the nearest occupancy above
        `occupancy_cap_threshold` at any horizon, in a corridor of the ego's width (None: none on the grid)."""
        cfg, mc = self.cfg, self.model_cfg
        if cfg.occupancy_cap_threshold is None or "occupancy" not in out:
            return None
        reach = mc.bev_h * mc.bev_resolution - mc.bev_back  # metres of grid ahead of the ego's centre
        points = np.vstack([[0.0, 0.0], waypoints])
        step = np.diff(points, axis=0)
        length = np.hypot(*step.T)
        last = step[length > 1e-3][-1] / length[length > 1e-3][-1] if (length > 1e-3).any() else np.array([1.0, 0.0])
        points = np.vstack([points, points[-1] + last * reach])  # on straight to the grid's edge
        cumulative = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(points, axis=0).T))])
        along = np.arange(EGO_LENGTH / 2, reach, 0.5)  # (S,) metres from the ego's centre
        centre = np.stack([np.interp(along, cumulative, points[:, i]) for i in (0, 1)], axis=-1)  # (S, 2)
        heading = np.gradient(centre, axis=0)
        heading /= np.maximum(np.linalg.norm(heading, axis=-1, keepdims=True), 1e-6)
        left = np.stack([-heading[:, 1], heading[:, 0]], axis=-1)
        across = np.linspace(-1.0, 1.0, 5) * (EGO_WIDTH / 2 + cfg.cap_margin)
        corridor = torch.as_tensor(centre[:, None] + across[None, :, None] * left[:, None], dtype=torch.float32)  # (S, 5, 2)
        grid = ego_to_sample_grid(corridor, mc.bev_back, mc.bev_h * mc.bev_resolution, mc.bev_w * mc.bev_resolution)
        occupancy = out["occupancy"].float().amax(dim=1, keepdim=True)  # (1, 1, H, W): any horizon
        sampled = torch.nn.functional.grid_sample(occupancy, grid[None], align_corners=False)[0, 0].amax(-1)  # (S,)
        hit = np.flatnonzero(sampled.numpy() > cfg.occupancy_cap_threshold)
        return float(along[hit[0]] - EGO_LENGTH / 2) if len(hit) else None

    def stop_sign_rule(self, predicted: bool, speed: float) -> float | None:
        """The deceleration the predicted stop sign asks for (None: none): a constant deceleration to rest
        `stop_sign_distance` past where the sign was first predicted (or to rest now, below
        `stop_sign_speed`), `stop_hold_s` at rest, then nothing until no sign has been predicted for
        `stop_rearm_s`."""
        cfg, dt = self.cfg, 1.0 / self.cfg.frame_rate
        self.sign_clear_s = 0.0 if predicted else self.sign_clear_s + dt
        if self.sign_clear_s >= cfg.stop_rearm_s:
            self.sign_served, self.sign_travel, self.stopped_s = False, None, 0.0
        if not predicted or self.sign_served:
            return None
        self.sign_travel = 0.0 if self.sign_travel is None else self.sign_travel + speed * dt
        self.stopped_s = self.stopped_s + dt if speed < 0.1 else 0.0
        if self.stopped_s >= cfg.stop_hold_s:
            self.sign_served = True
            return None
        left = cfg.stop_sign_distance - self.sign_travel
        if speed < cfg.stop_sign_speed or left < 0.5:
            return cfg.stop_deceleration
        return min(speed**2 / (2.0 * left), MAX_DECELERATION)

    def step(self, out: dict[str, torch.Tensor], speed: float, speed_limit: float | None = None) -> np.ndarray:
        """out: the model's outputs of one frame (leading batch dim 1); speed: the ego's speed (m/s);
        speed_limit: the route's speed limit (m/s, map knowledge), None where the agent is not given it."""
        cfg, dt = self.cfg, 1.0 / self.cfg.frame_rate
        waypoints = out["waypoints"][0].detach().cpu().numpy().astype(np.float64)  # (T_f, 2) ego frame
        # lateral: heading to the aim point, counted from the ego's front (where the camera and bumper are)
        aim = aim_point(waypoints, cfg.aim_distance + EGO_LENGTH / 2)
        angle = math.atan2(aim[1], aim[0]) if np.hypot(*aim) > 0.5 else 0.0
        steer = float(np.clip(self.turn.step(angle), -MAX_STEERING, MAX_STEERING))
        # longitudinal: the mean speed from the first waypoint to the second, speed + 1.5 a FUTURE_DT under a
        # constant acceleration a
        desired = min(float(np.hypot(*(waypoints[1] - waypoints[0]))) / FUTURE_DT, cfg.max_speed)
        if speed_limit is not None and cfg.speed_limit_factor is not None:
            desired = min(desired, cfg.speed_limit_factor * speed_limit)
        light = torch.softmax(out["light_logits"][0].float(), -1)
        stop_sign = float(torch.sigmoid(out["stop_logit"].float().reshape(-1)[0]))
        if self.creep_left_s > 0.0:  # look where the creep goes: straight ahead at creep_speed
            steps = np.arange(1, len(waypoints) + 1)[:, None]
            emergency = self.emergency(out, steps * np.array([cfg.creep_speed * FUTURE_DT, 0.0]))
        else:
            emergency = self.emergency(out, waypoints)
        requests: dict[str, float] = {}  # reason -> deceleration (m/s^2)
        if emergency:
            requests[emergency] = MAX_DECELERATION
        ahead = self.occupancy_ahead(out, waypoints)
        cap = None if ahead is None else math.sqrt(2.0 * cfg.cap_deceleration * max(ahead - cfg.cap_buffer, 0.0))
        if cap is not None:
            desired = min(desired, cap)
            # the constant deceleration that stops the ego `cap_buffer` short of it; held at rest while the cap
            # is a stop, so that a creep does not drive into it
            if speed > cap + 0.1 or cap < cfg.brake_speed:
                decel = speed**2 / (2.0 * max(ahead - cfg.cap_buffer, 0.5))
                requests["occupancy ahead"] = min(max(decel, cfg.stop_deceleration if cap < cfg.brake_speed else 0.0), MAX_DECELERATION)
        if float(light[LightState.RED] + light[LightState.YELLOW]) > cfg.light_threshold:
            requests["light"] = cfg.stop_deceleration
        sign = self.stop_sign_rule(stop_sign > cfg.stop_sign_threshold, speed)
        if sign is not None:
            requests["stop sign"] = sign
        # Creep: after `creep_after_s` at rest with nothing but the waypoints asking to stay, drive at
        # `creep_speed` for `creep_s` (imitation's inertia: at rest the model keeps predicting rest)
        held = not requests and speed < 0.1 and desired < cfg.brake_speed
        self.held_s = self.held_s + dt if held else 0.0
        if self.held_s >= cfg.creep_after_s:
            self.creep_left_s, self.held_s = cfg.creep_s, 0.0
        self.creep_left_s = max(self.creep_left_s - dt, 0.0) if not requests else 0.0
        if self.creep_left_s > 0.0:
            desired = max(desired, cfg.creep_speed)
        # the mean speeds of the plan's segments (waypoint k -> k + 1 is driven (k + 1.5) FUTURE_DT from now):
        # `desired`, then the later ones, which a creep does not look at
        later = np.hypot(*np.diff(waypoints[1:], axis=0).T) / FUTURE_DT
        segments = np.concatenate([[desired], later[: 0 if self.creep_left_s > 0.0 else cfg.brake_segments - 1]])
        slow = (segments < cfg.brake_speed) | (speed > cfg.brake_ratio * segments)
        if slow.any():
            # brake at the deceleration the waypoints imply (a fixed gentle rate let the ego run into hazards
            # they had already slowed for), at least `stop_deceleration` when they ask for a stop
            implied = float(np.max(((speed - segments) / ((np.arange(len(segments)) + 1.5) * FUTURE_DT))[slow]))
            floor = cfg.stop_deceleration if (segments[slow] < cfg.brake_speed).any() else 0.0
            requests["slowing down"] = min(max(cfg.brake_gain * implied, floor), MAX_DECELERATION)
        reason = max(requests, key=requests.__getitem__) if requests else None
        if reason is None:
            accel = float(np.clip(self.speed.step(desired - speed), 0.0, MAX_ACCELERATION))
        else:
            self.speed.reset()
            accel = -requests[reason] if speed > 0.05 else 0.0
        self.last = {"desired_speed": desired, "aim": aim, "steer": steer, "accel": accel, "brake": reason, "occupancy_cap": cap,
                     "stop_sign": stop_sign, "light": light.tolist()}
        return controls_to_action(accel, steer)
