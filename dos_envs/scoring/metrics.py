"""Route scoring, computed from an episode's event list (design §3).

The environment records raw events while it runs (`dos_envs.scoring.criteria`); `score_episode` turns them into the
route's metrics, so a saved event list can be re-scored offline with exactly the same rules. Two scorings
come out of one event list:

- **DOS** (the benchmark's, reported as DS / IS / SR): CARLA leaderboard 1.0's penalties plus the minimum-
  speed infraction of leaderboard 2.0 (penalty `0.7 + 0.3 x ratio` per slow segment) and a speed-limit
  infraction (as nuPlan scores speed-limit compliance; penalty 0.8 per spell over the limit), and a route counts as
  a success only when it is completed in time with no infraction of any kind, off-route driving included
  (as Bench2Drive counts success).
- **LB1.0** (`*_lb1` keys, for comparison with the paper): the same events without the minimum-speed ones,
  success = completed, in time, with no collision, red light or stop sign.
"""
from __future__ import annotations

from dataclasses import dataclass, asdict

# Leaderboard 1.0 infraction penalties (multiplicative); "min_speed" is scaled by its ratio (`penalty`).
PENALTIES: dict[str, float] = {
    "collision_pedestrian": 0.50,
    "collision_vehicle": 0.60,
    "collision_layout": 0.65,
    "red_light": 0.70,
    "stop_sign": 0.80,
    "min_speed": 0.70,
    "speeding": 0.80,
}
LB1_TYPES = ("collision_pedestrian", "collision_vehicle", "collision_layout", "red_light", "stop_sign")
COLLISIONS = ("collision_pedestrian", "collision_vehicle", "collision_layout")
REPEAT_WINDOW_S = 5.0  # repeated contacts with the same actor within this window count once
OFF_ROUTE_TOLERANCE_M = 0.5  # off-route driving below this does not cost a DOS success


@dataclass
class Event:
    """A raw simulation event: an infraction type from PENALTIES, at `time`, with `actor_id` if any, and a
    `value` where the rule measures one (min_speed: the segment's speed ratio, 0..1)."""

    type: str
    time: float
    actor_id: int | None = None
    value: float | None = None

    def __post_init__(self):
        if self.type not in PENALTIES:
            raise ValueError(f"unknown event type {self.type!r}; expected one of {sorted(PENALTIES)}")
        if self.type == "min_speed" and (self.value is None or not 0.0 <= self.value <= 1.0):
            raise ValueError(f"a min_speed event needs its speed ratio in [0, 1] as value, got {self.value!r}")


def penalty(event: Event) -> float:
    """The event's multiplicative penalty: fixed per type, and for min_speed 0.7 at a standstill rising
    linearly to 1 at the reference pace (leaderboard 2.0's rule)."""
    if event.type == "min_speed":
        return PENALTIES["min_speed"] + (1.0 - PENALTIES["min_speed"]) * float(event.value)
    return PENALTIES[event.type]


def count_infractions(events: list[Event]) -> list[Event]:
    """Events that count: collisions with the same actor within REPEAT_WINDOW_S of a counted one are merged."""
    counted, last_hit = [], {}
    for e in sorted(events, key=lambda e: e.time):
        if e.type in COLLISIONS and e.actor_id is not None:
            t_prev = last_hit.get(e.actor_id)
            if t_prev is not None and e.time - t_prev < REPEAT_WINDOW_S:
                continue
            last_hit[e.actor_id] = e.time
        counted.append(e)
    return counted


def score_episode(
    events: list[Event],
    route_length_m: float,
    progress_m: float,
    distance_m: float,
    off_route_m: float = 0.0,
    duration_s: float = 0.0,
    blocked: bool = False,
    timeout: bool = False,
    termination: str = "",
) -> dict:
    """Route metrics: RC (%), IS, DS = RC x IS, success, infraction counts and the infraction list, under the
    DOS scoring, and the LB1.0 scoring's IS / DS / success under `*_lb1` keys."""
    if route_length_m <= 0:
        raise ValueError(f"route_length_m must be positive, got {route_length_m}")
    counted = count_infractions(events)
    # off-route driving scales the score by the share of the route driven outside it (leaderboard 1.0)
    off_route_factor = 1.0 - min(max(off_route_m, 0.0) / route_length_m, 1.0)
    scores = {"dos": off_route_factor, "lb1": off_route_factor}
    for e in counted:
        scores["dos"] *= penalty(e)
        if e.type in LB1_TYPES:
            scores["lb1"] *= penalty(e)
    rc = 100.0 * min(max(progress_m / route_length_m, 0.0), 1.0)
    counts = {t: sum(e.type == t for e in counted) for t in PENALTIES}
    in_time = rc >= 100.0 - 1e-6 and not timeout
    success_lb1 = in_time and all(counts[t] == 0 for t in LB1_TYPES)
    success = (success_lb1 and counts["min_speed"] == 0 and counts["speeding"] == 0
               and off_route_m < OFF_ROUTE_TOLERANCE_M)
    return {
        "route_completion": rc,
        "infraction_score": scores["dos"],
        "driving_score": rc * scores["dos"],
        "success": bool(success),
        "infraction_score_lb1": scores["lb1"],
        "driving_score_lb1": rc * scores["lb1"],
        "success_lb1": bool(success_lb1),
        "route_length_m": route_length_m,
        "distance_m": distance_m,
        "off_route_m": off_route_m,
        "duration_s": duration_s,
        "collisions_pedestrian": counts["collision_pedestrian"],
        "collisions_vehicle": counts["collision_vehicle"],
        "collisions_layout": counts["collision_layout"],
        "red_light": counts["red_light"],
        "stop_sign": counts["stop_sign"],
        "min_speed": counts["min_speed"],
        "speeding": counts["speeding"],
        "blocked": bool(blocked),
        "timeout": bool(timeout),
        "termination": termination,
        "infractions": [dict(asdict(e), penalty=penalty(e)) for e in counted],
    }
