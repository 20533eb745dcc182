"""The expert's planning rules on hand-made scenes (experts.expert.RuleAgent): the rules DOS-Town's avenues and
all-way stops need, beside the DOS scenarios' end-to-end checks in tests/test_envs.py."""
from __future__ import annotations

import numpy as np

from dos_envs.simulation.path import Path
from dos_envs.simulation.scene import ActorKind, Actors, Scene
from experts.expert import RuleAgent

SPEED = 10.0


def _car(x: float, y: float, vx: float = SPEED, heading: float = 0.0) -> dict:
    return {"id": 1, "kind": ActorKind.CAR, "position": [x, y], "heading": heading, "velocity": [vx, 0.0],
            "length": 4.5, "width": 1.8, "height": 1.5}


def _scene(*actors: dict) -> Scene:
    return Scene(time=0.0, ego_position=np.zeros(2), ego_heading=0.0, ego_velocity=np.array([SPEED, 0.0]),
                 actors=Actors.from_rows(list(actors)))


def _lane_change(start: float) -> Path:
    """A route along y = 0 that moves 3.5 m to the left (into the lane beside) from x = start, over 30 m."""
    x = np.arange(-10.0, 150.0, 1.0)
    u = np.clip((x - start) / 30.0, 0.0, 1.0)
    return Path(np.stack([x, 3.5 * u * u * (3 - 2 * u)], -1))


def _accel(scene: Scene, route: Path) -> float:
    s = float(route.project(np.zeros((1, 2)))[0][0])
    return RuleAgent()._safe_accel(scene, route, s, SPEED, SPEED, 2.0)


def test_a_lane_change_waits_for_the_car_alongside_in_the_lane_it_moves_into():
    route = _lane_change(start=5.0)
    assert _accel(_scene(), route) == 2.0
    assert _accel(_scene(_car(0.0, 3.5)), route) < 0.0  # beside us in that lane: let it by
    assert _accel(_scene(_car(-20.0, 3.5)), route) == 2.0  # well behind it: not ours to wait for


def test_a_car_alongside_in_its_own_lane_does_not_slow_a_straight_drive():
    straight = Path(np.stack([np.arange(-10.0, 150.0, 1.0), np.zeros(160)], -1))
    assert _accel(_scene(_car(0.0, 3.5), _car(2.0, -3.5)), straight) == 2.0


def test_a_car_behind_in_the_ego_s_own_lane_never_freezes_the_plan():
    straight = Path(np.stack([np.arange(-10.0, 150.0, 1.0), np.zeros(160)], -1))
    assert _accel(_scene(_car(-6.0, 0.0, vx=14.0)), straight) == 2.0


def test_at_a_stop_sign_the_ego_waits_while_a_vehicle_moves_in_the_junction():
    class View:  # the attributes RuleAgent reads
        route = Path(np.stack([np.arange(0.0, 100.0, 1.0), np.zeros(100)], -1))
        route_s, ego_speed, free_speed, stop_line_distance, stop_sign, light_state = 20.0, 0.0, 10.0, 0.4, True, 0

    agent = RuleAgent()
    front = View.route_s + 2.3
    turning = _car(front + 8.0, 2.0, vx=4.0, heading=np.pi / 4)
    View.scene = _scene(turning)
    agent._stopped_at_sign = True  # it has stood at the line
    assert agent._stop_line_accel(View, 0, 0.0) < 0.0
    View.scene = _scene(_car(front + 8.0, 2.0, vx=0.0))  # one standing (at its own line) does not hold it
    assert agent._stop_line_accel(View, 0, 0.0) == np.inf
