"""DOS-Town (dos_envs.envs.town, dos_envs.simulation.town): the API, the town's roads, routes, determinism and the
expert on a whole route. All ten routes driven by the expert: `-m slow`."""
from __future__ import annotations

import os
import subprocess
import sys

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import dos_envs
from dos_envs.envs.town import NUM_ROUTES, ROUTE_LENGTH, TRAINING_TOWNS
from dos_envs.envs.town_scenarios import BLOCK_SCENARIOS, JUNCTION_SCENARIOS
from dos_envs.rollout import rollout
from dos_envs.simulation.geometry import box_corners
from dos_envs.simulation.layout import OPPOSITE
from dos_envs.simulation.town import (AVENUE_LANES, BLOCK, COLS, LANE_WIDTH, ROWS, Curb, Detour, Drive, Town, junction_name,
                                  leave_arm, neighbour)
from experts.expert import PrivilegedExpert

OFF = {"sensors": {"enabled": False}}


def make(config: dict | None = None) -> gym.Env:
    return gym.make(dos_envs.TOWN_ENV_ID, config=OFF if config is None else config)


def test_check_env_with_the_default_sensors():
    env = make({})
    check_env(env.unwrapped, skip_render_check=True)


def test_neighbouring_junctions_meet_end_to_end():
    town = Town.get(0)
    layout = town.layout
    for r in range(ROWS):
        for c in range(COLS - 1):  # eastbound: (r, c)'s east arm out -> (r, c+1)'s west arm in, every lane
            a, b = junction_name((r, c)), junction_name((r, c + 1))
            assert town.lanes((r, c), "e") == town.lanes((r, c + 1), "w") == (AVENUE_LANES if r == town.avenue_row else 1)
            for lane in range(town.lanes((r, c), "e")):
                out = layout.lane(f"{a}e_out", f"{a}e_far", lane)
                in_start = layout.lane(f"{b}w_far", f"{b}w_in", lane).position(0.0, 0.0)
                assert np.allclose(out.position(out.length, 0), in_start) and np.isclose(in_start[0], (c + 0.5) * BLOCK)


def _turning_drives(town: Town) -> list[Drive]:
    """Every drive of two blocks that turns (or not) at a junction on the avenue column, then goes straight."""
    inside = lambda node: 0 <= node[0] < ROWS and 0 <= node[1] < COLS
    c, out = town.avenue_col, []
    for r in range(ROWS):
        for first, start in (("n", (r - 1, c)), ("s", (r + 1, c))):
            for turn in ("left", "right", "straight"):
                leave = leave_arm(OPPOSITE[first], turn)
                if inside(start) and inside(neighbour((r, c), leave)) and inside(neighbour(neighbour((r, c), leave), leave)):
                    out.append(Drive(start, first, (turn, "straight"), end_fraction=1.0))
    return out


def test_drives_are_continuous_and_pick_their_lanes_on_the_avenues():
    """A left turn off an avenue leaves from its inner lane and a right turn from its outer one, a drive
    changes lanes mid-block where its next turn needs it, and nothing jumps: not the lane changes, nor the
    right turns between roads of different widths."""
    town = Town.get(0)
    drives = _turning_drives(town)
    assert len(drives) >= 6
    for drive in drives:
        path, stops = town.path(drive)
        assert np.diff(path.s).max() < 1.5  # no jump anywhere
        lanes = town.block_lanes(drive)
        first, turn = lanes[0], drive.turns[0]
        if first.curb.lanes == AVENUE_LANES:
            assert first.leave == {"left": 0, "right": AVENUE_LANES - 1, "straight": first.arrive}[turn]
        # the stop lines sit where the path says
        for (s, _), (node, enter, _leave) in zip(stops, drive.junctions()):
            line = town.layout.stop_lines[junction_name(node) + enter]
            assert np.linalg.norm(path.position(s) - line.position) <= line.half_width + 0.1


def test_junction_scenarios_fit_only_where_their_actors_have_roads():
    """#3's hidden car comes along the block opposite the ego: not where that arm is a dead end out of town
    (a procedural route once turned left there and the reset failed)."""
    town = Town.get(0)
    left_turn = next(sc for sc in JUNCTION_SCENARIOS if sc.name == "left_turn")
    for node in town.nodes:
        for enter in town.arms_inside(node):
            if left_turn.fits(town, node, enter, "left"):
                assert OPPOSITE[enter] in town.arms_inside(node) and town.signalised[node]
    env = make().unwrapped
    for seed in range(12):  # procedural routes through the training towns
        env.reset(seed=seed)


def test_a_detour_takes_every_drive_round_the_obstacle():
    town = Town.get(0)
    r = town.avenue_row
    drive = Drive((r, 0), "e", ("straight", "straight"), end_fraction=1.0)
    x0, x1 = town.block_span((r, 1), "e")
    detour = Detour((x0 + x1) / 2, 0)
    plain, _ = town.path(drive)
    path, _ = town.path(drive, {((r, 1), "e"): detour})
    assert np.diff(path.s).max() < 1.5
    obstacle = town.curb((r, 1), "e").frame.point([detour.x, Curb.lane_y(0)])
    assert plain.project(obstacle[None])[1][0] == pytest.approx(0.0, abs=0.1)  # the drive's lane, undisturbed
    assert abs(path.project(obstacle[None])[1][0]) == pytest.approx(LANE_WIDTH, abs=0.1)  # one lane over there
    assert town.block_lanes(drive, {((r, 1), "e"): detour})[1].leave == 0  # and back after it


def test_the_benchmark_routes_are_long_with_turns_of_every_kind():
    env = make().unwrapped
    turns = set()
    for k in range(NUM_ROUTES):
        env.reset(options={"route": k})
        assert env.params["town_seed"] == 0
        assert ROUTE_LENGTH[0] <= env.route_length <= ROUTE_LENGTH[1]
        turns |= {turn for _, turn in env.episode.junctions}
        assert len(env.episode.world.ego_stop_points) == len(env.episode.junctions)  # a stop line at every one
    assert turns == {"left", "right", "straight"}


def test_a_route_and_a_seed_give_the_same_episode():
    env = make().unwrapped

    def trace(**reset):
        env.reset(**reset)
        out = []
        for _ in range(30):
            _, _, _, _, info = env.step(np.array([0.3, 0.0], np.float32))
            scene = info["privileged"].scene
            out.append(np.r_[scene.ego_position, scene.actors.position.ravel()])
        return np.concatenate(out)

    assert np.array_equal(trace(options={"route": 3}), trace(options={"route": 3}))
    assert np.array_equal(trace(seed=7), trace(seed=7))
    env.reset(seed=7)
    assert 1 <= env.params["town_seed"] <= TRAINING_TOWNS  # procedural routes run through the training towns


def test_a_route_is_the_same_in_another_process():
    """Actor ids and order too: nothing may depend on Python's per-process string hashing (the set of
    stop-sign approaches once did)."""
    code = (
        "import hashlib, numpy as np, gymnasium as gym, dos_envs\n"
        "env = gym.make('dos/Town-v0', config={'sensors': {'enabled': False}})\n"
        "obs, info = env.reset(options={'route': 2})\n"
        "a = info['privileged'].scene.actors\n"
        "print(hashlib.sha1(np.r_[a.id, a.position.ravel()].tobytes()).hexdigest())\n"
    )
    digests = {subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300,
                              env={**os.environ, "PYTHONHASHSEED": seed}).stdout for seed in ("1", "2")}
    assert len(digests) == 1 and len(digests.pop()) > 0


def test_bad_route_options_name_the_problem():
    env = make()
    with pytest.raises(ValueError, match=r"route must be an integer in 0\.\.9"):
        env.reset(options={"route": NUM_ROUTES})
    with pytest.raises(ValueError, match=r"unknown reset option\(s\) \['case'\]; valid: \['route', 'twin'\]"):
        env.reset(options={"case": 1})


def test_signals_and_stop_signs_stand_at_the_town_s_junctions():
    town = Town.get(0)
    env = make().unwrapped
    env.reset(options={"route": 0})
    world = env.episode.world
    for node in town.nodes:
        for approach in town.approaches(node):
            assert (approach in world.signals.stop_sign_approaches) != town.signalised[node]
            assert (world.actors.light_id(approach) is not None) == town.signalised[node]


def _drive_expert(route: int) -> tuple[dict, tuple]:
    """The expert's metrics on a route, and the route's scenario instances after the drive."""
    env = make()
    metrics = rollout(env, PrivilegedExpert(), case=route).info["metrics"]
    return metrics, env.unwrapped.episode.scenarios


def test_the_expert_drives_a_whole_route_and_meets_every_scenario_on_it():
    m, scenarios = _drive_expert(5)  # a #2, a #3 and a #4 instance on it
    assert m["termination"] == "route_completed" and m["success"] and m["driving_score"] == 100.0
    assert len(scenarios) >= 4 and all(s.trigger.fired_at is not None for s in scenarios)


@pytest.mark.slow
def test_the_expert_drives_every_route():
    """The issue's targets: the expert completes every route, meeting every scenario instance on it, with
    DS >= 95 over the ten."""
    runs = [_drive_expert(route) for route in range(NUM_ROUTES)]
    assert all(m["termination"] == "route_completed" for m, _ in runs)
    assert all(s.trigger.fired_at is not None for _, scenarios in runs for s in scenarios)
    assert np.mean([m["driving_score"] for m, _ in runs]) >= 95.0


def test_every_scenario_kind_is_on_the_benchmark_routes():
    env = make()
    names = set()
    for route in range(NUM_ROUTES):
        env.reset(options={"route": route})
        names |= {s.name for s in env.unwrapped.episode.scenarios}
    assert names == {s.name for s in BLOCK_SCENARIOS + JUNCTION_SCENARIOS}


def _corridor_clearance(env_id: str, case: int) -> float:
    """The smallest distance from a parked vehicle's corner to any lane's centre line."""
    env = gym.make(env_id, config=OFF)
    env.reset(options={env.unwrapped.case_option: case})
    world = env.unwrapped.episode.world
    parked = [a for a in world.actors.static if a.parked]
    corners = box_corners(np.array([a.position for a in parked]), np.array([a.heading for a in parked]),
                          np.array([a.size[0] for a in parked]), np.array([a.size[1] for a in parked])).reshape(-1, 2)
    graph = world.layout.network.graph
    clearance = np.inf
    for start in graph:
        for end in graph[start]:
            for index in range(len(graph[start][end])):
                lane = world.layout.path((start, end, index))
                near = lane.maybe_near(corners, 5.0)
                if near.any():
                    s, lat = lane.project(corners[near])
                    on = (s >= 0.0) & (s <= lane.length)
                    clearance = min(clearance, float(np.abs(lat[on]).min(initial=np.inf)))
    return clearance


@pytest.mark.parametrize("env_id, case", [(dos_envs.TOWN_ENV_ID, 0), ("dos/ParkedCars-v0", 5),
                                          ("dos/SuddenBrake-v0", 6)])
def test_parked_vehicles_stand_clear_of_every_lane_corridor(env_id, case):
    """Why the world leaves parked vehicles out of the drivers' obstacles: no driver's corridor (its half
    width, at most a truck's 1.25 m, plus 0.3 m) reaches one."""
    assert _corridor_clearance(env_id, case) > 1.25 + 0.3


def test_the_collector_refuses_the_town_s_evaluation_routes():
    from experts.dataset.collect import Args, ArgumentError, episode_specs

    with pytest.raises(ArgumentError, match="DOS-Town's fixed routes are its evaluation routes"):
        episode_specs(Args(scenarios="town", cases="train"))
    assert {s.scenario for s in episode_specs(Args(scenarios="town", episodes=2))} == {"town"}
