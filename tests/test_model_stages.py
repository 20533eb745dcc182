"""Gradients reach exactly the parameters each training stage trains."""

import pytest
import torch

from reasonnet_agent import ReasonNet, get_config, reasonnet_loss
from reasonnet_agent.ablations import BY_NAME
from reasonnet_agent.losses import waypoint_loss
from reasonnet_agent.synthetic import synthetic_labels, synthetic_observation


def module_of(name):
    return name.split(".")[0]


# the departures that add stage-2 modules (a plan readout; a motion cue and an object recall, parts of the temporal module)
ADDED = {"plan_reads_reasoning": True, "motion_lag": 2, "memory_object_map": True}


def wake_added_modules(model):
    """Their zero-initialised output layers, as after some training (at zero their input layers get no gradient)."""
    if model.plan_readout is not None:
        torch.nn.init.normal_(model.plan_readout.out.weight, std=0.1)
    for cue in (model.temporal.motion and model.temporal.motion.net, model.temporal.recall):
        if cue is not None:
            torch.nn.init.normal_(cue[-1].weight, std=0.1)


@pytest.mark.parametrize(
    "stage, added, trained",
    [
        (1, False, {"perception", "stage1_bev_head", "stage1_sign_head", "waypoint_decoder"}),
        (2, False, {"temporal", "global_reasoning", "sign_head", "waypoint_decoder"}),
        (1, True, {"perception", "stage1_bev_head", "stage1_sign_head", "waypoint_decoder"}),
        (2, True, {"temporal", "global_reasoning", "plan_readout", "sign_head", "waypoint_decoder"}),
    ],
)
def test_gradients_reach_exactly_the_stage_parameters(stage, added, trained):
    torch.manual_seed(0)
    # object_threshold 0 makes every object node valid so the object-node path is exercised too.
    cfg = get_config("tiny", object_threshold=0.0, **(ADDED if added else {}))
    model = ReasonNet(cfg, stage=stage).train()
    wake_added_modules(model)
    obs = synthetic_observation((2, 3), front=64, side=32, points=2048)
    obs["ego_pose"] = (torch.tensor([[1.0, 0.0, 0.0]]) * torch.arange(3.0)[:, None]).expand(2, -1, -1)  # 1 m a frame: the recall finds earlier frames
    loss, _ = reasonnet_loss(model.forward_clip(obs), synthetic_labels(cfg, (2, 3)), cfg)
    loss.backward()
    names = dict(model.named_parameters())
    with_grad = {n for n, p in names.items() if p.grad is not None}
    assert {module_of(n) for n in with_grad} == trained
    # every parameter of a trained module gets a gradient, and a non-zero one
    expected = {n for n in names if module_of(n) in trained}
    assert with_grad == expected
    zero = [n for n in with_grad if names[n].grad.abs().sum() == 0]
    assert zero == []
    assert {n for n, p in names.items() if p.requires_grad} == expected
    assert sum(len(g["params"]) for g in model.param_groups(1e-3, 1e-4, 0.07)) == len(expected)


def test_stage2_freezes_perception_statistics():
    model = ReasonNet(get_config("tiny"), stage=2).train()
    assert not model.perception.training and model.temporal.training
    bn = model.perception.lidar_backbone.pointnet[1]
    before = bn.running_mean.clone()
    model.forward_clip(synthetic_observation((1, 2), front=64, side=32, points=2048))
    assert torch.equal(before, bn.running_mean)
    model.set_stage(1)
    assert model.perception.training
    model.forward_clip(synthetic_observation((1, 2), front=64, side=32, points=2048))
    assert not torch.equal(before, bn.running_mean)


def test_stage1_backward_at_contract_image_sizes():
    """224^2 / 128^2 camera batches train (a channels-last conv backward once aborted the process)."""
    cfg = get_config("tiny")
    model = ReasonNet(cfg, stage=1).train()
    lead = (2, 2)
    loss, _ = reasonnet_loss(model.forward_clip(synthetic_observation(lead, points=2048)), synthetic_labels(cfg, lead), cfg)
    loss.backward()
    assert model.perception.image_backbone.stem[0].weight.grad.abs().sum() > 0


@pytest.mark.parametrize("added", [False, True])
@pytest.mark.parametrize("variant", list(BY_NAME))
def test_every_ablation_variant_gives_every_trainable_parameter_a_gradient(variant, added):
    """Data-parallel training (DDP) refuses parameters that get no gradient: each variant of `dos-train ablations`
    must build only what it uses."""
    torch.manual_seed(0)
    cfg = get_config("tiny", object_threshold=0.0, **(ADDED if added else {}), **BY_NAME[variant].overrides)
    model = ReasonNet(cfg, stage=2).train()
    obs = synthetic_observation((2, 4), front=64, side=32, points=2048)
    loss, _ = reasonnet_loss(model.forward_clip(obs), synthetic_labels(cfg, (2, 4)), cfg)
    loss.backward()
    missing = [n for n, p in model.named_parameters() if p.requires_grad and p.grad is None]
    assert missing == []


def waypoint_only_loss(model, cfg, obs):
    out = model.forward_clip(obs, burn_in=cfg.burn_in)
    target = synthetic_labels(cfg, out["waypoints"].shape[:2])
    return waypoint_loss(out["waypoints"], target.waypoints, target.waypoint_valid), out


def test_the_plan_reads_the_reasoning_only_with_plan_reads_reasoning():
    """Without the option (the paper) the stage-2 plan is a function of the current frame's perception, so the waypoint
    loss cannot reach the memory; with it, it reaches the temporal and global reasoning, and at initialisation the
    plan is stage 1's (the readout's output starts at zero)."""
    obs = synthetic_observation((2, 6), front=64, side=32, points=2048)
    for flag in (False, True):
        torch.manual_seed(0)
        cfg = get_config("tiny", object_threshold=0.0, plan_reads_reasoning=flag)
        model = ReasonNet(cfg, stage=1).eval()
        with torch.no_grad():
            stage1 = model.forward_clip(obs)["waypoints"][:, cfg.burn_in:]
        model.set_stage(2)
        model.train()
        loss, out = waypoint_only_loss(model, cfg, obs)
        torch.testing.assert_close(out["waypoints"], stage1)
        if flag:
            wake_added_modules(model)
            loss, _ = waypoint_only_loss(model, cfg, obs)
        loss.backward()
        reached = {module_of(n) for n, p in model.named_parameters() if p.grad is not None and p.grad.abs().sum() > 0}
        assert ({"temporal", "global_reasoning"} <= reached) == flag, reached


def test_the_motion_cue_reads_the_perception_of_motion_lag_frames_before():
    """Without a memory (T_s = T_l = 0) a frame's outputs depend on that frame alone; with `motion_lag` k they also
    depend on frame t - k (the first frame while t < k), and at initialisation they are those without the cue."""
    obs = synthetic_observation((1, 5), front=64, side=32, points=2048)
    changed = {k: v.clone() for k, v in obs.items()}
    changed["lidar"][:, 0] = changed["lidar"][:, 0].flip(0)  # another frame 0 (the points in another order
    changed["lidar"][:, 0, :, 1] *= -1.0  # and mirrored left-right)
    outputs = {}
    for lag in (0, 2):
        torch.manual_seed(0)
        cfg = get_config("tiny", short_term_frames=0, long_term_frames=0, motion_lag=lag)
        model = ReasonNet(cfg, stage=2).eval()
        with torch.no_grad():
            outputs[lag] = model.forward_clip(obs)["bev_map"]
            if lag:
                torch.nn.init.normal_(model.temporal.motion.net[-1].weight, std=0.5)
            first, second = model.forward_clip(obs)["bev_map"], model.forward_clip(changed)["bev_map"]
        for t in range(1, 5):
            same = torch.allclose(first[:, t], second[:, t])
            assert same == (t > lag), (lag, t)
    torch.testing.assert_close(outputs[0], outputs[2])


def test_stage2_keeps_stage1s_waypoint_gru_when_told_and_the_plan_still_learns_through_it():
    torch.manual_seed(0)
    cfg = get_config("tiny", object_threshold=0.0, plan_reads_reasoning=True, stage2_trains_waypoint_decoder=False)
    model = ReasonNet(cfg, stage=2).train()
    assert not any(p.requires_grad for p in model.waypoint_decoder.parameters())
    wake_added_modules(model)
    loss, _ = waypoint_only_loss(model, cfg, synthetic_observation((2, 6), front=64, side=32, points=2048))
    loss.backward()
    reached = {module_of(n) for n, p in model.named_parameters() if p.grad is not None and p.grad.abs().sum() > 0}
    assert {"plan_readout", "temporal", "global_reasoning"} <= reached and "waypoint_decoder" not in reached
