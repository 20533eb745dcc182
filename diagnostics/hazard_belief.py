"""What a ReasonNet checkpoint believes about each case's hazard, while it sees it and while it is hidden.

    python diagnostics/hazard_belief.py --scenarios parked_cars --cases 5-24
    python diagnostics/hazard_belief.py --checkpoint runs/cpu_stage2/model.pt --scenarios parked_cars,left_turn

Drives each hazard member with the checkpoint, once as it is and once with its memory emptied before every
frame, and reads at every step the model's BEV map at the hazard's true position: the heat of the strongest
predicted object centre within `--radius` metres of it whose predicted box is the hazard's size within a factor
of 2 (so that a parked van beside a pedestrian does not count as the pedestrian). Per scenario it prints
- "seen": the mean of that heat over the steps the hazard is visible inside the BEV grid (perception);
- "held" and "held, wiped": its mean over the steps it is hidden inside the grid after it was seen there, with
  and without the memory (what the memory keeps of it: the two differ only through the memory);
- "occupancy": the mean of the predicted occupancy (any horizon) at the hazard's cell over those hidden steps;
- "min speed": the ego's lowest speed while the hazard was hidden, with and without the memory.
Both drives see the same frames until their actions differ, so "held" against "held, wiped" is an
inference-time intervention on the memory alone.
"""
from __future__ import annotations

from dataclasses import dataclass

import gymnasium as gym
import numpy as np
import torch

import dos_envs
from dos_envs.labels import X_RANGE, Y_RANGE
from dos_envs.plumbing.cli import option, parse_args
from dos_envs.rollout import Step, rollout
from reasonnet_agent.agent import DEFAULT_CHECKPOINT, ReasonNetAgent
from reasonnet_agent.bev_grid import cell_centre, ego_to_cell
from reasonnet_agent.config import ReasonNetConfig
from reasonnet_agent.metrics import heat_peaks


@dataclass
class Args:
    """What a ReasonNet checkpoint believes about each hazard, seen and hidden, with and without its memory."""

    checkpoint: str = option(DEFAULT_CHECKPOINT, "the ReasonNet checkpoint")
    scenarios: str = option("parked_cars", "comma-separated scenario names, or all")
    cases: str = option("5-24", "case range a-b")
    radius: float = option(2.0, "metres from the hazard's true centre within which a predicted object counts")


@dataclass
class Belief:
    seen: list[float]  # heat at the hazard while it is visible inside the grid
    held: list[float]  # heat at the hazard while hidden inside the grid, after it was seen there
    occupancy: list[float]  # predicted occupancy at the hazard's cell over those hidden steps
    min_speed: float  # the ego's lowest speed while the hazard was hidden inside the grid


def hazard_heat(bev: torch.Tensor, xy: np.ndarray, size: np.ndarray, cfg: ReasonNetConfig, radius: float) -> float:
    """The heat of the strongest predicted object centre within `radius` of the ego-frame point `xy` whose
    predicted (length, width) is `size` within a factor of 2; bev: (8, H, W) of one frame."""
    peaks = heat_peaks(bev[None, 0])[0]
    rows, cols = peaks.nonzero(as_tuple=True)
    if len(rows) == 0:
        return 0.0
    x, y = cell_centre(rows, cols, cfg.bev_back, cfg.bev_w * cfg.bev_resolution, cfg.bev_resolution)
    x, y = x + bev[1, rows, cols], y + bev[2, rows, cols]
    near = torch.hypot(x - float(xy[0]), y - float(xy[1])) < radius
    ratio = bev[3:5, rows, cols].clamp(min=1e-3) / torch.as_tensor(size, dtype=bev.dtype)[:, None]
    fits = ((ratio > 0.5) & (ratio < 2.0)).all(dim=0)
    heat = bev[0, rows, cols][near & fits]
    return float(heat.max()) if len(heat) else 0.0


def believe(env: gym.Env, agent: ReasonNetAgent, case: int, radius: float) -> Belief:
    belief = Belief([], [], [], float("inf"))
    cfg = agent.model.cfg
    seen_in_grid = False

    def on_step(step: Step) -> bool:
        nonlocal seen_in_grid
        p, out = step.info["privileged"], agent.outputs
        hazard = np.flatnonzero(p.scene.actors.hazard)
        if not out or len(hazard) == 0:
            return False
        k = hazard[0]
        xy = p.scene.to_ego_frame(p.scene.actors.position[k][None]).reshape(2)
        if xy[0] < 0:  # passed: nothing ahead to believe in
            return True
        inside = X_RANGE[0] <= xy[0] < X_RANGE[1] and Y_RANGE[0] <= xy[1] < Y_RANGE[1]
        if not inside:
            return False
        size = np.array([p.scene.actors.length[k], p.scene.actors.width[k]])
        heat = hazard_heat(out["bev_map"][0].float(), xy, size, cfg, radius)
        if p.visible[k]:
            seen_in_grid = True
            belief.seen.append(heat)
        elif seen_in_grid:
            belief.held.append(heat)
            row, col = ego_to_cell(torch.tensor(float(xy[0])), torch.tensor(float(xy[1])), cfg.bev_back,
                                   cfg.bev_w * cfg.bev_resolution, cfg.bev_resolution)
            if "occupancy" in out:
                belief.occupancy.append(float(out["occupancy"][0, :, int(row), int(col)].max()))
            belief.min_speed = min(belief.min_speed, float(p.ego_speed))
        return False

    rollout(env, agent, case=case, on_step=on_step)
    return belief


def mean(values: list[float]) -> str:
    return f"{np.mean(values):.2f}" if values else "  - "


def main(argv: list[str] | None = None) -> None:
    args = parse_args(Args, argv, description=__doc__)
    lo, hi = (int(x) for x in args.cases.split("-"))
    names = list(dos_envs.SCENARIOS) if args.scenarios == "all" else args.scenarios.split(",")
    agents = {wiped: ReasonNetAgent(args.checkpoint, wipe_memory=wiped) for wiped in (False, True)}
    print(f"checkpoint {args.checkpoint}; heat of a predicted object of the hazard's size within {args.radius} m")
    print(f"{'scenario':<18} {'cases':>5} {'seen':>6} {'held':>6} {'held, wiped':>12} {'occupancy':>10} {'min speed':>10} {'wiped':>6}")
    for name in names:
        env = gym.make(dos_envs.env_id(dos_envs.scenario_name(name)), config=ReasonNetAgent.env_config_for(args.checkpoint))
        runs = {wiped: [believe(env, agent, k, args.radius) for k in range(lo, hi + 1)] for wiped, agent in agents.items()}
        full, wiped = runs[False], runs[True]
        held = [b for b in full if b.held]
        print(f"{name:<18} {len(full):>5} {mean(sum((b.seen for b in full), [])):>6} "
              f"{mean(sum((b.held for b in full), [])):>6} {mean(sum((b.held for b in wiped), [])):>12} "
              f"{mean(sum((b.occupancy for b in full), [])):>10} "
              f"{np.mean([b.min_speed for b in held]) if held else float('nan'):>10.1f} "
              f"{np.mean([b.min_speed for b in wiped if b.held]) if held else float('nan'):>6.1f}")


if __name__ == "__main__":
    main()
