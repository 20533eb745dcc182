"""The batched clip forward used in training equals stepping the same frames one by one."""

import pytest
import torch

from reasonnet_agent import ReasonNet, get_config
from reasonnet_agent.synthetic import synthetic_observation


@pytest.mark.parametrize("overrides", [{}, {"long_term_selection": "usage", "memory_every": 2}, {"use_global_reasoning": False},
                                       {"plan_reads_reasoning": True}, {"motion_lag": 3, "plan_reads_reasoning": True},
                                       {"lidar_past_frames": 2}, {"memory_alignment_sigma": 2.5},
                                       {"memory_object_map": True, "memory_alignment_sigma": 2.5},
                                       {"memory_object_map": True, "memory_object_min_heat": 0.05, "memory_recall_nodes": True},
                                       {"memory_object_map": True, "memory_object_min_heat": 0.05, "memory_recall_occupancy": True},
                                       {"memory_object_map": True, "memory_object_min_heat": 0.05, "memory_recall_occupancy": True,
                                        "memory_recall_hidden": True}])
def test_clip_forward_equals_streaming(overrides):
    torch.manual_seed(0)
    # object_threshold 0.3 keeps some (not all) cells as objects, so selection and object nodes matter.
    cfg = get_config("tiny", object_threshold=0.3, **overrides)
    model = ReasonNet(cfg).eval()
    if model.plan_readout is not None:  # as after training: its zero-initialised output would hide the readout
        torch.nn.init.normal_(model.plan_readout.out.weight, std=0.5)
    recall_occupancy = model.global_reasoning and model.global_reasoning.recall_occupancy
    for cue in (model.temporal.motion and model.temporal.motion.net, model.temporal.recall,
                recall_occupancy and recall_occupancy.net):  # likewise the cues'
        if cue is not None:
            torch.nn.init.normal_(cue[-1].weight, std=0.5)
    clip_len = 7  # long enough to fill the short-term buffer and move frames to the long-term one
    obs = synthetic_observation((2, clip_len), front=64, side=32, points=2048, seed=3)
    # a drive: 1 m a frame, turning 0.1 rad a frame, so that placed readouts find earlier cells near and far
    t = torch.arange(clip_len, dtype=torch.float32)
    obs["ego_pose"] = torch.stack([t * torch.cos(0.1 * t), t * torch.sin(0.1 * t), 0.1 * t], dim=-1).expand(2, -1, -1)
    if cfg.lidar_past_frames:  # a clip's earlier sweeps as a dataset gives them: frame t - k's, none before frame k
        k = cfg.lidar_past_frames
        for key in ("lidar", "lidar_mask"):
            past = torch.zeros_like(obs[key])
            past[:, k:] = obs[key][:, :-k]
            obs[f"{key}_past"] = past
    with torch.no_grad():
        clip = model.forward_clip(obs)
    model.reset()
    sensed = {k: v for k, v in obs.items() if not k.endswith("_past")}  # streaming keeps its own earlier sweeps
    steps = [model.step({k: v[:, t] for k, v in sensed.items()}) for t in range(clip_len)]
    assert model.memory.long_term_frames() > 0
    for key, value in clip.items():
        streamed = torch.stack([s[key] for s in steps], dim=1)
        torch.testing.assert_close(value, streamed, rtol=1e-4, atol=1e-5, msg=key)
    # the memory changes the outputs: frame 0 and a later identical frame differ
    model.reset()
    first = model.step({k: v[:, 0] for k, v in sensed.items()})
    again = model.step({k: v[:, 0] for k, v in sensed.items()})
    assert not torch.allclose(first["bev_map"], again["bev_map"])
    if cfg.plan_reads_reasoning:  # and then the plan too
        assert not torch.allclose(first["waypoints"], again["waypoints"])


def test_a_clip_padded_before_its_episode_equals_streaming_from_the_episode_start():
    """Stage 2's clips start up to a burn-in before their episode (`present` False there), so that the first
    seconds of an episode are supervised too: the supervised frames read the memory streaming reads then."""
    torch.manual_seed(0)
    cfg = get_config("tiny", object_threshold=0.3, plan_reads_reasoning=True, memory_every=2)
    model = ReasonNet(cfg).eval()
    torch.nn.init.normal_(model.plan_readout.out.weight, std=0.5)
    tau, burn_in, supervised = cfg.memory_every, cfg.burn_in, 3
    clip_len = burn_in + supervised
    obs = synthetic_observation((2, clip_len), front=64, side=32, points=2048, seed=4)
    absent = [tau, 0]  # sample 0's episode starts at clip frame tau (a multiple of tau, as the dataset's clips)
    present = torch.ones(2, clip_len, dtype=torch.bool)
    present[0, : absent[0]] = False
    with torch.no_grad():
        clip = model.forward_clip(obs, burn_in=burn_in, present=present)
    for sample, first in enumerate(absent):
        model.reset()
        steps = [model.step({k: v[sample : sample + 1, t] for k, v in obs.items()}) for t in range(first, clip_len)]
        for key, value in clip.items():
            streamed = torch.cat([s[key] for s in steps[burn_in - first :]], dim=0)
            torch.testing.assert_close(value[sample], streamed, rtol=1e-4, atol=1e-5, msg=f"{key}, sample {sample}")


def test_burn_in_grad_reaches_the_writes_before_the_supervised_frames_and_changes_no_output():
    """With `burn_in_grad`, the loss of a clip's supervised frames trains the value encoder through what the
    burn-in wrote; without, only through the supervised frames' own writes (none here: one supervised frame,
    whose write comes after its outputs). The outputs are the same either way."""
    torch.manual_seed(0)
    cfg = get_config("tiny", memory_every=2)
    model = ReasonNet(cfg).train()
    obs = synthetic_observation((2, cfg.burn_in + 1), front=64, side=32, points=1024, seed=5)
    grads, outputs = [], []
    for burn_in_grad in (0, 4):
        model.zero_grad()
        out = model.forward_clip(obs, burn_in=cfg.burn_in, burn_in_grad=burn_in_grad)
        out["bev_map"].sum().backward()
        grads.append(sum(float(p.grad.abs().sum()) for p in model.temporal.value_encoder.parameters() if p.grad is not None))
        outputs.append(out["bev_map"].detach())
    assert grads[0] == 0 and grads[1] > 0
    torch.testing.assert_close(outputs[0], outputs[1])
