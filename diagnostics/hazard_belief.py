"""What a ReasonNet checkpoint believes about each case's hazard, while it sees it and while it is hidden,
against the same spot in the case's twin.

    python diagnostics/hazard_belief.py --scenarios parked_cars --cases 5-24
    python diagnostics/hazard_belief.py --checkpoint runs/cpu_stage2/model.pt --scenarios parked_cars,left_turn

Drives each case three times with the checkpoint: the hazard member as it is, the hazard member with the memory
emptied before every frame, and the twin (the same scene without the hazard). At every step it reads the
model's BEV map at the hazard's true position, and in the twin at the same world point and step: the heat of
the strongest predicted object centre within `--radius` metres of it, whatever its predicted size (the model
may draw a pedestrian as a car; a van parked beside the spot is in both members and cancels in the comparison).
Per scenario it prints
- "seen" and "twin": the mean of that heat over the steps the hazard is visible inside the BEV grid, in the
  hazard member and at the same spot in the twin (perception: what the hazard adds is their difference);
- "held", "wiped" and "twin": its mean over the steps the hazard is hidden inside the grid after it was seen
  there, with the memory, with it emptied, and in the twin (what the memory keeps of the hazard: "held" above
  both "wiped" and "twin");
- "occupancy" and "twin": the predicted occupancy (any horizon) at the hazard's cell over those hidden steps;
- "recalled" and "twin": over the same steps, the memory's recalled object heat (a checkpoint with
  `memory_object_map`; "-" without) at its hottest within `--radius` of the spot; "sighting" and "twin": the
  same within `--radius` of the point the hazard was last seen at inside the grid (a pedestrian walks on while
  hidden, and the recall keeps where it was seen);
- "min speed" and "wiped": the ego's lowest speed while the hazard was hidden, with and without the memory.
The wiped drive sees the same frames as the full one until their actions differ, so "held" against "wiped" is
an inference-time intervention on the memory alone; the twin is identical to every sensor while the hazard is
hidden, so "held" against "twin" is the counterfactual the benchmark scores.
"""
from __future__ import annotations

from dataclasses import dataclass

import gymnasium as gym
import numpy as np
import torch

import dos_envs
from dos_envs.labels import inside_grid
from dos_envs.plumbing.cli import option, parse_args
from dos_envs.rollout import Step, rollout
from reasonnet_agent.agent import DEFAULT_CHECKPOINT, ReasonNetAgent
from reasonnet_agent.bev_grid import cell_centre, ego_to_cell
from reasonnet_agent.config import ReasonNetConfig
from reasonnet_agent.metrics import heat_peaks


@dataclass
class Args:
    """What a ReasonNet checkpoint believes about each hazard, seen and hidden, with and without its memory,
    against the same spot in the twin."""

    checkpoint: str = option(DEFAULT_CHECKPOINT, "the ReasonNet checkpoint")
    scenarios: str = option("parked_cars", "comma-separated scenario names, or all")
    cases: str = option("5-24", "case range a-b")
    radius: float = option(1.5, "metres from the spot within which a predicted object centre counts")

    def __post_init__(self) -> None:
        lo, _, hi = self.cases.partition("-")
        if not (lo.isdigit() and hi.isdigit() and int(lo) <= int(hi)):
            raise ValueError(f"--cases must be a range a-b, got {self.cases!r}")
        self.case_range = range(int(lo), int(hi) + 1)
        names = dos_envs.SCENARIOS if self.scenarios == "all" else self.scenarios.split(",")
        self.scenario_names = [dos_envs.scenario_name(name) for name in names]  # a bad name: ValueError naming the valid ones


@dataclass
class Reading:
    """The model's belief at one spot and step (the hazard's position, or where it is in the other member)."""

    heat: float  # the strongest predicted object centre within the radius
    occupancy: float  # the predicted occupancy at the spot's cell, any horizon
    recalled: float | None  # the memory's recalled object heat near the spot (None without memory_object_map)
    recalled_at_sighting: float | None  # the same near the point of the last sighting (None: no sighting yet)
    speed: float  # the ego's


@dataclass
class HazardStep:
    """One step of a hazard member with the hazard inside the BEV grid."""

    world: np.ndarray  # (2,) the hazard's world position
    visible: bool
    sighting: np.ndarray | None  # (2,) the world point it was last visible at inside the grid before this step (None: never)
    reading: Reading

    @property
    def held(self) -> bool:
        return not self.visible and self.sighting is not None


def spot_heat(bev: torch.Tensor, xy: np.ndarray, cfg: ReasonNetConfig, radius: float) -> float:
    """The heat of the strongest predicted object centre within `radius` of the ego-frame point `xy`;
    bev: (8, H, W) of one frame."""
    peaks = heat_peaks(bev[None, 0])[0]
    rows, cols = peaks.nonzero(as_tuple=True)
    x, y = cell_centre(rows, cols, cfg.bev_back, cfg.bev_w * cfg.bev_resolution, cfg.bev_resolution)
    x, y = x + bev[1, rows, cols], y + bev[2, rows, cols]
    heat = bev[0, rows, cols][torch.hypot(x - float(xy[0]), y - float(xy[1])) < radius]
    return float(heat.max()) if len(heat) else 0.0


def spot_cell(xy: np.ndarray, cfg: ReasonNetConfig) -> tuple[int, int]:
    row, col = ego_to_cell(torch.tensor(float(xy[0])), torch.tensor(float(xy[1])), cfg.bev_back,
                           cfg.bev_w * cfg.bev_resolution, cfg.bev_resolution)
    return int(row), int(col)


def recalled_near(recalled: torch.Tensor | None, xy: np.ndarray, cfg: ReasonNetConfig, radius: float) -> float | None:
    """The hottest pixel of the recalled object heat (1, 1, H, W) within `radius` of the ego-frame point `xy` (a
    square of it: a few pixels); None without a recalled map or outside the grid."""
    if recalled is None or not inside_grid(*xy):
        return None
    (row, col), r = spot_cell(xy, cfg), int(np.ceil(radius / cfg.bev_resolution))
    return float(recalled[0, 0, max(row - r, 0):row + r + 1, max(col - r, 0):col + r + 1].max())


def read_spot(step: Step, agent: ReasonNetAgent, world: np.ndarray, radius: float,
              sighting: np.ndarray | None = None) -> Reading | None:
    """The model's belief at the world point `world` after this step's frame (and the recall at the world point
    `sighting`), None where `world` is outside the grid."""
    p, out, cfg = step.info["privileged"], agent.outputs, agent.model.cfg
    xy = p.scene.to_ego_frame(world[None]).reshape(2)
    if not out or not inside_grid(*xy):
        return None
    row, col = spot_cell(xy, cfg)
    occupancy = float(out["occupancy"][0, :, row, col].max()) if "occupancy" in out else float("nan")
    recalled = agent.model.temporal.recalled
    at_sighting = None if sighting is None else recalled_near(recalled, p.scene.to_ego_frame(sighting[None]).reshape(2), cfg, radius)
    return Reading(spot_heat(out["bev_map"][0].float(), xy, cfg, radius), occupancy, recalled_near(recalled, xy, cfg, radius),
                   at_sighting, float(p.ego_speed))


def drive_hazard_member(env: gym.Env, agent: ReasonNetAgent, case: int, radius: float) -> dict[int, HazardStep]:
    """The hazard member's steps (by index) with the hazard ahead and inside the grid."""
    steps: dict[int, HazardStep] = {}
    sighting: np.ndarray | None = None

    def on_step(step: Step) -> bool:
        nonlocal sighting
        p = step.info["privileged"]
        hazard = np.flatnonzero(p.scene.actors.hazard)
        if len(hazard) == 0:
            return False
        world = p.scene.actors.position[hazard[0]].copy()
        if p.scene.to_ego_frame(world[None]).reshape(2)[0] < 0:  # passed: nothing ahead to believe in
            return True
        reading = read_spot(step, agent, world, radius, sighting)
        if reading is not None:
            visible = bool(p.visible[hazard[0]])
            steps[step.index] = HazardStep(world, visible, sighting, reading)
            if visible:
                sighting = world
        return False

    rollout(env, agent, case=case, on_step=on_step)
    return steps


def drive_twin(env: gym.Env, agent: ReasonNetAgent, case: int, spots: dict[int, HazardStep],
               radius: float) -> dict[int, Reading]:
    """The twin's belief at each step's spot (the hazard member's hazard position at the same step, and its last
    sighting)."""
    readings: dict[int, Reading] = {}

    def on_step(step: Step) -> bool:
        if step.index > max(spots, default=-1):
            return True
        if step.index in spots and (reading := read_spot(step, agent, spots[step.index].world, radius,
                                                         spots[step.index].sighting)) is not None:
            readings[step.index] = reading
        return False

    rollout(env, agent, case=case, twin=True, on_step=on_step)
    return readings


def mean(values: list[float]) -> str:
    return f"{np.mean(values):.2f}" if values else "-"


def main(argv: list[str] | None = None) -> None:
    args = parse_args(Args, argv, description=__doc__)
    agents = {wiped: ReasonNetAgent(args.checkpoint, wipe_memory=wiped) for wiped in (False, True)}
    print(f"checkpoint {args.checkpoint}; heat of the strongest predicted object within {args.radius} m of the spot")
    columns = ("seen", "twin", "held", "wiped", "twin", "occupancy", "twin", "recalled", "twin", "sighting", "twin",
               "min speed", "wiped")
    print(f"{'scenario':<18} {'cases':>5} " + " ".join(f"{c:>9}" for c in columns))
    for name in args.scenario_names:
        env = gym.make(dos_envs.env_id(name), config=ReasonNetAgent.env_config_for(args.checkpoint))
        rows: dict[str, list[float]] = {c: [] for c in ("seen", "seen_twin", "held", "held_wiped", "held_twin",
                                                         "occupancy", "occupancy_twin", "recalled", "recalled_twin",
                                                         "sighting", "sighting_twin", "min_speed", "min_speed_wiped")}
        for case in args.case_range:
            full = drive_hazard_member(env, agents[False], case, args.radius)
            wiped = drive_hazard_member(env, agents[True], case, args.radius)
            twin = drive_twin(env, agents[False], case, full, args.radius)
            for i, s in full.items():
                if s.visible:
                    rows["seen"].append(s.reading.heat)
                    if i in twin:
                        rows["seen_twin"].append(twin[i].heat)
                elif s.held:
                    rows["held"].append(s.reading.heat)
                    rows["occupancy"].append(s.reading.occupancy)
                    for key, value in (("recalled", s.reading.recalled), ("sighting", s.reading.recalled_at_sighting)):
                        if value is not None:
                            rows[key].append(value)
                    if i in twin:
                        rows["held_twin"].append(twin[i].heat)
                        rows["occupancy_twin"].append(twin[i].occupancy)
                        for key, value in (("recalled_twin", twin[i].recalled), ("sighting_twin", twin[i].recalled_at_sighting)):
                            if value is not None:
                                rows[key].append(value)
            rows["held_wiped"] += [s.reading.heat for s in wiped.values() if s.held]
            for key, member in (("min_speed", full), ("min_speed_wiped", wiped)):
                speeds = [s.reading.speed for s in member.values() if s.held]
                if speeds:
                    rows[key].append(min(speeds))
        print(f"{name:<18} {len(args.case_range):>5} " + " ".join(f"{mean(v):>9}" for v in rows.values()))


if __name__ == "__main__":
    main()
