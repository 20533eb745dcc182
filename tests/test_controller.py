"""ReasonNet's controller on hand-made predictions, and the agent driving one episode end to end."""
from __future__ import annotations

import numpy as np
import pytest
import torch

from dos_envs.contract import MAX_DECELERATION, action_to_controls
from reasonnet_agent import get_config
from reasonnet_agent.controller import Controller, ControllerConfig

CFG = get_config("tiny")
H, W = CFG.bev_h, CFG.bev_w


def prediction(speed_ahead: float = 8.0, curve: float = 0.0, light: int = 0, stop: bool = False,
               object_at: tuple[float, float] | None = None) -> dict[str, torch.Tensor]:
    """Waypoints at `speed_ahead` m/s bending left with curvature `curve` (1/m); a clear map unless an object
    sits at ego-frame `object_at`."""
    s = speed_ahead * 0.5 * np.arange(1, 5)
    wp = np.stack([np.sin(curve * s) / curve if curve else s, (1 - np.cos(curve * s)) / curve if curve else 0 * s], 1)
    bev = torch.zeros(1, 8, H, W)
    if object_at is not None:
        row, col = int(object_at[0] + CFG.bev_back), int(object_at[1] + W / 2)
        bev[0, 0, row - 1 : row + 2, col - 1 : col + 2] = 1.0
    light_logits = torch.full((1, 4), -5.0)
    light_logits[0, light] = 5.0
    return {"waypoints": torch.tensor(wp, dtype=torch.float32)[None], "bev_map": bev, "light_logits": light_logits,
            "stop_logit": torch.tensor([5.0 if stop else -5.0]), "occupancy": torch.zeros(1, 4, H, W)}


def drive(controller: Controller, make, speed: float, steps: int, dt: float = 0.1, speed_limit: float | None = None):
    """Integrate the ego's speed and travelled distance under the controller's actions."""
    speeds, distance = [], 0.0
    for i in range(steps):
        accel, _ = action_to_controls(controller.step(make(i, distance), speed, speed_limit))
        speed = max(speed + accel * dt, 0.0)
        distance += speed * dt
        speeds.append(speed)
    return np.array(speeds), distance


def test_clear_road_accelerates_to_the_target_speed_and_holds_it():
    speeds, _ = drive(Controller(CFG), lambda i, d: prediction(8.0), speed=0.0, steps=150)
    assert speeds[20] > 4.0 and abs(speeds[-50:] - 8.0).max() < 0.5


def test_the_speed_asked_for_stays_within_the_routes_limit():
    controller = Controller(CFG)
    speeds, _ = drive(controller, lambda i, d: prediction(12.0), speed=8.0, steps=150, speed_limit=9.0)
    assert controller.last["desired_speed"] == pytest.approx(9.0) and abs(speeds[-50:] - 9.0).max() < 0.3
    unlimited = Controller(CFG, ControllerConfig(speed_limit_factor=None))
    unlimited.step(prediction(12.0), 8.0, speed_limit=9.0)
    assert unlimited.last["desired_speed"] == pytest.approx(12.0)


def test_an_object_ahead_on_the_path_brakes_hard():
    c = Controller(CFG)
    accel, _ = action_to_controls(c.step(prediction(8.0, object_at=(9.0, 0.0)), speed=8.0))
    assert accel == pytest.approx(-MAX_DECELERATION) and c.last["brake"] == "object on the planned path"
    accel, _ = action_to_controls(Controller(CFG).step(prediction(8.0, object_at=(9.0, 8.0)), speed=8.0))
    assert accel >= 0  # beside the path: no reason to brake


def test_occupancy_under_the_ego_is_an_emergency_stop():
    out = prediction(8.0)
    out["occupancy"][0, 0, int(CFG.bev_back) - 1 : int(CFG.bev_back) + 2, W // 2 - 1 : W // 2 + 1] = 0.9
    c = Controller(CFG)
    assert action_to_controls(c.step(out, 5.0))[0] == pytest.approx(-MAX_DECELERATION)


def test_waypoints_that_slow_down_brake_at_brake_gain_times_the_deceleration_they_imply():
    # the expert braking at 4 m/s^2 from 9 m/s: its waypoints at 0.5 s steps under constant deceleration
    t = 0.5 * np.arange(1, 5)
    x = np.minimum(9.0 * t - 2.0 * t**2, 9.0**2 / 8.0)
    out = prediction()
    out["waypoints"] = torch.tensor(np.stack([x, 0 * x], 1), dtype=torch.float32)[None]
    for gain, expected in ((1.0, 4.0), (ControllerConfig().brake_gain, 4.0 * ControllerConfig().brake_gain),
                           (3.0, MAX_DECELERATION)):
        c = Controller(CFG, ControllerConfig(brake_gain=gain))
        accel, _ = action_to_controls(c.step(out, speed=9.0))
        assert c.last["brake"] == "slowing down" and accel == pytest.approx(-expected, abs=0.15), gain


def test_a_plan_that_slows_after_its_first_second_brakes_now():
    """Trained by L1 on braking it did not see coming, the model puts the slow-down late in its plan (in #2
    beside a braking truck: 12.3, 11.4, 8.3 m/s per segment); the brake reads the second segment too."""
    out = prediction()
    out["waypoints"] = torch.tensor([[6.0, 0.0], [12.0, 0.0], [15.0, 0.0], [18.0, 0.0]])[None]  # 12, 12, 6, 6 m/s
    first_only = Controller(CFG, ControllerConfig(brake_segments=1))
    assert action_to_controls(first_only.step(out, speed=12.0))[0] >= 0.0
    c = Controller(CFG)
    accel, _ = action_to_controls(c.step(out, speed=12.0))
    implied = (12.0 - 6.0) / 1.25  # to the third segment's speed by the time it is driven
    assert c.last["brake"] == "slowing down" and accel == pytest.approx(-c.cfg.brake_gain * implied, abs=0.05)


def test_a_launch_from_rest_goes_although_its_first_waypoint_is_centimetres_ahead():
    t = 0.5 * np.arange(1, 5)
    out = prediction()
    out["waypoints"] = torch.tensor(np.stack([0.5 * 1.0 * t**2, 0 * t], 1), dtype=torch.float32)[None]  # 1 m/s^2
    c = Controller(CFG)
    accel, _ = action_to_controls(c.step(out, speed=0.0))
    assert c.last["brake"] is None and accel > 0


def test_occupancy_on_a_future_waypoint_brakes_only_when_those_horizons_are_checked():
    out = prediction(8.0)  # the ego's box at waypoint 1 (+1 s) is 8 m ahead
    out["occupancy"][0, 1, int(CFG.bev_back) + 7 : int(CFG.bev_back) + 10, W // 2 - 1 : W // 2 + 1] = 0.9
    # the paper's rule (no speed cap from the occupancy ahead): the current box only
    assert action_to_controls(Controller(CFG, ControllerConfig(occupancy_cap_threshold=None)).step(out, 8.0))[0] >= 0
    c = Controller(CFG, ControllerConfig(occupancy_horizons=2))
    assert action_to_controls(c.step(out, 8.0))[0] == pytest.approx(-MAX_DECELERATION)
    assert c.last["brake"] == "occupancy on the path at +1.0 s"
    beside = prediction(8.0)  # 1-3 m right of the path at +1 s, beside the box: only a box grown by 1 m meets it
    beside["occupancy"][0, 1, int(CFG.bev_back) + 7 : int(CFG.bev_back) + 10, W // 2 - 3 : W // 2 - 1] = 0.9
    no_cap = ControllerConfig(occupancy_horizons=2, occupancy_cap_threshold=None)
    assert action_to_controls(Controller(CFG, no_cap).step(beside, 8.0))[0] >= 0
    c = Controller(CFG, ControllerConfig(occupancy_horizons=2, occupancy_margin=1.0))
    assert action_to_controls(c.step(beside, 8.0))[0] == pytest.approx(-MAX_DECELERATION)


def moving_object(x: float, y: float, heading_deg: float, speed: float, width: float) -> dict[str, torch.Tensor]:
    """A 10 m/s plan straight ahead and one BEV object, its centre cell at ego (x, y), moving at `speed` m/s."""
    out = prediction(10.0)
    row, col = int(x + CFG.bev_back), int(y + W / 2)
    out["bev_map"][0, :, row, col] = torch.tensor([0.9, x - (row + 0.5 - CFG.bev_back), y - (col + 0.5 - W / 2), width,
                                                   width, np.sin(np.radians(heading_deg)), np.cos(np.radians(heading_deg)), speed])
    return out


def test_an_object_crossing_into_the_path_brakes_only_when_its_motion_is_checked():
    # a pedestrian 15 m ahead and 4 m right, walking left at 2.5 m/s: beside the path now, in it at +1.5 s
    walker = moving_object(15.0, -4.0, 90.0, 2.5, 0.5)
    assert action_to_controls(Controller(CFG).step(walker, 10.0))[0] >= 0  # the paper's rule: where it is now
    c = Controller(CFG, ControllerConfig(bev_motion_horizons=4))
    assert action_to_controls(c.step(walker, 10.0))[0] == pytest.approx(-MAX_DECELERATION)
    assert c.last["brake"] == "moving object on the path at +1.5 s"
    c = Controller(CFG, ControllerConfig(bev_motion_horizons=2))  # +1.5 s is not looked at
    assert action_to_controls(c.step(walker, 10.0))[0] >= 0
    # a truck in the next lane, its heading 20 deg off (as a single-frame map may have it): moved on at 10 m/s it
    # would cut into the path at +1 s, but an object heading the ego's way is left to the plan
    truck = moving_object(4.0, 3.5, -20.0, 10.0, 2.5)
    assert action_to_controls(Controller(CFG, ControllerConfig(bev_motion_horizons=4)).step(truck, 10.0))[0] >= 0
    assert action_to_controls(Controller(CFG, ControllerConfig(bev_motion_horizons=4)).step(
        moving_object(4.0, 3.5, -60.0, 10.0, 2.5), 10.0))[0] == pytest.approx(-MAX_DECELERATION)


def test_at_rest_under_waypoints_that_stay_it_creeps_after_a_while_unless_something_is_ahead():
    def stay(i, d, **kw):
        out = prediction(**kw)
        out["waypoints"] = torch.zeros_like(out["waypoints"])
        return out

    speeds, _ = drive(Controller(CFG), stay, speed=0.0, steps=50)
    assert speeds[:25].max() == 0.0 and speeds.max() > 1.0  # 3 s at rest, then it moves
    speeds, _ = drive(Controller(CFG), lambda i, d: stay(i, d, object_at=(5.0, 0.0)), speed=0.0, steps=50)
    speeds_red, _ = drive(Controller(CFG), lambda i, d: stay(i, d, light=1), speed=0.0, steps=50)
    assert speeds.max() < 0.5 and speeds_red.max() == 0.0  # not into an object, nor through a red light


def test_a_red_light_stops_the_ego_before_the_line():
    line = 20.0  # red predicted from 20 m before the line at 8 m/s
    speeds, distance = drive(Controller(CFG), lambda i, d: prediction(8.0, light=1), speed=8.0, steps=60)
    assert speeds[-1] == 0.0 and distance < line


def test_a_stop_sign_gives_a_full_stop_then_it_goes():
    # waypoints slowing toward the line (1.5 m/s asked) with a sign predicted all along
    speeds, _ = drive(Controller(CFG), lambda i, d: prediction(1.5, stop=True), speed=6.0, steps=80)
    stopped = np.flatnonzero(speeds == 0.0)
    assert len(stopped) >= 10  # a full stop, held (stop_hold_s = 1 s), although the waypoints asked 1.5 m/s
    assert speeds[-1] > 1.0 and stopped[-1] < len(speeds) - 20  # then it goes, the sign still predicted


def test_a_stop_sign_seen_from_afar_stops_the_ego_inside_the_zone_and_rearms_once_passed():
    # the sign first predicted at the label's range, 30 m before its line, at cruise: a gentle stop 22-30 m on
    # (inside the criterion's 8 m zone), not at once
    speeds, distance = drive(Controller(CFG), lambda i, d: prediction(8.0, stop=True), speed=8.0, steps=60)
    rest = int(np.flatnonzero(speeds == 0.0)[0])
    travelled = np.cumsum(speeds) * 0.1
    assert 22.0 < travelled[rest] < 30.0 and np.diff(speeds).min() > -0.41  # at most stop_deceleration
    # served, the sign behind (no sign for stop_rearm_s), then the next one: another full stop
    sign = lambda i, d: prediction(1.5, stop=not 40 <= i < 55)
    speeds, _ = drive(Controller(CFG), sign, speed=6.0, steps=110)
    at_rest = np.flatnonzero(speeds == 0.0)
    assert at_rest.min() < 40 and at_rest.max() > 55  # stopped for both signs


def test_a_left_bend_steers_left_and_a_right_bend_right():
    _, left = action_to_controls(Controller(CFG).step(prediction(8.0, curve=0.05), 8.0))
    _, right = action_to_controls(Controller(CFG).step(prediction(8.0, curve=-0.05), 8.0))
    assert left > 0.02 and right < -0.02


def test_the_steering_comes_back_when_the_waypoints_straighten():
    """1 s of waypoints bending left, then straight ones: the wheels are straight again within 0.3 s, not
    held into the turn by the memory of the bend (the ego cut #3's left turn that way)."""
    controller = Controller(CFG)
    turning = [action_to_controls(controller.step(prediction(3.0, curve=0.1), 3.0))[1] for _ in range(10)]
    after = [action_to_controls(controller.step(prediction(3.0), 3.0))[1] for _ in range(3)]
    assert turning[-1] > 0.05 and abs(after[-1]) < 0.05 * turning[-1]


def tiny_checkpoint(tmp_path, stage: int):
    """An untrained tiny model saved as a checkpoint of `stage`, with small sensors."""
    from reasonnet_agent import ReasonNet
    from reasonnet_agent.checkpoint import model_state, save_checkpoint
    from dos_envs.sensors.config import resolve_config

    sensors = resolve_config({"front": {"width": 48, "height": 48}, **{n: {"width": 32, "height": 32} for n in ("left", "right", "rear", "focus")},
                              "lidar": {"points": 1024, "channels": 8, "azimuth_steps": 128}})
    path = tmp_path / f"stage{stage}.pt"
    save_checkpoint(path, {**model_state(ReasonNet(CFG, stage=stage), CFG, sensors, stage), "train_config": {}, "dataset": {}})
    return str(path)


def tiny_agent(tmp_path, stage: int, env_id: str):
    """The agent of `tiny_checkpoint`, reset, and the env it needs at case 0 with its first observation."""
    import gymnasium as gym

    from reasonnet_agent.agent import ReasonNetAgent

    path = tiny_checkpoint(tmp_path, stage)
    agent, env = ReasonNetAgent(path), gym.make(env_id, config=ReasonNetAgent.env_config_for(path))
    obs, _ = env.reset(options={"case": 0})
    agent.reset()
    return agent, env, obs


def test_the_agent_drives_an_episode_from_the_observation_alone(tmp_path):
    """An untrained tiny model in a checkpoint: one episode end to end, valid actions, bounded memory."""
    import gymnasium as gym

    agent, env, obs = tiny_agent(tmp_path, 2, "dos_envs:dos/ParkedCars-v0")
    for _ in range(60):
        action = agent.act(obs, {})
        assert action.shape == (2,) and np.all(np.abs(action) <= 1) and np.all(np.isfinite(action))
        obs, _, terminated, truncated, _ = env.step(action)
        assert agent.model.memory.num_frames() <= CFG.max_memory_frames
        if terminated or truncated:
            break
    panels = agent.dashboard_panels(focus=np.array([10.0, 2.0]))  # what it thought at the last step
    bev, occupancy, attention = panels.values()
    assert bev.shape == (H, W, 3) and occupancy.shape == (H, CFG.future_steps * W)
    frames = CFG.max_memory_frames
    assert attention.shape == (CFG.grid_h, frames * CFG.grid_w + frames - 1)
    env.close()
    wrong = gym.make("dos_envs:dos/ParkedCars-v0")
    obs, _ = wrong.reset(options={"case": 0})
    agent.reset()
    agent.checked = False
    with pytest.raises(ValueError, match=r"'front' is \(224, 224, 3\), the checkpoint was trained with \(48, 48, 3\)"):
        agent.act(obs, {})
    wrong.close()


def test_a_stage_1_checkpoint_drives_from_its_single_frame_plan(tmp_path):
    """Not with the stage-2 modules it never trained: its outputs have no occupancy and its memory stays empty."""
    agent, env, obs = tiny_agent(tmp_path, 1, "dos_envs:dos/SuddenBrake-v0")
    for _ in range(5):
        action = agent.act(obs, {})
        assert action.shape == (2,) and np.all(np.abs(action) <= 1)
        obs, *_ = env.step(action)
    assert agent.model.stage == 1 and "occupancy" not in agent.outputs and agent.model.memory is None
    env.close()


def occupancy_at(x: float, y: float = 0.0, horizon: int = 3, p: float = 0.9) -> dict[str, torch.Tensor]:
    out = prediction(8.0)
    row, col = int(x + CFG.bev_back), int(y + W / 2)
    out["occupancy"][0, horizon, row - 1 : row + 1, col - 1 : col + 1] = p
    return out


def test_occupancy_predicted_ahead_caps_the_speed_so_that_the_ego_stops_short_of_it():
    c = Controller(CFG)
    accel, _ = action_to_controls(c.step(occupancy_at(12.0), speed=8.0))
    ahead = c.occupancy_ahead(occupancy_at(12.0), np.array([[4.0, 0], [8, 0], [12, 0], [16, 0]]))
    assert 8.0 < ahead < 11.0  # from the front bumper to the occupied cells' near edge
    assert accel < 0 and c.last["desired_speed"] == c.last["occupancy_cap"] < 8.0
    assert c.last["occupancy_cap"] == pytest.approx(np.sqrt(2 * 4.0 * (ahead - 3.0)), rel=1e-6)
    # driven on, the ego comes to rest in front of it and stays there (no creep into it)
    speeds, distance = drive(Controller(CFG), lambda i, d: occupancy_at(20.0 - d), speed=10.0, steps=80)
    assert speeds[-1] == 0.0 and 20.0 - distance > 1.0 + 2.0
    # beside the path, or below the threshold, or with the cap switched off: no reason to slow
    for out, cfg in ((occupancy_at(20.0, y=6.0), ControllerConfig()), (occupancy_at(20.0, p=0.3), ControllerConfig()),
                     (occupancy_at(20.0), ControllerConfig(occupancy_cap_threshold=None))):
        accel, _ = action_to_controls(Controller(CFG, cfg).step(out, speed=8.0))
        assert accel >= 0


def test_the_recall_panel_shows_the_recalled_heat_with_the_focus_marked():
    from reasonnet_agent.panels import FOCUS_RGB, prediction_panels

    recalled = torch.zeros(1, 1, H, W)
    recalled[0, 0, 30, 10] = 1.0  # 10 m ahead, 15 m to the right
    panels = prediction_panels(prediction(), CFG, None, np.array([5.5, 0.5]), recalled)  # focus: row 25, col 25
    image = panels["memory: recalled object heat"]
    assert image.shape == (H, W, 3)
    # forward up and the ego's left on the left: (row, col) is drawn at (H - 1 - row, W - 1 - col)
    assert tuple(image[H - 1 - 30, W - 1 - 10]) == (200, 200, 200)
    assert tuple(image[H - 1 - 25, W - 1 - 25]) == FOCUS_RGB
    assert image.sum() == 3 * 200 + sum(FOCUS_RGB)
    assert "memory: recalled object heat" not in prediction_panels(prediction(), CFG, None, None)
