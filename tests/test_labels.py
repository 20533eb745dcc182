"""Privileged labels (design §5) on hand-placed scenes."""
from __future__ import annotations

import numpy as np
import pytest

from dos_envs.labels import (
    BEV_SIZE,
    FUTURE_STEPS,
    RES,
    X_RANGE,
    Y_RANGE,
    build_labels,
    grid_index,
    heat_radius,
)
from dos_envs.simulation.scene import ActorKind, Actors, Scene

CAR = dict(kind=ActorKind.CAR, length=4.6, width=1.9, height=1.5)


def world_from_ego(ego_pos, ego_heading, p_ego):
    c, s = np.cos(ego_heading), np.sin(ego_heading)
    return np.asarray(ego_pos) + np.array([c * p_ego[0] - s * p_ego[1], s * p_ego[0] + c * p_ego[1]])


def scene(time=0.0, ego_pos=(0.0, 0.0), ego_heading=0.0, ego_vel=(0.0, 0.0), rows=()):
    return Scene(time, np.array(ego_pos, float), ego_heading, np.array(ego_vel, float), actors=Actors.from_rows(list(rows)))


def relative_scene(ego_pos, ego_heading):
    """Ego somewhere in the world; a car 10 m ahead and 2 m left, heading 30° left of ego, at 6 m/s."""
    rel_heading = np.deg2rad(30)
    h = ego_heading + rel_heading
    car = dict(CAR, id=1, position=world_from_ego(ego_pos, ego_heading, (10.3, 2.2)), heading=h,
               velocity=6.0 * np.array([np.cos(h), np.sin(h)]))
    return [scene(ego_pos=ego_pos, ego_heading=ego_heading, rows=[car])]


def test_grid_convention():
    assert (BEV_SIZE, RES, X_RANGE, Y_RANGE) == (50, 1.0, (-20.0, 30.0), (-25.0, 25.0))
    np.testing.assert_array_equal(grid_index(np.array([[10.0, 2.0], [-20.0, -25.0], [29.99, 24.99]])),
                                  [[30, 27], [0, 0], [49, 49]])


def test_car_ahead_left_lands_in_its_cell_with_its_box():
    labels = build_labels(relative_scene((0.0, 0.0), 0.0), 0)
    bev = labels["bev_map"]
    assert bev.shape == (8, 50, 50) and bev.dtype == np.float32
    assert bev[0, 30, 27] == 1.0
    assert np.unravel_index(bev[0].argmax(), bev[0].shape) == (30, 27)
    assert bev[0].sum() > 1.0  # a Gaussian, not a single spike
    assert 0 < bev[0, 31, 27] < 1 and 0 < bev[0, 30, 28] < 1
    np.testing.assert_allclose(bev[1:, 30, 27], [-0.2, -0.3, 4.6, 1.9, np.sin(np.deg2rad(30)), np.cos(np.deg2rad(30)), 6.0], atol=1e-5)
    # Regression channels only at the peak.
    assert np.count_nonzero(bev[3]) == 1


def test_rotated_ego_gives_the_same_labels():
    ref = build_labels(relative_scene((0.0, 0.0), 0.0), 0)
    rotated = build_labels(relative_scene((37.0, -12.0), np.pi / 2), 0)
    for key in ref:
        np.testing.assert_allclose(rotated[key], ref[key], atol=1e-5, err_msg=key)


def test_moving_car_is_5m_further_in_occupancy_step_1():
    scenes = []
    for t in range(21):
        car = dict(CAR, id=1, position=(2.0 + 1.0 * t, 2.0), heading=0.0, velocity=(10.0, 0.0))
        scenes.append(scene(time=t / 10, rows=[car]))
    occ = build_labels(scenes, 0)["occupancy"]
    now = build_labels(scenes[:1], 0)["occupancy"][0]  # the frame-0 boxes (held: a 1-frame episode)
    np.testing.assert_array_equal(occ[0, 5:], now[:-5])
    assert occ.shape == (4, 50, 50)
    assert occ.min() >= 0 and occ.max() <= 1
    for k in range(FUTURE_STEPS):
        x = 2.0 + 5.0 * (k + 1)
        row = int(x + 20)
        assert occ[k, row, 27] == 1.0
        rows = np.flatnonzero(occ[k].max(axis=1) > 0)
        assert rows.min() == int(x - 2.3 + 20) and rows.max() == int(x + 2.3 + 20)  # 4.6 m long box
        assert occ[k, row, 22] == 0.0  # nothing at y = -3


def test_occluded_and_parked_objects_included_lights_excluded():
    rows = [dict(CAR, id=1, position=(5.0, 0.0), parked=True),
            dict(id=2, kind=ActorKind.PEDESTRIAN, position=(15.0, 3.0), length=0.5, width=0.5, height=1.8),
            dict(id=3, kind=ActorKind.TRAFFIC_LIGHT, position=(20.0, -6.0), length=0.4, width=0.4, height=5.0),
            dict(id=4, kind=ActorKind.STOP_SIGN, position=(10.0, -6.0), length=0.2, width=0.2, height=2.0)]
    labels = build_labels([scene(rows=rows)] * 6, 0)
    heat = labels["bev_map"][0]
    assert heat[25, 25] == 1.0 and heat[35, 28] == 1.0
    assert heat[40, 19] == 0.0 and heat[30, 19] == 0.0
    assert labels["occupancy"][0, 35, 28] == 1.0  # pedestrian smaller than a cell still marked
    assert labels["occupancy"][0, 40, 19] == 0.0


def test_pedestrian_heat_radius_is_scaled():
    ped = heat_radius(np.array([0.6]), np.array([0.6]), np.array([ActorKind.PEDESTRIAN]))
    same_box_as_car = heat_radius(np.array([0.6]), np.array([0.6]), np.array([ActorKind.CAR]))
    assert ped[0] > same_box_as_car[0]
    big = heat_radius(np.array([1.2]), np.array([1.2]), np.array([ActorKind.CAR]))
    np.testing.assert_allclose(ped, big)
    ped_heat = build_labels([scene(rows=[dict(id=1, kind=ActorKind.PEDESTRIAN, position=(5.0, 0.0), length=0.6,
                                              width=0.6)])], 0)["bev_map"][0]
    box_heat = build_labels([scene(rows=[dict(id=1, kind=ActorKind.CAR, position=(5.0, 0.0), length=0.6,
                                              width=0.6)])], 0)["bev_map"][0]
    assert ped_heat.sum() > box_heat.sum()


def test_waypoints_of_ego_driving_straight():
    for heading in (0.0, 1.0):
        direction = np.array([np.cos(heading), np.sin(heading)])
        scenes = [scene(time=t / 10, ego_pos=(3.0, 4.0) + 0.8 * t * direction, ego_heading=heading,
                        ego_vel=8.0 * direction) for t in range(21)]
        labels = build_labels(scenes, 0)
        assert labels["waypoints"].dtype == np.float32
        np.testing.assert_allclose(labels["waypoints"], [[4, 0], [8, 0], [12, 0], [16, 0]], atol=1e-5)
        assert labels["future_valid"].all()


def test_future_valid_at_episode_end():
    scenes = [scene(time=t / 10, ego_pos=(0.8 * t, 0.0), ego_vel=(8.0, 0.0),
                    rows=[dict(CAR, id=1, position=(10.0 + t, 2.0), velocity=(10.0, 0.0))]) for t in range(13)]
    labels = build_labels(scenes, 2)  # futures at frames 7, 12, (17), (22)
    np.testing.assert_array_equal(labels["future_valid"], [True, True, False, False])
    np.testing.assert_allclose(labels["waypoints"], [[4, 0], [8, 0], [8, 0], [8, 0]], atol=1e-5)
    np.testing.assert_array_equal(labels["occupancy"][2], labels["occupancy"][1])
    last = build_labels(scenes, 12)
    assert not last["future_valid"].any()
    np.testing.assert_allclose(last["waypoints"], 0.0, atol=1e-6)


def test_sign_labels_and_range_check():
    labels = build_labels([scene()], 0, light_state=1, stop_sign=True)
    assert labels["light_state"] == 1 and labels["light_state"].dtype == np.int64
    assert labels["stop_sign"] == 1 and labels["stop_sign"].dtype == np.int64
    assert not labels["bev_map"].any() and not labels["occupancy"].any()
    with pytest.raises(IndexError):
        build_labels([scene()], 1)


def test_objects_outside_the_grid_are_dropped():
    rows = [dict(CAR, id=1, position=(31.0, 0.0)), dict(CAR, id=2, position=(0.0, -26.0))]
    labels = build_labels([scene(rows=rows)], 0)
    assert not labels["bev_map"][1:].any()


def test_heading_has_no_seam_for_oncoming_traffic():
    """Cars at +179 deg and -179 deg relative to the ego are 2 deg apart, and so are their labels."""
    cars = [dict(CAR, id=i + 1, position=(10.0, 4.0 * i), heading=np.deg2rad(h), velocity=(0.0, 0.0))
            for i, h in enumerate((179.0, -179.0))]
    bev = build_labels([scene(rows=cars)], 0)["bev_map"]
    a, b = bev[5:7, 30, 25], bev[5:7, 30, 29]
    assert np.abs(a - b).max() < 0.04 and np.all(np.abs(np.hypot(*a) - 1) < 1e-5)


def test_hidden_occupancy_covers_only_the_hidden_actors():
    cars = [dict(CAR, id=1, position=(10.0, 0.0), heading=0.0, velocity=(0.0, 0.0)),
            dict(CAR, id=2, position=(10.0, 8.0), heading=0.0, velocity=(0.0, 0.0))]
    out = build_labels([scene(rows=cars)], 0, hidden_ids=np.array([2]))
    hidden, full = out["occupancy_hidden"], out["occupancy"]
    assert hidden.dtype == bool and hidden.shape == full.shape
    assert hidden[:, 30, 33].all() and not hidden[:, 30, 25].any() and full[:, 30, 25].all()
    assert "occupancy_hidden" not in build_labels([scene(rows=cars)], 0)


def test_the_visible_bev_map_has_the_seen_actors_only():
    cars = [dict(CAR, id=1, position=(10.0, 0.0), heading=0.0, velocity=(0.0, 0.0)),
            dict(CAR, id=2, position=(10.0, 8.0), heading=0.0, velocity=(0.0, 0.0))]
    out = build_labels([scene(rows=cars)], 0, hidden_ids=np.array([2]))
    visible, full = out["bev_map_visible"], out["bev_map"]
    assert visible.shape == full.shape and visible.dtype == np.float32
    assert full[0, 30, 33] == 1 and visible[0, 30, 33] < 0.01  # car 2's centre: in the full map only
    np.testing.assert_array_equal(visible[:, :, :29], full[:, :, :29])  # car 1, the same in both
    assert "bev_map_visible" not in build_labels([scene(rows=cars)], 0)
