"""Rule baselines: what they perceive (only the visible), and the reasoning rule each adds."""
from __future__ import annotations

import numpy as np
import pytest

from dos_envs.simulation.path import Path
from dos_envs.simulation.scene import Actors, ActorKind, LightState, Scene
from dos_envs.views import PerceptionView, PrivilegedView
from experts.baselines import SocialAgent, TrackingAgent, VisibleRulesAgent


def perception(actors: Actors, visible, t: float = 0.0, light=LightState.RED, ego_x: float = 0.0,
               light_id: int | None = None) -> PerceptionView:
    """What the agents are handed: the perception view of a ground truth in which `visible` flags the seen."""
    route = Path.through([[ego_x - 10.0, 0.0], [200.0, 0.0]])
    scene = Scene(t, np.array([ego_x, 0.0]), 0.0, np.array([10.0, 0.0]), actors=actors)
    truth = PrivilegedView(scene=scene, ego_speed=10.0, route=route, route_s=ego_x + 10.0,
                           target_point=np.array([15.0, 0.0]), command=0, junction_distance=np.inf,
                           stop_line_distance=np.inf, stop_sign=False, free_speed=10.0, light_state=int(light),
                           light_id=light_id, visibility=lambda: np.asarray(visible, bool))
    return PerceptionView.of(truth)


def car(actor_id, x, y=0.0, vx=0.0, kind=ActorKind.CAR, **kw):
    return dict(id=actor_id, kind=kind, position=[x, y], heading=0.0, velocity=[vx, 0.0], length=4.6, width=1.9,
                height=1.5, **kw)


def test_visible_agent_perceives_exactly_the_visible_actors():
    actors = Actors.from_rows([car(1, 20.0), car(2, 40.0), car(3, 60.0)])
    scene, light = VisibleRulesAgent().perceive(perception(actors, [True, False, True]))
    assert scene.actors.id.tolist() == [1, 3]
    assert light == LightState.NONE  # no visible traffic light: its state is unknown


def test_visible_agent_reads_the_light_only_while_the_pole_is_visible():
    pole = dict(id=9, kind=ActorKind.TRAFFIC_LIGHT, position=[30.0, 5.0], length=0.5, width=0.5, height=4.5,
                light_state=LightState.RED)
    actors = Actors.from_rows([pole])
    assert VisibleRulesAgent().perceive(perception(actors, [True], light_id=9))[1] == LightState.RED
    assert VisibleRulesAgent().perceive(perception(actors, [False], light_id=9))[1] == LightState.NONE
    # a visible light that does not govern the next stop line tells nothing about it
    assert VisibleRulesAgent().perceive(perception(actors, [True], light_id=4))[1] == LightState.NONE


def test_visible_agent_brakes_for_a_visible_obstacle_but_not_a_hidden_one():
    actors = Actors.from_rows([car(1, 15.0)])  # standing car 15 m ahead in the ego's lane
    agent = VisibleRulesAgent()
    seen = agent.act({}, {"perception": perception(actors, [True], light=LightState.NONE)})
    hidden = agent.act({}, {"perception": perception(actors, [False], light=LightState.NONE)})
    assert seen[0] < -0.3 and hidden[0] >= 0.0


def test_tracking_keeps_a_hidden_vehicle_at_each_speed_it_may_have_slowed_to():
    agent = TrackingAgent(memory_s=2.0)
    agent.reset()
    moving = Actors.from_rows([car(7, 30.0, y=3.5, vx=-8.0)])
    agent.perceive(perception(moving, [True], t=0.0))
    later = Actors.from_rows([car(7, 22.0, y=3.5, vx=-8.0)])
    scene, _ = agent.perceive(perception(later, [False], t=1.0))
    assert len(scene.actors) == 3 and (scene.actors.id < 0).all()  # ghosts, not actors seen now
    # 30 m - 8, 6 and 4 m/s x 1 s, each moving on at its hypothesis' speed
    np.testing.assert_allclose(scene.actors.position, [[22.0, 3.5], [24.0, 3.5], [26.0, 3.5]])
    np.testing.assert_allclose(scene.actors.velocity[:, 0], [-8.0, -6.0, -4.0])
    scene, _ = agent.perceive(perception(later, [False], t=2.5))  # older than memory_s: forgotten
    assert len(scene.actors) == 0


def test_tracking_keeps_a_hidden_standing_vehicle_once():
    agent = TrackingAgent()
    agent.reset()
    parked = Actors.from_rows([car(3, 30.0, y=-3.5, vx=0.0)])
    agent.perceive(perception(parked, [True], t=0.0))
    scene, _ = agent.perceive(perception(parked, [False], t=1.0))
    assert len(scene.actors) == 1
    np.testing.assert_allclose(scene.actors.position[0], [30.0, -3.5])


def test_tracking_slows_down_past_a_hidden_pedestrian_it_saw():
    ped = dict(id=5, kind=ActorKind.PEDESTRIAN, position=[40.0, -6.0], length=0.5, width=0.5, height=1.75)
    agent = TrackingAgent()
    agent.reset()
    actors = Actors.from_rows([ped])
    p_seen = perception(actors, [True], t=0.0, light=LightState.NONE)
    agent.perceive(p_seen)
    p_hidden = perception(actors, [False], t=1.0, light=LightState.NONE, ego_x=20.0)
    scene, _ = agent.perceive(p_hidden)
    cap = agent.caution_speed(scene, p_hidden.route, p_hidden.route_s)
    fresh = TrackingAgent()
    fresh.reset()
    scene_fresh, _ = fresh.perceive(p_hidden)  # never saw it: no reason for caution
    assert cap < 10.0 and fresh.caution_speed(scene_fresh, p_hidden.route, p_hidden.route_s) == np.inf


@pytest.mark.parametrize("cause", [False, True])
def test_social_infers_a_hazard_from_unexplained_braking(cause):
    agent = SocialAgent()
    agent.reset()
    rows = [car(3, 25.0, y=-3.5, vx=10.0, kind=ActorKind.TRUCK)]
    agent.perceive(perception(Actors.from_rows(rows), [True], t=0.0, light=LightState.NONE))
    rows = [car(3, 25.8, y=-3.5, vx=5.0, kind=ActorKind.TRUCK)]  # 5 m/s lost in 0.1 s
    visible = [True]
    if cause:
        rows.append(car(4, 33.0, y=-3.5))  # a standing car right in front of it explains the braking
        visible.append(True)
    scene, _ = agent.perceive(perception(Actors.from_rows(rows), visible, t=0.1, light=LightState.NONE))
    phantoms = scene.actors.id < 0
    assert phantoms.any() != cause
    if not cause:
        # the inferred hazard lies across the road just in front of the braking truck, covering our lane
        assert scene.actors.position[phantoms][0, 0] > 25.8 and scene.actors.width[phantoms][0] >= 7.0


def test_social_acts_on_an_alarm_only_once_it_is_react_after_s_old():
    agent = SocialAgent(react_after_s=0.3)
    agent.reset()
    phantoms = []
    for k, vx in enumerate([10.0, 5.0, 4.0, 3.0, 2.0, 1.0]):  # the truck brakes from t = 0.1 s
        rows = [car(3, 25.0 + k, y=-3.5, vx=vx, kind=ActorKind.TRUCK)]
        scene, _ = agent.perceive(perception(Actors.from_rows(rows), [True], t=0.1 * k, light=LightState.NONE))
        phantoms.append(bool((scene.actors.id < 0).any()))
    assert phantoms == [False, False, False, False, True, True]  # raised at 0.1 s, acted on from 0.4 s
