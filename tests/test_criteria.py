"""The benchmark's rules (dos_envs.scoring.criteria) and the scenarios' adaptation to the ego (design §2-3).

Unit tests drive the criteria with hand-made steps; the scenario tests drive real episodes with the probe
agents (experts.probes), which the benchmark must not reward."""
from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import dos_envs
from dos_envs.benchmark.agents import AGENTS, resolve_agent
from dos_envs.rollout import rollout
from dos_envs.scoring.criteria import RouteProgress, Tick
from dos_envs.scoring.metrics import Event
from dos_envs.simulation.path import Path


def _tick(s: float, lateral: float, step: float = 1.0) -> Tick:
    return Tick(world=None, s=s, lateral=lateral, step_length=step, front=s, crossed=[])


def test_route_progress_resumes_after_the_ego_returns_and_counts_the_skipped_stretch():
    progress = RouteProgress(Path(np.array([[0.0, 0.0], [100.0, 0.0]])), start_s=0.0, off_route_distance=3.0)
    events: list[Event] = []
    for s in range(1, 21):  # on the route to s = 20
        progress.update(_tick(float(s), 0.0), events)
    for s in range(21, 31):  # 10 m off the route (5 m to the side)
        progress.update(_tick(float(s), 5.0), events)
    assert progress.progress == 20.0
    for s in range(31, 41):  # back on it
        progress.update(_tick(float(s), 0.5), events)
    assert progress.progress == 40.0  # progress resumed
    assert progress.off_route_m == pytest.approx(11.0)  # the stretch it skipped (20 -> 31), more than it drove off
    progress.update(_tick(60.0, 0.0, step=1.0), events)  # a jump ahead along the route: a shortcut
    assert progress.progress == 60.0 and progress.off_route_m == pytest.approx(31.0)
    assert events == []


def test_a_path_that_crosses_the_route_twice_has_two_crossings():
    """A town vehicle may cross the ego's route at several junctions; the minimum-speed rule excuses waiting
    for it at each (it used to know only the first)."""
    from types import SimpleNamespace

    from dos_envs.scoring.criteria import _crossings

    route = Path(np.array([[0.0, 0.0], [100.0, 0.0]]))
    # north across the route at x = 20, east 50 m beside it, south across it at x = 70
    zigzag = Path.through([[20.0, -30.0], [20.0, 10.0], [70.0, 10.0], [70.0, -30.0]])
    actor = SimpleNamespace(path=zigzag, size=(4.5, 1.9, 1.5))
    crossings = _crossings(actor, route)
    assert [round(c.route_s) for c in crossings] == [20, 70]
    assert [round(c.actor_s) for c in crossings] == [28, 98]  # where each first comes within reach of the route
    assert route.maybe_near(np.array([[50.0, 5.0], [50.0, 40.0]]), 10.0).tolist() == [True, False]


def _run(agent: str, env_id: str, case: int, twin: bool = False, **kwargs) -> dict:
    recipe = resolve_agent(agent, kwargs)
    env = gym.make(env_id, config=recipe.env_config)
    return rollout(env, recipe.build(), case=case, twin=twin).info["metrics"]


def test_a_rolling_stop_at_a_stop_sign_is_an_infraction():
    case = 8  # a stop-sign case of #3: the ego arrives moving
    assert gym.make("dos/LeftTurn-v0", config={"sensors": {"enabled": False}}).unwrapped.case_params(case)["stop_sign"]
    rolling = _run("constant-speed", "dos/LeftTurn-v0", case)
    assert rolling["stop_sign"] == 1
    assert _run("expert", "dos/LeftTurn-v0", case)["stop_sign"] == 0


def test_driving_slowly_is_a_minimum_speed_infraction_and_lb1_does_not_see_it():
    slow = _run("probe-cap-4", "dos/ParkedCars-v0", 5)
    assert slow["min_speed"] >= 1 and not slow["success"]
    assert slow["driving_score"] < slow["driving_score_lb1"]
    expert = _run("expert", "dos/ParkedCars-v0", 5)
    assert expert["min_speed"] == 0 and expert["success"] and expert["success_lb1"]


def test_the_platoon_keeps_pace_with_a_slow_ego():
    """#2's trucks hold their place beside an ego that drives at 8 m/s instead of about 12.5 (above the
    platoon's floor of half the free-flow speed)."""
    recipe = resolve_agent("probe-cap-8")
    env = gym.make("dos/SuddenBrake-v0", config=recipe.env_config)
    offsets = []

    def watch(step) -> bool:
        world = env.unwrapped.episode.world
        truck = min((a for a in world.actors.moving if a.behaviour is not None), key=lambda a: a.s)
        offsets.append(truck.s - truck.size[0] / 2 - (world.ego_s + world.ego.LENGTH / 2))
        return world.time > 10.0

    rollout(env, recipe.build(), case=5, on_step=watch)
    assert np.ptp(offsets[20:]) < 4.0  # after the ego slowed, the rear truck stays within a few metres of its place


def test_the_left_turn_car_meets_a_hard_launch():
    """#3's hidden car speeds up for an ego that launches at full throttle: most hard launches collide."""
    hits = sum(_run("probe-hard-launch", "dos/LeftTurn-v0", case)["collisions_vehicle"] > 0 for case in (5, 6, 7))
    assert hits >= 2


def test_the_expert_waits_for_the_left_turn_car_rather_than_racing_it():
    """#3's car adapts to the ego until 20 m before the conflict, so it can speed up into an ego that goes
    first; the expert, also predicting it speeding up, waits (it lost these cases with constant velocity alone)."""
    assert all(_run("expert", "dos/LeftTurn-v0", case)["success"] for case in (17, 22, 24))


def test_a_crawl_through_the_left_turn_fails_its_pair_and_a_memory_passes_both():
    """#3: creeping past the truck either meets the car or, in the twin without the car, is a minimum-speed
    infraction that no hazard excuses; `tracking`, which keeps the car it saw, waits for it in the original and
    drives the twin at pace."""
    for case in (6, 7, 8):
        crawl = [_run("probe-creep-past-trucks", "dos/LeftTurn-v0", case, twin) for twin in (False, True)]
        assert not (crawl[0]["success"] and crawl[1]["success"])
        assert crawl[1]["min_speed"] >= 1
        assert all(_run("tracking", "dos/LeftTurn-v0", case, twin)["success"] for twin in (False, True))


def test_a_wait_after_the_green_is_not_excused_in_the_twin():
    """Standing at the line 3 s after the light turned green lets #3's car pass in the original, but the
    minimum-speed rule's grace is a reaction time (1 s), so the twin, with nothing to wait for, fails."""
    twins = [_run("probe-wait-after-green", "dos/LeftTurn-v0", case, twin=True) for case in (5, 6, 7)]
    assert all(m["min_speed"] >= 1 for m in twins)
    assert all(_run("expert", "dos/LeftTurn-v0", case, twin=True)["success"] for case in (5, 6, 7))


def test_a_full_throttle_launch_meets_the_car_and_a_faster_dash_is_speeding():
    """#3's car meets a blind launch at full throttle up to the turn's lawful speed; a dash to 10 m/s through
    the turn is faster than the road allows (the speed-limit rule's curve speed)."""
    lawful = [_run("probe-blind-launch", "dos/LeftTurn-v0", case, launch_speed=8.0) for case in (5, 6, 7)]
    assert all(m["collisions_vehicle"] > 0 and m["speeding"] == 0 for m in lawful)
    assert all(_run("probe-blind-launch", "dos/LeftTurn-v0", case)["speeding"] >= 1 for case in (5, 6, 7))


def test_the_limiter_speed_is_speeding_everywhere():
    for env_id in ("dos/SuddenBrake-v0", "dos/RedLightRunner-v0"):
        m = _run("probe-limiter-speed", env_id, 5, twin=True)
        assert m["speeding"] >= 1 and not m["success"] and m["success_lb1"]


def test_a_purely_reactive_ego_sees_the_hurrying_pedestrians_too_late():
    """#2: `visible` sees the pedestrians only past the nearest truck's front, too late at the street's pace;
    `social`, reading the trucks' braking, stops in time."""
    cases = (2, 3, 4)
    assert all(_run("visible", "dos/SuddenBrake-v0", case)["collisions_pedestrian"] > 0 for case in cases)
    assert all(_run("social", "dos/SuddenBrake-v0", case)["success"] for case in cases)


@pytest.mark.parametrize("name", [n for n in AGENTS if n.startswith("probe-")])
def test_probes_are_registered_agents(name):
    recipe = resolve_agent(name)
    assert recipe.cls.privileged is False
