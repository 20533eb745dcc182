"""How occluded is each case's hazard? Measured from the sensors' own visibility flags.

For one episode driven by some agent, the hazard "enters the ego's path" at the first step where a hazard
actor's box reaches the ego's route corridor ahead of the ego. We report how long the hazard was hidden
from every sensor in the `window` seconds before that, and whether it was seen before the window
(intermittent occlusion, #1 and #3) or never (constant occlusion, #2 and #4). For a model whose memory is an
ego-centred grid (the labels' BEV grid, `dos_envs.labels`), what counts is where it was seen: we also count
the steps it was seen inside that grid before its last occlusion (the hidden stretch that ends nearest the
entry), the sightings such a memory can hold.
"""
from __future__ import annotations

from dataclasses import dataclass

import gymnasium as gym
import numpy as np

from dos_envs.agent import Agent
from dos_envs.labels import inside_grid
from dos_envs.rollout import Step, rollout
from dos_envs.views import PrivilegedView

CORRIDOR_MARGIN = 0.3  # [m] beyond the ego's and the hazard's half widths


@dataclass
class HazardOcclusion:
    scenario: str
    case: int | None
    enter_time: float | None  # when the hazard entered the ego's path (None: it never did)
    hidden_in_window: float  # [s] hidden from every sensor during the window before enter_time
    seen_before_window: bool  # visible at some step before the window
    seen_in_window: bool  # visible at some step of the window
    seen_in_grid: int = 0  # steps visible inside the labels' BEV grid before the last hidden stretch before entry

    @property
    def occluded(self) -> bool:
        return self.enter_time is not None and self.hidden_in_window >= 1.0 - 1e-6


def hazard_in_path(privileged: PrivilegedView) -> bool:
    """Whether a hazard actor's box reaches the ego's route corridor from the ego's rear onwards (the hazard
    "enters the ego's path"; the ego's own footprint is part of it, so a car that meets the ego's side enters
    it as much as one that crosses ahead)."""
    scene = privileged.scene
    hazard = scene.actors.hazard
    if not hazard.any():
        return False
    s, lat = privileged.route.project(scene.actors.position[hazard])
    half = np.maximum(scene.actors.length[hazard], scene.actors.width[hazard]) / 2
    return bool(((np.abs(lat) < scene.ego_extent[1] / 2 + half + CORRIDOR_MARGIN) & (s > privileged.route_s - scene.ego_extent[0] / 2)).any())


def measure(env: gym.Env, agent: Agent, case: int | None = None, seed: int | None = None,
            window: float = 3.0) -> HazardOcclusion:
    """Drive one episode with `agent`, recording the hazard's visibility at every 10 Hz step (from the env's
    ground truth; the agent gets only what it declares) until 1 s after the hazard entered the path."""
    base = env.unwrapped
    times, visible, in_grid = [], [], []
    entered: float | None = None

    def observe(step: Step) -> bool:
        nonlocal entered
        p, now = step.info["privileged"], step.info["time"]
        if entered is not None and now > entered + 1.0:
            return True
        times.append(now)
        hazard = p.scene.actors.hazard
        visible.append(bool(np.any(p.visible[hazard])))
        x, y = p.scene.to_ego_frame(p.scene.actors.position[hazard]).reshape(-1, 2).T
        in_grid.append(bool(np.any(p.visible[hazard] & inside_grid(x, y))))
        if entered is None and hazard_in_path(p):
            entered = now
        return False

    rollout(env, agent, case=case, seed=seed, on_step=observe)
    dt = 1.0 / base.config["policy_frequency"]
    t, v = np.array(times), np.array(visible)
    if entered is None:
        return HazardOcclusion(base.scenario, case, None, 0.0, bool(v.any()), False)
    in_window = (t >= entered - window) & (t < entered)
    before = np.flatnonzero(t < entered)
    hidden = before[~v[before]]
    last_hidden_start = 0
    if len(hidden):  # the start of the hidden run that ends at the last hidden step before entry
        run = hidden[np.flatnonzero(np.diff(np.concatenate([[-2], hidden])) > 1)]
        last_hidden_start = int(run[-1])
    return HazardOcclusion(base.scenario, case, entered, float(np.sum(~v[in_window]) * dt),
                           bool(v[t < entered - window].any()), bool(v[in_window].any()),
                           int(np.sum(np.array(in_grid)[:last_hidden_start])))
