"""Memory bank: FIFO eviction, long-term selection criteria, packing, bounded size; L2 readout."""

import math

import pytest
import torch

from reasonnet_agent import MemoryBank, ReasonNet, get_config, l2_readout
from reasonnet_agent.model.heads import cell_objectness, hidden_now
from reasonnet_agent.model.temporal import Placement
from reasonnet_agent.synthetic import synthetic_observation

N, CK, CV = 6, 4, 3  # cells per frame and widths of the hand-built memories


def frame(tag: float, objectness=None):
    """A memory frame whose keys/values identify it: values[..., 0] = tag, values[..., 1] = cell."""
    keys = torch.randn(1, N, CK)
    values = torch.stack([torch.full((N,), tag), torch.arange(N).float(), torch.zeros(N)], dim=-1)[None]
    return keys, values, torch.zeros(1, N) if objectness is None else objectness


def long_term_cells(bank):
    """(frame tag, cell) pairs stored in the long-term buffer of sample 0, in storage order."""
    return [tuple(v[:2].int().tolist()) for v in bank.long_values[0]]


def test_short_term_fifo_evicts_the_oldest():
    bank = MemoryBank(get_config("tiny", short_term_frames=3, long_term_frames=0))
    for tag in range(5):
        bank.write(*frame(tag))
    assert [int(e.values[0, 0, 0]) for e in bank.short] == [2, 3, 4]
    assert bank.num_frames() == 3 and bank.long_term_frames() == 0


def test_object_criterion_keeps_the_cells_where_mp_is_high():
    bank = MemoryBank(get_config("tiny", short_term_frames=1, long_term_frames=2, long_term_selection="object"))
    objectness = torch.tensor([[0.1, 0.9, 0.2, 0.0, 0.7, 0.4]])
    bank.write(*frame(0, objectness))
    assert long_term_cells(bank) == []  # still short-term
    bank.write(*frame(1))
    assert long_term_cells(bank) == [(0, 1), (0, 4)]


def test_usage_criterion_keeps_the_most_read_cells():
    bank = MemoryBank(get_config("tiny", short_term_frames=1, long_term_frames=2, long_term_selection="usage", long_term_topk=2))
    keys, values, objectness = frame(0)
    keys = torch.eye(N, CK * 2)[:, :CK][None] * 5  # distinct, well separated keys (cells 4, 5 are zero)
    bank.write(keys, values, objectness)
    for _ in range(3):  # queries sit on cells 2 and 0 -> those cells are read most
        _, usage, _ = l2_readout(keys[:, [2, 0, 2]], *bank.frames(keys[:, [2, 0, 2]]))
        bank.record_usage(usage)
    bank.write(*frame(1))
    assert sorted(long_term_cells(bank)) == [(0, 0), (0, 2)]


def test_full_strategy_is_the_union_and_random_keeps_k_cells():
    cfg = get_config("tiny", short_term_frames=1, long_term_frames=2, long_term_selection="full", long_term_topk=1)
    bank = MemoryBank(cfg)
    keys, values, _ = frame(0)
    bank.write(keys, values, torch.tensor([[0, 0, 0, 0.9, 0, 0]]))
    _, usage, _ = l2_readout(keys[:, [5]], *bank.frames(keys[:, [5]]))
    bank.record_usage(usage)
    bank.write(*frame(1))
    assert sorted(long_term_cells(bank)) == [(0, 3), (0, 5)]

    bank = MemoryBank(get_config("tiny", short_term_frames=1, long_term_frames=2, long_term_selection="random", long_term_topk=4))
    bank.write(*frame(0))
    bank.write(*frame(1))
    assert len(set(long_term_cells(bank))) == 4


def test_long_term_packs_frames_and_drops_the_oldest_frame():
    cfg = get_config("tiny", short_term_frames=0, long_term_frames=2, long_term_selection="object")
    bank = MemoryBank(cfg)
    three = torch.tensor([[0.9, 0.9, 0.9, 0.0, 0.0, 0.0]])  # 3 of 6 cells selected per frame
    for tag in range(3):
        bank.write(*frame(tag, three))
        assert bank.long_term_frames() == [1, 1, 2][tag]  # 3 cells fill half a frame; 6 one; 9 -> 2
    # 9 cells = 2 frames (6 + 3 with 3 zero slots); another 3 open no new frame.
    _, values, mask = bank.frames(torch.zeros(1, N, CK))
    assert values.shape[:3] == (1, 2, N) and mask.tolist() == [[[True] * 6, [True] * 3 + [False] * 3]]
    assert torch.all(values[0, 1, 3:] == 0)
    bank.write(*frame(3, three))
    bank.write(*frame(4, three))  # 15 cells -> 3 frames -> the oldest frame (tags 0, 1) is dropped
    assert bank.long_term_frames() == 2
    assert [tag for tag, _ in long_term_cells(bank)] == [2, 2, 2, 3, 3, 3, 4, 4, 4]


def test_memory_never_exceeds_ts_plus_tl_over_1000_frames():
    cfg = get_config("tiny", short_term_frames=3, long_term_frames=2, memory_every=1)
    bank = MemoryBank(cfg)
    g = torch.Generator().manual_seed(0)
    for _ in range(1000):
        bank.write(torch.randn(2, N, CK, generator=g), torch.randn(2, N, CV, generator=g), torch.rand(2, N, generator=g))
        assert len(bank.short) <= 3 and bank.long_term_frames() <= 2
        assert all(k.shape[0] <= 2 * N for k in bank.long_keys)
    assert bank.num_frames() == 5


@pytest.mark.parametrize("frames", [100, pytest.param(1000, marks=pytest.mark.slow)])
def test_streaming_model_memory_is_bounded(frames):
    cfg = get_config("tiny", object_threshold=0.0)  # every cell selected: the long-term buffer fills fastest
    model = ReasonNet(cfg).eval()
    obs = synthetic_observation((1,), front=32, side=32, points=256)
    model.reset()
    sizes = []
    for _ in range(frames):
        model.step(obs)
        sizes.append(model.memory.num_frames())
    assert max(sizes) == cfg.short_term_frames + cfg.long_term_frames
    model.reset()
    assert model.memory is None


@pytest.mark.parametrize("ts, tl", [(0, 0), (0, 1), (2, 0)])
def test_zero_sized_buffers_are_allowed(ts, tl):
    model = ReasonNet(get_config("tiny", short_term_frames=ts, long_term_frames=tl, object_threshold=0.0)).eval()
    model.reset()
    for _ in range(4):
        out = model.step(synthetic_observation((1,), front=32, side=32, points=256))
    assert model.memory.num_frames() == ts + tl and torch.isfinite(out["occupancy"]).all()


def test_l2_readout_is_a_per_frame_distribution_favouring_near_keys():
    keys = torch.tensor([[[[0.0, 0.0], [1.0, 0.0], [3.0, 0.0]], [[0.0, 0.0], [0.0, 0.0], [0.0, 0.0]]]])  # (1, 2, 3, 2)
    values = torch.tensor([[[[1.0], [2.0], [3.0]], [[0.0], [0.0], [0.0]]]])
    mask = torch.tensor([[[True, True, True], [False, False, False]]])
    query = torch.tensor([[[0.9, 0.0]]])
    readout, usage, all_weights = l2_readout(query, keys, values, mask)
    weights = usage[0, 0]  # one query: usage = its weights
    assert all_weights.shape == (1, 2, 1, 3) and torch.equal(all_weights[0, 0, 0], weights)
    d2 = ((keys[0, 0] - query[0, 0]) ** 2).sum(-1)
    assert torch.allclose(weights, torch.softmax(-d2 / 2**0.5, 0), atol=1e-6)  # STCN L2 similarity
    assert weights.argmax() == 1 and weights.sum().item() == pytest.approx(1.0)
    assert readout[0, 0, 0, 0].item() == pytest.approx((weights * values[0, 0, :, 0]).sum().item())
    assert readout[0, 1].abs().sum() == 0  # an empty frame reads out zeros


def test_placement_reads_what_lay_at_the_query_s_place_and_nothing_where_nothing_was_written():
    keys = torch.zeros(1, 1, 3, 2)  # one frame of three cells whose content is alike: only the place tells them apart
    values = torch.tensor([[[[1.0], [2.0], [3.0]]]])
    mask = torch.ones(1, 1, 3, dtype=torch.bool)
    written_at = torch.tensor([[[[0.0, 0.0], [5.0, 0.0], [10.0, 0.0]]]])  # (B, F, N, 2), relative to the ego now
    query = torch.zeros(1, 2, 2)
    placement = Placement(torch.tensor([[[5.5, 0.0], [60.0, 0.0]]]), written_at, sigma=2.5)
    readout, _, weights = l2_readout(query, keys, values, mask, placement)
    near, far = weights[0, 0]
    assert near.argmax() == 1 and near.sum() > 0.8  # the cell written 0.5 m away
    assert far.sum() < 1e-6 and readout[0, 0, 1].abs().item() < 1e-5  # 50 m from every cell: the zero key takes it
    plain, _, _ = l2_readout(query, keys, values, mask)
    assert torch.allclose(plain[0, 0, :, 0], torch.full((2,), 2.0))  # by content alone, both read the mean


def test_memory_cells_keep_the_world_place_they_were_written_at():
    """Written at one pose and read after the ego drove one feature cell forward, a cell is read by the query of
    the cell behind it: the same place in the world."""
    cfg = get_config("tiny", memory_alignment_sigma=1.0, short_term_frames=2, long_term_frames=0)
    temporal = ReasonNet(cfg).temporal
    cell = cfg.bev_resolution * cfg.feature_stride
    heading = 0.7
    start = torch.tensor([[100.0, -40.0, heading]])
    moved = start + torch.tensor([[cell * math.cos(heading), cell * math.sin(heading), 0.0]])
    then = start[:, None, :2] + temporal._cell_offsets(start)  # world positions, (1, N, 2)
    now = moved[:, None, :2] + temporal._cell_offsets(moved)
    w = cfg.grid_w
    # the cell in row r + 1 then lies where the cell in row r lies now
    torch.testing.assert_close(now[0, : -w], then[0, w:], atol=1e-4, rtol=0)


def test_memory_is_written_every_tau_frames():
    cfg = get_config("tiny", short_term_frames=4, long_term_frames=0, memory_every=2)
    model = ReasonNet(cfg).eval()
    model.reset()
    written = []
    for _ in range(7):
        model.step(synthetic_observation((1,), front=32, side=32, points=256))
        written.append(len(model.memory.short))
    assert written == [1, 1, 2, 2, 3, 3, 4]  # frames 0, 2, 4, 6 write; each frame reads first


def test_recalled_heat_stays_at_the_world_point_it_was_seen_at():
    """A hot pixel written at one pose is recalled, after the ego drove 3 m on and turned 0.3 rad, at the pixel that
    holds the same world point now; a frame written by an absent sample recalls nothing."""
    cfg = get_config("tiny", memory_object_map=True, short_term_frames=2, long_term_frames=0)
    temporal = ReasonNet(cfg).temporal
    bank = MemoryBank(cfg)
    n = cfg.grid_h * cfg.grid_w
    heat = torch.zeros(2, cfg.bev_h, cfg.bev_w)
    row, col = 30, 20  # a pixel ahead and to the right
    heat[:, row, col] = 1.0
    start = torch.tensor([[10.0, 5.0, 0.4]]).expand(2, -1)
    bank.write(torch.zeros(2, n, cfg.key_dim), torch.zeros(2, n, cfg.dim), torch.zeros(2, n),
               present=torch.tensor([True, False]), heat=heat, pose=start)
    point = temporal.pixel_centres[row, col]  # ego frame then
    c, s = math.cos(0.4), math.sin(0.4)
    world = start[0, :2] + torch.stack([c * point[0] - s * point[1], s * point[0] + c * point[1]])
    moved = torch.tensor([[10.0 + 3 * c, 5.0 + 3 * s, 0.7]]).expand(2, -1)
    recalled = bank.recalled_heat(moved, temporal.pixel_centres)  # (2, 1, H, W)
    c, s = math.cos(0.7), math.sin(0.7)
    d = world - moved[0, :2]
    x, y = c * d[0] + s * d[1], -s * d[0] + c * d[1]  # the world point in the ego frame now
    hottest = divmod(recalled[0, 0].argmax().item(), cfg.bev_w)
    expected = (int((x + cfg.bev_back) // cfg.bev_resolution), int((y + cfg.bev_w * cfg.bev_resolution / 2) // cfg.bev_resolution))
    assert expected != (row, col) and hottest == expected and recalled[0].max() > 0.2
    assert recalled[1].abs().sum() == 0


def test_the_recall_keeps_only_centres_of_at_least_the_floor_heat():
    """`memory_object_min_heat`: a centre below the floor (a local maximum of noise) is not kept; a halo pixel beside
    a centre never is; a floor outside [0, 1) is an error naming the field."""
    from reasonnet_agent.model.heads import centre_heat
    heat = torch.zeros(1, 9, 9)
    heat[0, 2, 2], heat[0, 2, 3] = 0.4, 0.3  # a centre and its halo
    heat[0, 6, 6] = 0.15  # a centre of noise
    assert torch.equal(centre_heat(heat).nonzero(), torch.tensor([[0, 2, 2], [0, 6, 6]]))
    assert torch.equal(centre_heat(heat, 0.3).nonzero(), torch.tensor([[0, 2, 2]]))
    with pytest.raises(ValueError, match="memory_object_min_heat"):
        get_config("tiny", memory_object_min_heat=1.0)


def test_recalled_centres_are_object_nodes_of_the_graph():
    """`memory_recall_nodes`: every feature cell holding a recalled centre reaches the graph with objectness 1 (a
    valid object node whatever M_p draws there); without it the graph gets M_p's objectness alone; the option
    without a floor on the recall is an error naming it."""
    torch.manual_seed(0)
    cfg = get_config("tiny", memory_object_map=True, memory_object_min_heat=0.05, memory_recall_nodes=True)
    model = ReasonNet(cfg).eval()
    seen = []
    forward = model.global_reasoning.forward
    model.global_reasoning.forward = lambda m_fused, objectness, recalled: seen.append(objectness) or forward(m_fused, objectness, recalled)
    model.reset()
    with torch.no_grad():
        for t in range(3):
            out = model.step(synthetic_observation((1,), front=32, side=32, points=256, seed=t))
    recalled = model.temporal.recalled
    marked = cell_objectness((recalled > 0).float(), cfg.feature_stride).bool()  # (1, h*w)
    assert 0 < int(marked.sum()) < marked.numel()
    assert torch.all(seen[-1][marked] == 1.0)
    own = cell_objectness(out["bev_map"], cfg.feature_stride)  # M_p's
    assert torch.allclose(seen[-1][~marked], own[~marked])
    with pytest.raises(ValueError, match="memory_recall_nodes"):
        get_config("tiny", memory_object_map=True, memory_recall_nodes=True)


def test_the_recall_enters_the_occupancy_within_6_m_of_its_centres():
    """`memory_recall_occupancy`: the recall changes the occupancy of every horizon near a recalled centre (its
    convolutions on the 1 m grid reach 6 pixels) and nowhere else; the option without the recall is an error naming it."""
    torch.manual_seed(0)
    cfg = get_config("tiny", memory_object_map=True, memory_object_min_heat=0.05, memory_recall_occupancy=True)
    model = ReasonNet(cfg).eval()
    torch.nn.init.normal_(model.global_reasoning.recall_occupancy.net[-1].weight, std=0.5)  # as after training

    def occupancy() -> torch.Tensor:
        model.reset()
        with torch.no_grad():
            for t in range(3):
                out = model.step(synthetic_observation((1,), front=32, side=32, points=256, seed=t))
        return out["occupancy"]

    with_recall = occupancy()
    near = torch.nn.functional.max_pool2d((model.temporal.recalled > 0).float(), 13, 1, 6).bool()  # (1, 1, H, W)
    torch.nn.init.zeros_(model.global_reasoning.recall_occupancy.net[-1].weight)
    change = (with_recall - occupancy()).abs()  # (1, T_f, H, W)
    assert 0 < int(near.sum()) < near.numel()
    assert torch.all(change.amax(dim=(0, 2, 3)) > 1e-3)
    assert float(change.masked_select(~near.expand_as(change)).max()) == 0.0
    with pytest.raises(ValueError, match="memory_recall_occupancy"):
        get_config("tiny", memory_recall_occupancy=True)


def test_the_hidden_recall_is_the_recall_where_no_centre_is_seen_now():
    """`hidden_now`: a recalled centre with a centre of this frame's heat (of at least the floor) within 2 pixels is
    seen, one without is hidden, and a centre below the floor or a halo pixel does not count as seen; with
    `memory_recall_hidden` the occupancy term reads both maps, and the option without the term is an error naming it."""
    recalled = torch.zeros(1, 1, 12, 12)
    recalled[0, 0, 2, 2] = recalled[0, 0, 8, 8] = recalled[0, 0, 2, 7] = 0.4  # (2, 7): 2 from the halo, 3 from the centre
    heat = torch.zeros(1, 12, 12)
    heat[0, 3, 4], heat[0, 3, 5] = 0.6, 0.5  # a van's centre 2 pixels from (2, 2), and its halo
    heat[0, 8, 9] = 0.2  # a centre below the floor beside (8, 8)
    hidden = hidden_now(recalled, heat, 0.3)
    assert hidden[0, 0, 2, 2] == 0 and hidden[0, 0, 8, 8] == 0.4 and hidden[0, 0, 2, 7] == 0.4
    cfg = get_config("tiny", memory_object_map=True, memory_object_min_heat=0.05, memory_recall_occupancy=True,
                     memory_recall_hidden=True)
    assert ReasonNet(cfg).global_reasoning.recall_occupancy.net[0].in_channels == 6
    with pytest.raises(ValueError, match="memory_recall_hidden"):
        get_config("tiny", memory_object_map=True, memory_object_min_heat=0.05, memory_recall_hidden=True)
