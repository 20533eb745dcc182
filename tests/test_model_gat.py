"""A GAT layer on a 3-node graph equals a hand computation of Velickovic et al.'s equations."""

import math

import torch

from reasonnet_agent import GATLayer


def test_gat_layer_matches_hand_computation():
    layer = GATLayer(in_dim=2, out_dim=2, heads=1, negative_slope=0.2)
    with torch.no_grad():
        layer.proj.weight.copy_(torch.tensor([[1.0, 0.0], [0.0, 2.0]]))  # W
        layer.att_dst.copy_(torch.tensor([[1.0, 0.0]]))  # a = [a_dst || a_src] = [1, 0, 0, 1]
        layer.att_src.copy_(torch.tensor([[0.0, 1.0]]))
    x = torch.tensor([[[1.0, 0.0], [0.0, 1.0], [1.0, 1.0]]])  # W h = (1, 0), (0, 2), (1, 2)
    # Edges: node 0 - node 1 and node 1 - node 2, plus self-loops; 0 and 2 are not neighbours.
    adjacency = torch.tensor([[[1, 1, 0], [1, 1, 1], [0, 1, 1]]], dtype=torch.bool)
    out = layer(x, adjacency)[0]

    wh = [(1.0, 0.0), (0.0, 2.0), (1.0, 2.0)]
    lrelu = lambda v: v if v > 0 else 0.2 * v  # noqa: E731
    expected = []
    for i, neighbours in enumerate([[0, 1], [0, 1, 2], [1, 2]]):
        e = [lrelu(wh[i][0] + wh[j][1]) for j in neighbours]  # a^T [W h_i || W h_j]
        z = sum(math.exp(v) for v in e)
        alpha = [math.exp(v) / z for v in e]
        expected.append([sum(a * wh[j][d] for a, j in zip(alpha, neighbours)) for d in range(2)])
    torch.testing.assert_close(out, torch.tensor(expected))
    # node 0: e = [1 + 0, 1 + 2] = [1, 3] -> weights sigmoid(-2), sigmoid(2)
    assert abs(out[0, 1].item() - 2 / (1 + math.exp(-2))) < 1e-6


def test_gat_heads_are_concatenated_and_negative_scores_leak():
    layer = GATLayer(in_dim=2, out_dim=4, heads=2, negative_slope=0.5)
    x = torch.randn(1, 3, 2)
    full = torch.ones(1, 3, 3, dtype=torch.bool)
    out = layer(x, full)
    assert out.shape == (1, 3, 4)
    # head k uses its own slice of W and its own attention vector
    h = layer.proj(x).view(1, 3, 2, 2)
    for k in range(2):
        s = h[0, :, k] @ layer.att_dst[k]
        t = h[0, :, k] @ layer.att_src[k]
        e = s[:, None] + t[None, :]
        alpha = torch.softmax(torch.where(e > 0, e, 0.5 * e), dim=1)
        torch.testing.assert_close(out[0, :, 2 * k : 2 * k + 2], alpha @ h[0, :, k])
