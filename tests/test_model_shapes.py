"""ReasonNet output shapes for every config, config registry behaviour, input handling."""

import numpy as np
import pytest
import torch

from dos_envs.contract import NUM_LIGHT_STATES
from dos_envs.labels import BEV_CHANNELS, grid_index
from reasonnet_agent import ReasonNet, config_names, get_config
from reasonnet_agent.synthetic import synthetic_observation

# The CPU configs take the contract's full image sizes; the paper config runs once at small sizes
# (sizes are read from the tensors, so this exercises the same code).
SIZES = {"tiny": dict(front=64, side=32, points=2048), "cpu": dict(front=128, side=64, points=4096), "small": dict(points=4096), "paper": dict(front=96, side=64, points=4096)}


def expected_shapes(cfg, lead):
    h, w, tf = cfg.bev_h, cfg.bev_w, cfg.future_steps
    return {
        "waypoints": (*lead, tf, 2),
        "bev_map": (*lead, BEV_CHANNELS, h, w),
        "occupancy": (*lead, tf, h, w),
        "light_logits": (*lead, NUM_LIGHT_STATES),
        "stop_logit": lead,
    }


@pytest.mark.parametrize("name", config_names())
def test_clip_output_shapes(name):
    torch.manual_seed(0)
    cfg = get_config(name)
    model = ReasonNet(cfg).eval()
    clip = (1, 2) if name == "paper" else (2, 3)
    with torch.no_grad():
        out = model.forward_clip(synthetic_observation(clip, **SIZES[name]))
    assert {k: tuple(v.shape) for k, v in out.items()} == expected_shapes(cfg, clip)
    assert out["bev_map"][:, :, 0].min() >= 0 and out["bev_map"][:, :, 0].max() <= 1
    assert out["occupancy"].min() >= 0 and out["occupancy"].max() <= 1
    assert all(torch.isfinite(v).all() for v in out.values())


def test_stage1_outputs_and_no_global_switch():
    cfg = get_config("tiny", use_global_reasoning=False)
    model = ReasonNet(cfg).eval()
    obs = synthetic_observation((2, 2), **SIZES["tiny"])
    with torch.no_grad():
        stage2 = model.forward_clip(obs)
        model.set_stage(1)
        stage1 = model.forward_clip(obs)
    expected = expected_shapes(cfg, (2, 2))
    del expected["occupancy"]
    assert {k: tuple(v.shape) for k, v in stage2.items()} == expected
    assert {k: tuple(v.shape) for k, v in stage1.items()} == expected
    assert model.global_reasoning is None and model.sign_head.net[0].in_features == cfg.dim


def test_sign_head_width_follows_global_sign_switch():
    assert ReasonNet(get_config("tiny")).sign_head.net[0].in_features == 2 * get_config("tiny").dim
    assert ReasonNet(get_config("tiny", use_global_sign_feature=False)).sign_head.net[0].in_features == get_config("tiny").dim


def test_step_accepts_unbatched_numpy_observation():
    model = ReasonNet(get_config("tiny")).eval()
    obs = {k: v.numpy() for k, v in synthetic_observation((), **SIZES["tiny"]).items()}
    assert obs["front"].shape == (64, 64, 3) and obs["command"].shape == ()
    model.reset()
    out = model.step(obs)
    assert out["waypoints"].shape == (1, 4, 2) and out["occupancy"].shape == (1, 4, 50, 50)


def test_get_config_rejects_unknown_names_and_keys():
    with pytest.raises(KeyError, match="unknown ReasonNet config"):
        get_config("huge")
    with pytest.raises(TypeError, match="unknown ReasonNetConfig key"):
        get_config("tiny", memory_size=3)
    with pytest.raises(ValueError, match="long_term_selection"):
        get_config("tiny", long_term_selection="lru")
    assert get_config("tiny", short_term_frames=0, long_term_frames=0).max_memory_frames == 0


def test_paper_config_matches_the_appendix():
    cfg = get_config("paper")
    assert (cfg.dim, cfg.key_dim, cfg.encoder_layers, cfg.bev_decoder_layers, cfg.occupancy_decoder_layers) == (256, 64, 1, 3, 3)
    assert (cfg.short_term_frames, cfg.long_term_frames, cfg.memory_every, cfg.future_steps) == (4, 2, 2, 4)
    assert (cfg.pillar_size, cfg.bev_h, cfg.bev_w, cfg.bev_back, cfg.feature_stride) == (0.25, 50, 50, 20.0, 1)
    weights = (cfg.weight_sign, cfg.weight_waypoints, cfg.weight_bev, cfg.weight_occupancy, cfg.weight_consistency)
    assert weights == (0.2, 0.4, 0.4, 0.2, 0.05)
    assert cfg.resnet_blocks == (3, 4, 6, 3) and cfg.resnet_bottleneck  # ResNet-50


def test_lidar_points_land_in_the_documented_cell():
    """A single point lights exactly the pillar the bev_grid convention names (row = x, col = y), and, with a
    detail map, exactly the BEV-grid cell the labels name for it (dos_envs.labels.grid_index)."""
    cfg = get_config("tiny", lidar_detail_channels=4)
    pillars = ReasonNet(cfg).perception.lidar_backbone.eval()
    pillars.downsample = torch.nn.Identity()  # look at the raw pillar canvas
    pillars.detail = torch.nn.Identity()  # and at the raw 1 m canvas
    with torch.no_grad():  # every point feature becomes 1 after FC + BN + ReLU
        pillars.pointnet[0].weight.zero_()
        pillars.pointnet[1].bias.fill_(1.0)
    points = [(-19.9, -24.9), (29.9, 24.9), (0.1, 0.1), (7.6, -3.2)]
    seen, detail_seen = [], []
    for x, y in points:
        pts = torch.tensor([[[x, y, 0.5, 1.0]]])
        with torch.no_grad():
            canvas, detail = pillars(pts, torch.ones(1, 1))
        seen.append(canvas.abs().sum(1)[0].nonzero().tolist())
        detail_seen.append(detail.abs().sum(1)[0].nonzero().tolist())
    g = round(50 / cfg.pillar_size)
    # (0.1 + 20) / 1.25 = 16, (0.1 + 25) / 1.25 = 20; (7.6 + 20) / 1.25 = 22, (-3.2 + 25) / 1.25 = 17
    assert seen == [[[0, 0]], [[g - 1, g - 1]], [[16, 20]], [[22, 17]]]
    assert detail_seen == [[grid_index(np.array(p)).tolist()] for p in points]
    assert detail.shape == (1, cfg.pillar_channels, cfg.bev_h, cfg.bev_w)


def test_the_lidar_detail_map_reaches_the_bev_map_only_near_its_points():
    """The detail map's convolutions are local: one point moves the head's BEV map, for the same feature-grid
    input, only within their reach of its cell (two 3 x 3 convolutions in the backbone, one in the head)."""
    cfg = get_config("tiny", lidar_detail_channels=4)
    model = ReasonNet(cfg, stage=1).eval()
    pillars, head = model.perception.lidar_backbone, model.stage1_bev_head
    point = torch.tensor([[[7.6, -3.2, 0.5, 1.0]]])
    with torch.no_grad():
        grids = [pillars(point, torch.full((1, 1), m)) for m in (0.0, 1.0)]  # no point (masked out), the point
        coarse = torch.zeros(1, cfg.dim, cfg.grid_h, cfg.grid_w)  # the same feature-grid input for both
        maps = [head(coarse, detail) for _, detail in grids]
    changed = (maps[1] - maps[0]).abs().sum(1)[0].nonzero()
    cell = torch.as_tensor(grid_index(point[0, 0, :2].numpy()))  # (27, 21)
    assert len(changed) and (changed - cell).abs().max() <= 3


def test_the_earlier_sweep_is_pillarised_on_its_own_canvas_and_told_apart():
    """With `lidar_past_frames` a point of the earlier sweep moves the LiDAR features as a point does; the same
    point in the other sweep gives other features (its own canvas), and without the option the past is never read."""
    cfg = get_config("tiny", lidar_past_frames=5)
    pillars = ReasonNet(cfg, stage=1).eval().perception.lidar_backbone
    point, none, one = torch.tensor([[[7.6, -3.2, 0.5, 1.0]]]), torch.zeros(1, 1), torch.ones(1, 1)
    with torch.no_grad():
        empty = pillars(point, none, (point, none))[0]
        now = pillars(point, one, (point, none))[0]
        before = pillars(point, none, (point, one))[0]
    assert not torch.allclose(now, empty) and not torch.allclose(before, empty) and not torch.allclose(now, before)
    single = ReasonNet(get_config("tiny"), stage=1).eval()
    assert "lidar_past" not in single.observation_keys and "lidar_past" in ReasonNet(cfg, stage=1).observation_keys
    with torch.no_grad():
        assert single.perception.lidar_backbone(point, one)[0].shape == now.shape


def test_a_shape_the_model_does_not_expect_is_an_error_naming_key_and_shapes():
    """The dataset's speed is (B, T); the model reads (B, T, 1). Adding dims at the front would turn
    a (B, 1) clip into (1, B) outputs that broadcast against (B, 1) labels."""
    model = ReasonNet(get_config("tiny"), stage=1).eval()
    obs = synthetic_observation((3, 1), **SIZES["tiny"])
    obs["speed"] = obs["speed"][..., 0]  # (3, 1)
    with pytest.raises(ValueError, match=r"'speed' has shape \(3, 1\); the model expects \(B, T, 1\)"):
        model.forward_clip(obs)
    obs = synthetic_observation((3, 1), **SIZES["tiny"])
    obs["command"] = obs["command"][:2]
    with pytest.raises(ValueError, match=r"'command' has shape \(2, 1\) with leading dims \(3, 1\) elsewhere"):
        model.forward_clip(obs)
    with pytest.raises(ValueError, match=r"'lidar' has shape"):
        model.step({**synthetic_observation((), **SIZES["tiny"]), "lidar": torch.zeros(2, 5, 100, 4)})
