"""The driver model of a world's vehicles (README, "Not CARLA"): each follows its path with IDM longitudinal
control whose gaps are bumper to bumper (both vehicles' real lengths), stops at red lights, at yellows it can
stop for and at stop signs it has not stood at, and yields to anything in, or predicted within 2 s to enter,
its corridor. highway-env keeps its driver model in its vehicle classes; here one `DriverModel` drives all of
a world's vehicles in a step, so that their corridor search is one compiled loop over (driver, obstacle)
pairs."""
from __future__ import annotations

import math
from typing import NamedTuple

import numba
import numpy as np

from dos_envs.simulation.actors import CAR_SIZE, ActorRegistry, EgoVehicle, MovingActor, Present
from dos_envs.simulation.path import PathBundle, bundle_pose
from dos_envs.simulation.scene import LightState
from dos_envs.simulation.signals import Signals

LOOKAHEAD = 50.0  # [m] how far ahead vehicles look for obstacles
HORIZONS = np.array([0.0, 1.0, 2.0])  # [s] an obstacle now and predicted at constant velocity
CORRIDOR_OFFSETS = np.arange(-2.0, LOOKAHEAD, 1.0)  # [m] a driver's corridor samples, along its path from it


class Obstacles(NamedTuple):
    """Every actor that can block a vehicle, ego first, as they stand at the start of a step. Parked vehicles
    stand in parking lanes, which no vehicle's lane corridor reaches (tests/test_town.py checks every parked
    vehicle of the DOS streets and the town), so they are left out: a town has hundreds."""

    position: np.ndarray  # (M, 2)
    heading: np.ndarray  # (M,)
    speed: np.ndarray  # (M,)
    size: np.ndarray  # (M, 3)

    @classmethod
    def of(cls, ego: EgoVehicle, present: Present) -> Obstacles:
        pos = np.concatenate([ego.position[None], present.position])
        hd = [ego.heading] + [a.heading for a in present.actors]
        sp = [ego.speed] + [a.speed for a in present.actors]
        size = [CAR_SIZE] + [a.size for a in present.actors]
        return cls(pos, np.array(hd), np.array(sp), np.array(size))


def idm_acceleration(actor: MovingActor, gap: float, leader_speed: float) -> float:
    """IDM's acceleration toward the actor's target speed, behind a leader `gap` metres ahead (bumper to
    bumper; inf: none) moving at `leader_speed`, no harder than the actor's `max_decel`."""
    v, v0 = actor.speed, actor.target_speed
    acc = actor.max_accel * (1 - (v / max(v0, 0.1)) ** 4)
    if math.isfinite(gap):
        dv = v - leader_speed
        s_star = actor.min_gap + v * actor.headway + v * dv / (2 * math.sqrt(actor.max_accel * actor.comfort_decel))
        acc -= actor.max_accel * (max(s_star, actor.min_gap) / max(gap, 0.1)) ** 2
    return float(max(acc, -actor.max_decel))


class DriverModel:
    """Drives a world's vehicles: `drive` sets the speed of each vehicle that drives this step from the
    nearest obstacle in its corridor and the first stop line it must stop at."""

    def __init__(self, actors: ActorRegistry, signals: Signals):
        self.actors, self.signals = actors, signals
        self._paths: tuple[dict[int, int], PathBundle] | None = None  # the moving actors' paths, bundled once

    def drive(self, drivers: list[MovingActor], rows: list[int], obstacles: Obstacles, now: float, dt: float) -> None:
        """Accelerate each of `drivers` (rows `rows` of `obstacles`) for `dt` seconds from time `now`."""
        gaps, lead_speeds = self._leader_gaps(drivers, rows, obstacles)
        for a, gap, lead_v in zip(drivers, gaps, lead_speeds):
            stop = self._stop_gap(a, now)
            if stop < gap:
                gap, lead_v = stop, 0.0
            a.speed = max(a.speed + idm_acceleration(a, gap, lead_v) * dt, 0.0)

    def _leader_gaps(self, drivers: list[MovingActor], rows: list[int], obstacles: Obstacles):
        """Bumper-to-bumper gap and along-path speed of the nearest obstacle in each driver's corridor ahead,
        now or predicted (constant velocity) within 2 s. Each corridor is the driver's path sampled every
        metre over the next LOOKAHEAD metres; `rows` are the drivers' rows in `obstacles`. Only (driver,
        obstacle) pairs that can meet are evaluated: an obstacle farther from the driver than the corridor's
        reach plus its own 2 s of travel cannot be in it, so the cull changes no result (and keeps a town's
        traffic from costing drivers x obstacles). The pairs are one compiled loop (`_nearest_in_corridors`)."""
        if self._paths is None:  # every vehicle's path, once (actors never join a world after it is built)
            moving = self.actors.moving
            self._paths = {id(a): k for k, a in enumerate(moving)}, PathBundle([a.path for a in moving])
        index, bundle = self._paths
        pos, hd, sp, size = obstacles
        path = np.array([index[id(d)] for d in drivers])
        rows = np.asarray(rows)
        reach = LOOKAHEAD + 15.0 + sp * HORIZONS[-1]  # (M,) corridor length, its width and 2 s of travel
        yields = np.array([d.yields and d.s >= d.blind_until_s for d in drivers])
        own = np.array([(d.s, d.size[0], d.size[1] / 2, d.speed) for d in drivers]).reshape(-1, 4)  # s, length, half width, speed
        gaps, lead_speeds = np.full(len(drivers), np.inf), np.zeros(len(drivers))
        _nearest_in_corridors(path, *bundle.arrays(), CORRIDOR_OFFSETS, rows, yields, own, pos, hd, np.cos(hd),
                              np.sin(hd), sp, size, reach, HORIZONS, gaps, lead_speeds)
        return np.maximum(gaps, 0.0), np.maximum(lead_speeds, 0.0)

    def _stop_gap(self, actor: MovingActor, now: float) -> float:
        """Gap to the first stop line this vehicle must stop at (red, catchable yellow, unserved stop sign)."""
        front = actor.s + actor.size[0] / 2
        for s_line, approach in actor.stop_points:
            d = s_line - front
            if d < -1.0:
                continue
            if approach in self.signals.stop_sign_approaches and approach not in actor.stopped_at_sign:
                if actor.speed < 0.3 and d < 3.0:
                    actor.stopped_at_sign.add(approach)
                    continue
                return max(d, 0.0)
            if not actor.obeys_lights:
                continue
            state = self.signals.light_state(approach, now)
            if state == LightState.RED or (state == LightState.YELLOW and d > actor.speed**2 / (2 * actor.comfort_decel)):
                return max(d, 0.0)
        return np.inf


@numba.njit(cache=True)
def _nearest_in_corridors(path, first, last, shift, starts, s0, axis, direction, heading, offsets, rows, yields, own,
                          pos, hd, cos_hd, sin_hd, sp, size, reach, horizons, gaps, lead_speeds):
    """`DriverModel._leader_gaps`'s pair loop: for each yielding driver d (row rows[d] of pos, hd, sp, size; path
    path[d] of the PathBundle whose arrays follow; own (D, 4): path s, length, half width, speed), its corridor
    sampled at `offsets` along its path, then the smallest gap to an obstacle m within reach[m] of it whose box,
    now or at a horizon, lies across the corridor sample nearest to it; the first of equal gaps in
    (horizon, m) order. Writes gaps[d] and the obstacle's speed along the corridor (now; 0 for a predicted
    one) into lead_speeds[d]."""
    n_off = offsets.size
    px, py, ph = np.empty(n_off), np.empty(n_off), np.empty(n_off)
    for d in range(rows.size):
        if not yields[d]:
            continue
        r = rows[d]
        s, length, half_width, speed = own[d, 0], own[d, 1], own[d, 2], own[d, 3]
        for j in range(n_off):
            px[j], py[j], ph[j] = bundle_pose(path[d], s + offsets[j], first, last, shift, starts, s0, axis,
                                              direction, heading)
        for h in range(horizons.size):
            t = horizons[h]
            for m in range(pos.shape[0]):
                ax, ay = pos[r, 0] - pos[m, 0], pos[r, 1] - pos[m, 1]
                if m == r or not math.sqrt(ax * ax + ay * ay) < reach[m]:
                    continue
                qx, qy = pos[m, 0] + sp[m] * cos_hd[m] * t, pos[m, 1] + sp[m] * sin_hd[m] * t
                k, nearest = 0, np.inf
                for j in range(n_off):
                    dx, dy = qx - px[j], qy - py[j]
                    if dx * dx + dy * dy < nearest:
                        k, nearest = j, dx * dx + dy * dy
                dx, dy = qx - px[k], qy - py[k]
                c, sn = math.cos(ph[k]), math.sin(ph[k])
                along = dx * c + dy * sn
                lat = -dx * sn + dy * c
                rel = hd[m] - ph[k]
                half_across = abs(size[m, 0] / 2 * math.sin(rel)) + abs(size[m, 1] / 2 * math.cos(rel))
                half_along = abs(size[m, 0] / 2 * math.cos(rel)) + abs(size[m, 1] / 2 * math.sin(rel))
                gap = offsets[k] + along - length / 2 - half_along
                inside = abs(lat) < half_width + half_across + 0.3 and abs(along) <= 0.75
                # a predicted intrusion only matters if the driver would be there by then
                if inside and gap > -length / 2 and (t == 0 or gap < speed * t + 5.0) and gap < gaps[d]:
                    gaps[d] = gap
                    lead_speeds[d] = sp[m] * math.cos(rel) if t == 0 else 0.0
