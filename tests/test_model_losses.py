"""Losses: consistency loss behaviour, focal / regression terms, weights and switches."""

import pytest
import torch

from reasonnet_agent import consistency_loss, get_config, reasonnet_loss
from reasonnet_agent.bev_grid import ego_to_cell
from reasonnet_agent.losses import Targets, bev_map_loss, braking_frames, focal_loss, occupancy_loss, waypoint_loss
from reasonnet_agent.synthetic import synthetic_labels

CFG = get_config("tiny")


def occupied_at(x: float, y: float) -> torch.Tensor:
    """Occupancy (1, T_f, H, W) with a 6 m x 4 m obstacle centred at ego (x, y) at every step."""
    occ = torch.zeros(1, CFG.future_steps, CFG.bev_h, CFG.bev_w)
    row, col = ego_to_cell(torch.tensor(x), torch.tensor(y), CFG.bev_back, CFG.bev_w, CFG.bev_resolution)
    occ[..., row - 3 : row + 3, col - 2 : col + 2] = 1.0
    return occ


def test_consistency_loss_falls_when_a_waypoint_moves_off_an_occupied_cell():
    occ = occupied_at(10.0, 0.0)
    on = torch.tensor([[[2.5, 0.0], [5.0, 0.0], [7.5, 0.0], [10.0, 0.0]]])
    off = on.clone()
    off[0, 3] = torch.tensor([10.0, 6.0])  # same trajectory, last waypoint moved sideways off the obstacle
    cfg = get_config("tiny", consistency_lambda=0.0)
    assert consistency_loss(off, occ, cfg) < consistency_loss(on, occ, cfg) - 0.1

    # The gradient pushes the waypoint off the obstacle, i.e. it is differentiable in the waypoints.
    wp = on.clone()
    wp[0, 3, 1] = 1.5  # on the obstacle's left half
    wp.requires_grad_(True)
    consistency_loss(wp, occ, cfg).backward()
    assert wp.grad[0, 3, 1] < 0  # descending the loss increases y (moves left, off the obstacle)


def test_consistency_loss_rewards_longer_trajectories():
    occ = torch.zeros(1, CFG.future_steps, CFG.bev_h, CFG.bev_w)
    short = torch.tensor([[[1.0, 0.0], [2.0, 0.0], [3.0, 0.0], [4.0, 0.0]]])
    cfg = get_config("tiny", consistency_lambda=0.1)
    assert consistency_loss(short, occ, cfg).item() == pytest.approx(-0.1 * 4.0 / 4)
    assert consistency_loss(2 * short, occ, cfg) < consistency_loss(short, occ, cfg)


def test_focal_loss_is_small_for_a_correct_heat_map_and_large_for_a_wrong_one():
    target = torch.zeros(1, 10, 10)
    target[0, 4, 4] = 1.0
    target[0, 4, 5] = 0.6
    good = target.clamp(1e-3, 1 - 1e-3)
    bad = 1 - good
    assert focal_loss(good, target) < 0.01 < 10 < focal_loss(bad, target)


def test_bev_regression_counts_only_object_centres():
    target = torch.zeros(1, 8, 5, 5)
    target[0, 0, 2, 2] = 1.0
    target[0, 1:, 2, 2] = 1.0
    pred = target.clone()
    pred[0, 0] = pred[0, 0].clamp(1e-4, 1 - 1e-4)
    base = bev_map_loss(pred, target)
    pred[0, 1:, 0, 0] = 5.0  # error away from any centre: ignored
    assert bev_map_loss(pred, target) == base
    pred[0, 1:, 2, 2] = 3.0  # error of 2 on each of the 7 box channels at the centre
    assert (bev_map_loss(pred, target) - base).item() == pytest.approx(2.0)


def test_the_speed_channel_weighs_speed_weight_times_another_box_channel():
    target = torch.zeros(1, 8, 6, 6)
    target[0, 0, 2, 2] = 1.0
    pred = target.clone().clamp(1e-4, 1 - 1e-4)
    base = bev_map_loss(pred, target, speed_weight=4.0)
    extent, speed = pred.clone(), pred.clone()
    extent[0, 3, 2, 2] += 1.0  # an error of 1 m in the length
    speed[0, 7, 2, 2] += 1.0  # an error of 1 m/s in the speed
    assert (bev_map_loss(speed, target) - bev_map_loss(pred, target)).item() == pytest.approx(1 / 7)
    assert (bev_map_loss(extent, target, speed_weight=4.0) - base).item() == pytest.approx(1 / 10)
    assert (bev_map_loss(speed, target, speed_weight=4.0) - base).item() == pytest.approx(4 / 10)


def test_a_frame_where_the_expert_brakes_weighs_brake_weight_times_another_in_the_waypoint_loss():
    cruising = [[5.0, 0.0], [10.0, 0.0], [15.0, 0.0], [20.0, 0.0]]  # 10 m/s held
    stopping = [[5.0, 0.0], [8.0, 0.0], [9.0, 0.0], [9.2, 0.0]]  # 10 m/s, then 0.4 m/s over the last segment
    creeping = [[0.5, 0.0], [0.7, 0.0], [0.8, 0.0], [0.8, 0.0]]  # 1 m/s: too slow to count as braking
    target = torch.tensor([cruising, stopping, creeping])
    assert braking_frames(target).tolist() == [False, True, False]
    pred, valid = target + torch.tensor([1.0, 0.0]), torch.ones(3, 4)  # 1 m off at every step of every frame
    assert waypoint_loss(pred, target, valid).item() == pytest.approx(0.5)
    assert waypoint_loss(pred, target, valid, brake_weight=4.0).item() == pytest.approx((1 + 4 + 1) / 3 / 2)
    valid[1, -1] = 0  # a stop the episode does not hold to its last step is not weighed up
    assert waypoint_loss(pred, target, valid, brake_weight=4.0).item() == pytest.approx(11 / 12 / 2)


def test_a_hidden_actors_cell_weighs_hidden_weight_times_another_in_the_occupancy_loss():
    target = torch.zeros(1, 2, 4, 4)
    target[0, :, 1, 1] = target[0, :, 2, 2] = 1.0  # two actors; the one at (2, 2) is hidden from the sensors
    hidden = torch.zeros_like(target, dtype=torch.bool)
    hidden[0, :, 2, 2] = True
    pred = target.clamp(1e-3, 1 - 1e-3)
    missed_visible, missed_hidden = pred.clone(), pred.clone()
    missed_visible[0, :, 1, 1] = missed_hidden[0, :, 2, 2] = 0.5
    for kind in ("bce", "focal"):
        assert occupancy_loss(missed_hidden, target, kind, hidden=hidden).item() == pytest.approx(
            occupancy_loss(missed_visible, target, kind, hidden=hidden).item())  # weight 1: the paper's loss
        for weight in (3.0, 10.0):
            visible = occupancy_loss(missed_visible, target, kind, hidden=hidden, hidden_weight=weight)
            hidden_miss = occupancy_loss(missed_hidden, target, kind, hidden=hidden, hidden_weight=weight)
            base = occupancy_loss(pred, target, kind, hidden=hidden, hidden_weight=weight)
            assert (hidden_miss - base).item() == pytest.approx(weight * (visible - base).item(), rel=1e-3)
        with pytest.raises(ValueError, match="occupancy_hidden"):
            occupancy_loss(pred, target, kind, hidden_weight=3.0)


def test_a_pedestrian_centre_weighs_pedestrian_weight_times_a_vehicle_centre_in_the_bev_loss():
    target = torch.zeros(1, 8, 6, 6)
    target[0, 0, 1, 1] = target[0, 0, 4, 4] = 1.0
    target[0, 3, 1, 1], target[0, 3, 4, 4] = 4.5, 0.5  # box lengths: a car at (1, 1), a pedestrian at (4, 4)
    pred = torch.full((1, 8, 6, 6), 1e-3)
    pred[0, 1:] = target[0, 1:]  # exact boxes: only the heat term differs
    missed_car, missed_pedestrian = pred.clone(), pred.clone()
    missed_car[0, 0, 4, 4] = missed_pedestrian[0, 0, 1, 1] = 1 - 1e-3  # the other centre found
    for weight in (1.0, 10.0):
        car, pedestrian = bev_map_loss(missed_car, target, weight), bev_map_loss(missed_pedestrian, target, weight)
        assert pedestrian.item() == pytest.approx(weight * car.item(), rel=1e-3)


def test_total_loss_weights_and_switches():
    torch.manual_seed(0)
    lead = (2, 3)
    h, w, tf = CFG.bev_h, CFG.bev_w, CFG.future_steps
    outputs = {
        "waypoints": torch.randn(*lead, tf, 2),
        "bev_map": torch.rand(*lead, 8, h, w),
        "light_logits": torch.randn(*lead, 4),
        "stop_logit": torch.randn(lead),
        "occupancy": torch.rand(*lead, tf, h, w),
    }
    valid = torch.ones(*lead, tf, dtype=torch.bool)
    labels = Targets(
        waypoints=torch.randn(*lead, tf, 2),
        waypoint_valid=valid,
        bev_map=torch.rand(*lead, 8, h, w),
        occupancy=(torch.rand(*lead, tf, h, w) > 0.9).float(),
        future_valid=valid,
        light_state=torch.randint(0, 4, lead),
        stop_sign=torch.randint(0, 2, lead),
    )
    total, terms = reasonnet_loss(outputs, labels, CFG)
    assert set(terms) == {"waypoints", "bev", "sign", "occupancy", "consistency"}
    expected = 0.4 * terms["waypoints"] + 0.4 * terms["bev"] + 0.2 * terms["sign"] + 0.2 * terms["occupancy"] + 0.05 * terms["consistency"]
    assert total.item() == pytest.approx(expected.item())
    _, terms = reasonnet_loss(outputs, labels, get_config("tiny", use_consistency_loss=False))
    assert "consistency" not in terms
    _, terms = reasonnet_loss(outputs, labels, get_config("tiny", occupancy_loss="focal"))
    assert terms["occupancy"] > 0
    del outputs["occupancy"]  # stage 1 / no global reasoning
    _, terms = reasonnet_loss(outputs, labels, CFG)
    assert set(terms) == {"waypoints", "bev", "sign"}


def test_consistency_loss_gradient_is_finite_for_a_standing_vehicle():
    """All-zero waypoints (ego stopped) have zero-length segments: no NaN may reach the model."""
    wp = torch.zeros(2, CFG.future_steps, 2, requires_grad=True)
    occ = torch.rand(2, CFG.future_steps, CFG.bev_h, CFG.bev_w)
    consistency_loss(wp, occ, CFG).backward()
    assert torch.isfinite(wp.grad).all()


def test_consistency_loss_trains_only_the_waypoints():
    """The loss moves the plan off predicted obstacles; it must not erase the obstacles from the map."""
    wp = torch.tensor([[[2.0, 0.0], [4.0, 0.0], [6.0, 0.0], [8.0, 0.0]]], requires_grad=True)
    occ = torch.rand(1, CFG.future_steps, CFG.bev_h, CFG.bev_w, requires_grad=True)
    consistency_loss(wp, occ, CFG).backward()
    assert occ.grad is None and wp.grad.abs().sum() > 0


def test_masked_targets_do_not_count():
    """Noisy frames (label_clean False) and steps past the episode's end (future_valid False) add nothing."""
    lead, tf = (2, 3), CFG.future_steps
    labels = synthetic_labels(CFG, lead)
    pred = {"waypoints": labels.waypoints + 1.0, "occupancy": torch.full((*lead, tf, CFG.bev_h, CFG.bev_w), 0.5)}
    assert waypoint_loss(pred["waypoints"], labels.waypoints, labels.waypoint_valid) == pytest.approx(1.0)
    assert waypoint_loss(pred["waypoints"], labels.waypoints, torch.zeros_like(labels.waypoint_valid)) == 0
    none = torch.zeros_like(labels.future_valid)
    assert occupancy_loss(pred["occupancy"], labels.occupancy, "bce", none) == 0
    assert occupancy_loss(pred["occupancy"], labels.occupancy, "focal", none) == 0
    assert occupancy_loss(pred["occupancy"], labels.occupancy, "bce", labels.future_valid) > 0


def test_shape_mismatch_between_outputs_and_targets_is_an_error():
    labels = synthetic_labels(CFG, (2, 1))
    outputs = {"waypoints": labels.waypoints[None, :, 0], "bev_map": labels.bev_map, "light_logits": torch.zeros(2, 1, 4),
               "stop_logit": torch.zeros(2, 1)}  # waypoints (1, 2, T_f, 2) against targets (2, 1, T_f, 2)
    with pytest.raises(ValueError, match="'waypoints' has shape \\(1, 2, 4, 2\\) but target 'waypoints' has shape \\(2, 1, 4, 2\\)"):
        reasonnet_loss(outputs, labels, CFG)


def test_consistency_footprint_is_the_simulated_ego():
    """The footprint the consistency loss sweeps is the env's ego box (one definition in dos_envs.contract)."""
    import gymnasium as gym

    from dos_envs.contract import EGO_LENGTH, EGO_SIZE, EGO_WIDTH
    from reasonnet_agent.losses import footprint_points

    points = footprint_points(torch.tensor([[[5.0, 0.0]] * CFG.future_steps]), CFG)[0, 0]
    assert (points[:, 0].max() - points[:, 0].min()).item() == pytest.approx(EGO_LENGTH)
    assert (points[:, 1].max() - points[:, 1].min()).item() == pytest.approx(EGO_WIDTH)
    env = gym.make("dos_envs:dos/ParkedCars-v0", config={"sensors": {"enabled": False}})
    _, info = env.reset(options={"case": 0})
    assert tuple(info["privileged"]["scene"].ego_extent) == pytest.approx(EGO_SIZE)
    env.close()
