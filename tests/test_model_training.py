"""Overfitting a tiny batch lowers the total loss at least 10x, in both training stages (~25 s)."""

import torch

from reasonnet_agent import ReasonNet, get_config, reasonnet_loss
from reasonnet_agent.synthetic import synthetic_labels, synthetic_observation


def overfit(stage: int, steps: int, lr: float, **overrides) -> tuple[float, float]:
    torch.manual_seed(0)
    cfg = get_config("tiny", **overrides)
    model = ReasonNet(cfg, stage=stage).train()
    lead = (2, 2)
    obs = synthetic_observation(lead, front=64, side=32, points=1024, seed=1)
    labels = synthetic_labels(cfg, lead, seed=1)
    opt = torch.optim.AdamW(model.param_groups(lr, lr, weight_decay=0.0))
    losses = []
    for _ in range(steps):
        loss, _ = reasonnet_loss(model.forward_clip(obs), labels, cfg)
        opt.zero_grad()
        loss.backward()
        torch.nn.utils.clip_grad_norm_(model.parameters(), 10.0)
        opt.step()
        losses.append(loss.item())
    return losses[0], min(losses[-5:])


def test_stage1_overfits_a_tiny_batch():
    first, last = overfit(stage=1, steps=150, lr=3e-3)
    assert last * 10 <= first, (first, last)


def test_stage2_overfits_a_tiny_batch():
    # lambda = 0 keeps the consistency term >= 0, so "10x lower" is well defined.
    first, last = overfit(stage=2, steps=120, lr=3e-3, consistency_lambda=0.0)
    assert last * 10 <= first, (first, last)
