"""World pieces the scenarios time their hazards with: the signal plan and the triggers."""
from __future__ import annotations

import numpy as np
import pytest

from dos_envs.simulation.scene import LightState
from dos_envs.simulation.signals import TrafficSignal
from dos_envs.simulation.triggers import Trigger

G, Y, R = LightState.GREEN, LightState.YELLOW, LightState.RED


def states(signal: TrafficSignal, approach: str, times) -> list[LightState]:
    return [signal.state(approach, t) for t in times]


def test_north_south_first_starts_green_with_yellow_and_all_red_both_ways():
    signal = TrafficSignal.north_south_first(green=10.0, yellow=3.0, all_red=1.0, cross_green=6.0)
    assert states(signal, "s", [0.0, 9.9, 10.0, 12.9, 13.0, 23.9, 24.0]) == [G, G, Y, Y, R, R, G]
    # east/west: red until the all-red after the north/south yellow, green, yellow, then all-red again
    assert states(signal, "e", [13.9, 14.0, 19.9, 20.0, 22.9, 23.0, 23.9]) == [R, G, G, Y, Y, R, R]
    # never green on both axes at once
    t = np.arange(0.0, 48.0, 0.05)
    assert not any(signal.state("n", x) == G and signal.state("w", x) == G for x in t)


def test_green_at_delays_the_north_south_green():
    signal = TrafficSignal.north_south_first(green_at=4.5)
    assert states(signal, "s", [0.0, 4.4]) == [R, R]
    assert states(signal, "s", [4.5, 30.0]) == [G, G]
    assert signal.state("e", 3.0) == Y and signal.state("e", 4.0) == R  # the cross phase has just ended


def test_green_at_outside_the_red_phase_raises():
    with pytest.raises(ValueError, match="green_at"):
        TrafficSignal.north_south_first(green_at=40.0)


def test_trigger_at_time_ignores_the_ego():
    trigger = Trigger.at_time(2.0)
    assert not trigger.update(ego_s=1e6, ego_speed=30.0, ego_accel=0.0, now=1.95)  # an ego at the conflict point: no matter
    assert trigger.update(ego_s=0.0, ego_speed=0.0, ego_accel=0.0, now=2.0)
    assert trigger.fired_at == 2.0


def test_trigger_on_the_ego_fires_on_time_or_distance():
    by_time = Trigger(route_s=100.0, time=3.0, distance=5.0)
    assert not by_time.update(ego_s=60.0, ego_speed=10.0, ego_accel=0.0, now=0.0)  # 4 s away
    assert by_time.update(ego_s=71.0, ego_speed=10.0, ego_accel=0.0, now=1.1)  # 2.9 s away
    by_distance = Trigger(route_s=100.0, time=3.0, distance=5.0)
    assert by_distance.update(ego_s=96.0, ego_speed=0.0, ego_accel=0.0, now=7.0)  # stopped 4 m short
    launching = Trigger(route_s=100.0, time=3.0, distance=5.0)  # 20 m away, 2 m/s, speeding up at 4 m/s^2
    assert launching.update(ego_s=80.0, ego_speed=2.0, ego_accel=4.0, now=0.0)  # there in 2.7 s, not 10 s
    standing = Trigger(route_s=100.0, time=3.0, distance=5.0)
    assert not standing.update(ego_s=90.0, ego_speed=0.0, ego_accel=0.0, now=0.0)  # waits for the ego's progress
    runner = Trigger(route_s=100.0, time=3.0, distance=5.0, green_for="s")  # waits for the ego's green
    assert not runner.update(ego_s=96.0, ego_speed=10.0, ego_accel=0.0, now=0.0, light=LightState.RED)
    assert runner.update(ego_s=96.0, ego_speed=10.0, ego_accel=0.0, now=0.5, light=LightState.GREEN)
    never = Trigger.never()
    assert not never.update(ego_s=1e9, ego_speed=0.0, ego_accel=0.0, now=1e9)


def test_the_compiled_contact_test_is_the_separating_axis_test():
    """`box_overlaps` (the ego's contacts, one box against few) decides as `boxes_overlap` of `box_corners`."""
    from dos_envs.simulation.geometry import box_corners, box_overlaps, boxes_overlap

    rng = np.random.default_rng(3)
    n = 20000
    pos, heading = rng.uniform(-5, 5, (n, 2)), rng.uniform(-4, 4, n)
    length, width = rng.uniform(0.3, 10.0, n), rng.uniform(0.3, 3.0, n)
    for ego_heading in (0.0, 0.7, -2.9):
        ego = box_corners(np.zeros(2), ego_heading, 4.5, 1.9)
        expected = boxes_overlap(np.repeat(ego, n, 0), box_corners(pos, heading, length, width))
        assert 0.2 < expected.mean() < 0.8
        np.testing.assert_array_equal(box_overlaps(np.zeros(2), ego_heading, 4.5, 1.9, pos, heading, length, width), expected)
