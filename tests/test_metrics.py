"""Route scoring, DOS and LB1.0 (design §3): unit tests on hand-built event lists, plus one end-to-end run."""
from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import dos_envs  # noqa: F401  (registers the IDs)
from dos_envs.scoring.metrics import PENALTIES, REPEAT_WINDOW_S, Event, count_infractions, penalty, score_episode

ROUTE = 150.0


def score(events, progress=ROUTE, off_route=0.0, **kwargs):
    return score_episode(events, ROUTE, progress, progress, off_route, **kwargs)


def test_penalty_table_matches_leaderboard():
    # leaderboard 1.0's penalties, leaderboard 2.0's minimum speed, and DOS's speed limit
    assert PENALTIES == {"collision_pedestrian": 0.50, "collision_vehicle": 0.60, "collision_layout": 0.65,
                         "red_light": 0.70, "stop_sign": 0.80, "min_speed": 0.70, "speeding": 0.80}
    assert REPEAT_WINDOW_S == 5.0


def test_clean_route_scores_full():
    m = score([])
    assert m["route_completion"] == pytest.approx(100.0)
    assert m["infraction_score"] == pytest.approx(1.0)
    assert m["driving_score"] == pytest.approx(100.0)
    assert m["success"] is True
    assert m["infractions"] == []


def test_pedestrian_and_vehicle_collision_give_030():
    m = score([Event("collision_pedestrian", 3.0, 7), Event("collision_vehicle", 6.0, 8)])
    assert m["infraction_score"] == pytest.approx(0.30)
    assert m["collisions_pedestrian"] == 1 and m["collisions_vehicle"] == 1
    assert m["driving_score"] == pytest.approx(30.0)
    assert m["success"] is False
    assert [(i["type"], i["actor_id"], i["penalty"]) for i in m["infractions"]] == [
        ("collision_pedestrian", 7, 0.5), ("collision_vehicle", 8, 0.6)]


@pytest.mark.parametrize("kind, penalty, counter", [
    ("red_light", 0.7, "red_light"),
    ("stop_sign", 0.8, "stop_sign"),
    ("collision_layout", 0.65, "collisions_layout"),
    ("collision_vehicle", 0.6, "collisions_vehicle"),
    ("collision_pedestrian", 0.5, "collisions_pedestrian"),
])
def test_single_penalties(kind, penalty, counter):
    m = score([Event(kind, 1.0, None)])
    assert m["infraction_score"] == pytest.approx(penalty)
    assert m[counter] == 1
    assert m["success"] is False  # any collision, red light or stop infraction fails the route


def test_penalties_multiply():
    events = [Event("red_light", 1.0, 3), Event("stop_sign", 2.0), Event("collision_layout", 3.0)]
    assert score(events)["infraction_score"] == pytest.approx(0.7 * 0.8 * 0.65)


@pytest.mark.parametrize("progress", [150.0, 75.0, 30.0, 0.0])
def test_driving_score_is_rc_times_is(progress):
    m = score([Event("collision_vehicle", 1.0, 4)], progress=progress)
    assert m["route_completion"] == pytest.approx(100.0 * progress / ROUTE)
    assert m["driving_score"] == pytest.approx(m["route_completion"] * m["infraction_score"])
    assert m["driving_score"] == pytest.approx(100.0 * progress / ROUTE * 0.6)


def test_route_completion_is_clamped():
    assert score([], progress=200.0)["route_completion"] == pytest.approx(100.0)
    assert score([], progress=-5.0)["route_completion"] == pytest.approx(0.0)


def test_repeated_collision_within_window_counts_once():
    events = [Event("collision_vehicle", t, 5) for t in (1.0, 1.05, 2.0, 5.9)]
    m = score(events)
    assert m["collisions_vehicle"] == 1
    assert m["infraction_score"] == pytest.approx(0.6)
    assert len(count_infractions(events)) == 1


def test_repeated_collision_after_window_counts_again():
    events = [Event("collision_vehicle", 1.0, 5), Event("collision_vehicle", 6.5, 5)]
    m = score(events)
    assert m["collisions_vehicle"] == 2
    assert m["infraction_score"] == pytest.approx(0.36)


def test_repeat_window_is_per_actor():
    events = [Event("collision_vehicle", 1.0, 5), Event("collision_vehicle", 1.5, 6)]
    assert score(events)["collisions_vehicle"] == 2


def test_repeat_window_measured_from_counted_hit():
    # contacts at 0, 4, 8 s with one actor: 4 s merges into 0 s, 8 s is 8 s after the counted one
    events = [Event("collision_pedestrian", t, 2) for t in (0.0, 4.0, 8.0)]
    assert [e.time for e in count_infractions(events)] == [0.0, 8.0]


def test_repeat_window_ignores_event_order():
    events = [Event("collision_vehicle", 6.5, 5), Event("collision_vehicle", 1.0, 5), Event("collision_vehicle", 3.0, 5)]
    assert [e.time for e in count_infractions(events)] == [1.0, 6.5]


def test_non_collision_events_are_never_merged():
    events = [Event("red_light", 1.0, 9), Event("red_light", 2.0, 9)]
    assert score(events)["red_light"] == 2


@pytest.mark.parametrize("off_route, factor", [(0.0, 1.0), (15.0, 0.9), (75.0, 0.5), (300.0, 0.0)])
def test_off_route_scales_infraction_score(off_route, factor):
    m = score([], off_route=off_route)
    assert m["infraction_score"] == pytest.approx(factor)
    m = score([Event("red_light", 1.0)], off_route=off_route)
    assert m["infraction_score"] == pytest.approx(0.7 * factor)
    assert m["driving_score"] == pytest.approx(m["route_completion"] * m["infraction_score"])


def test_success_rules():
    assert score([])["success"] is True
    assert score([], progress=ROUTE * 0.99)["success"] is False  # not completed
    assert score([], timeout=True)["success"] is False
    for kind in PENALTIES:
        value = 0.5 if kind == "min_speed" else None
        assert score([Event(kind, 1.0, 1, value)])["success"] is False, kind
    # off-route driving fails a DOS success (any infraction does, as in Bench2Drive), not an LB1.0 one
    m = score([], off_route=10.0)
    assert m["success"] is False and m["success_lb1"] is True


def test_speeding_fails_a_dos_success_but_not_an_lb1_one():
    m = score([Event("speeding", 4.0)])
    assert m["speeding"] == 1 and m["infraction_score"] == pytest.approx(0.8)
    assert m["success"] is False and m["success_lb1"] is True and m["driving_score_lb1"] == pytest.approx(100.0)


def test_min_speed_penalty_grows_with_the_shortfall_and_lb1_ignores_it():
    assert penalty(Event("min_speed", 1.0, None, 0.0)) == pytest.approx(0.7)
    assert penalty(Event("min_speed", 1.0, None, 0.5)) == pytest.approx(0.85)
    m = score([Event("min_speed", 1.0, None, 0.5), Event("min_speed", 2.0, None, 0.0)])
    assert m["infraction_score"] == pytest.approx(0.85 * 0.7) and m["min_speed"] == 2
    assert m["success"] is False
    assert m["infraction_score_lb1"] == pytest.approx(1.0) and m["driving_score_lb1"] == pytest.approx(100.0)
    assert m["success_lb1"] is True
    with pytest.raises(ValueError, match="ratio"):
        Event("min_speed", 1.0)  # a min_speed event carries its ratio


def test_blocked_and_timeout_flags_pass_through():
    m = score([], progress=50.0, blocked=True, termination="blocked")
    assert m["blocked"] is True and m["timeout"] is False and m["termination"] == "blocked"
    assert m["success"] is False


def test_unknown_event_type_raises():
    with pytest.raises(ValueError, match="collision_cyclist"):
        Event("collision_cyclist", 1.0, 3)


def test_nonpositive_route_length_raises():
    with pytest.raises(ValueError, match="route_length"):
        score_episode([], 0.0, 0.0, 0.0)


# -- end to end -----------------------------------------------------------------------------------------
def drive_lane_keeping(throttle: float, case: int = 0) -> tuple[dict, int]:
    """ParkedCars `case` with a fixed throttle and pure steering toward the route's target point.

    Returns the final info and the hazard pedestrian's id."""
    env = gym.make("dos/ParkedCars-v0", config={"sensors": {"enabled": False}})
    obs, info = env.reset(options={"case": case})
    actors = info["privileged"]["scene"].actors
    hazard_ids = actors.id[actors.hazard & (actors.kind == 2)]  # ActorKind.PEDESTRIAN
    assert len(hazard_ids) == 1
    for _ in range(600):
        x, y = info["privileged"]["target_point"]
        steer = float(np.clip(2.0 * np.arctan2(y, x), -1.0, 1.0))
        obs, _, terminated, truncated, info = env.step(np.array([throttle, steer], np.float32))
        if terminated or truncated:
            break
    assert terminated or truncated
    return info, int(hazard_ids[0])


def assert_hit_hazard_pedestrian(info: dict, hazard_id: int) -> None:
    m = info["metrics"]
    assert m["collisions_pedestrian"] >= 1
    hits = [i for i in m["infractions"] if i["type"] == "collision_pedestrian"]
    assert hits and hits[0]["actor_id"] == hazard_id
    assert m["infraction_score"] <= 0.5
    assert m["success"] is False
    assert m["driving_score"] == pytest.approx(m["route_completion"] * m["infraction_score"])
    # the running infraction list in info agrees with the final metrics
    assert any(i["type"] == "collision_pedestrian" and i["actor_id"] == hazard_id for i in info["infractions"])


def test_speed_keeping_agent_hits_the_hidden_pedestrian():
    """An agent that keeps its initial (free-flow) speed meets the pedestrian stepping out (the trigger's design)."""
    assert_hit_hazard_pedestrian(*drive_lane_keeping(0.0))


def test_full_throttle_agent_hits_the_hidden_pedestrian():
    assert_hit_hazard_pedestrian(*drive_lane_keeping(1.0))
