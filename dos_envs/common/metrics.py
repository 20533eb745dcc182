"""CARLA leaderboard 1.0 scoring, computed from an episode's event list (design §3).

The environment records raw events while it runs; `score_episode` turns them into the route's metrics,
so a saved event list can be re-scored offline with exactly the same rules.
"""
from __future__ import annotations

from dataclasses import dataclass, asdict

# Leaderboard 1.0 infraction penalties (multiplicative).
PENALTIES: dict[str, float] = {
    "collision_pedestrian": 0.50,
    "collision_vehicle": 0.60,
    "collision_layout": 0.65,
    "red_light": 0.70,
    "stop_sign": 0.80,
}
COLLISIONS = ("collision_pedestrian", "collision_vehicle", "collision_layout")
REPEAT_WINDOW_S = 5.0  # repeated contacts with the same actor within this window count once


@dataclass
class Event:
    """A raw simulation event: an infraction type from PENALTIES, at `time`, with `actor_id` if any."""

    type: str
    time: float
    actor_id: int | None = None

    def __post_init__(self):
        if self.type not in PENALTIES:
            raise ValueError(f"unknown event type {self.type!r}; expected one of {sorted(PENALTIES)}")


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
    """Route metrics: RC (%), IS, DS = RC × IS, success, infraction counts and the infraction list."""
    if route_length_m <= 0:
        raise ValueError(f"route_length_m must be positive, got {route_length_m}")
    counted = count_infractions(events)
    infraction_score = 1.0
    for e in counted:
        infraction_score *= PENALTIES[e.type]
    # off-route driving scales the score by the share of the route driven outside it (leaderboard 1.0)
    infraction_score *= 1.0 - min(max(off_route_m, 0.0) / route_length_m, 1.0)
    rc = 100.0 * min(max(progress_m / route_length_m, 0.0), 1.0)
    counts = {t: sum(e.type == t for e in counted) for t in PENALTIES}
    completed = rc >= 100.0 - 1e-6
    success = completed and not timeout and all(counts[t] == 0 for t in PENALTIES)
    return {
        "route_completion": rc,
        "infraction_score": infraction_score,
        "driving_score": rc * infraction_score,
        "success": bool(success),
        "route_length_m": route_length_m,
        "distance_m": distance_m,
        "off_route_m": off_route_m,
        "duration_s": duration_s,
        "collisions_pedestrian": counts["collision_pedestrian"],
        "collisions_vehicle": counts["collision_vehicle"],
        "collisions_layout": counts["collision_layout"],
        "red_light": counts["red_light"],
        "stop_sign": counts["stop_sign"],
        "blocked": bool(blocked),
        "timeout": bool(timeout),
        "termination": termination,
        "infractions": [dict(asdict(e), penalty=PENALTIES[e.type]) for e in counted],
    }
