"""`dos-dashboard`: what the ego sees and what is really there, for one scenario/case/step.

    dos-dashboard --scenario parked_cars --case 5                 # PNG at the moment of occlusion
    dos-dashboard --scenario left_turn --case 7 --step 60 --out lt.png
    dos-dashboard --scenario red_light_runner --case 5 --video    # GIF of the episode (every 3rd step)

The episode is driven by `--agent` (default `visible`, which reacts only to what it sees, so the ego meets
the hazard as the scene intends). Panels: the five cameras, LiDAR from above with hidden actors marked,
the top-down view, and the ground-truth labels of that frame (BEV heat map and future occupancy).
`--step auto` picks the last frame before the hazard enters the ego's path in which it is hidden.
"""
from __future__ import annotations

import argparse
from dataclasses import dataclass, fields
from pathlib import Path

import gymnasium as gym
import numpy as np
from PIL import Image

import dos_envs
from dos_envs.agent import Agent
from dos_envs.analysis.occlusion import hazard_in_path
from dos_envs.benchmark.agents import resolve_agent
from dos_envs.common.render import render_top_down
from dos_envs.labels import build_labels
from dos_envs.rollout import Step, rollout
from dos_envs.sensors import SensorSuite
from dos_envs.sensors.dashboard import dashboard_image


@dataclass
class Args:
    scenario: str = "parked_cars"  # parked_cars, sudden_brake, left_turn, red_light_runner (or ParkedCars, dos/ParkedCars-v0)
    case: int = 5  # 0..24
    step: str = "auto"  # a 10 Hz step index, or "auto" (the hazard's last hidden frame before it enters the path)
    agent: str = "visible"  # the driver of the episode (a registered agent name)
    out: str = ""  # output file (default: dashboard_<scenario>_<case>.png / .gif)
    video: bool = False  # a GIF of the whole episode instead of one PNG
    video_every: int = 3  # GIF: one frame every N steps


def record_episode(env: gym.Env, agent: Agent, case: int):
    """Drive one episode; return its scenes, visibility flags and the step the hazard entered the path (the
    env's ground truth at every step; the agent gets only what it declares)."""
    scenes, visible, entered = [], [], None

    def observe(step: Step) -> None:
        nonlocal entered
        p = step.info["privileged"]
        scenes.append(p.scene)
        visible.append(p.visible)
        if entered is None and hazard_in_path(p):
            entered = step.index

    rollout(env, agent, case=case, on_step=observe)
    return scenes, visible, entered


def occlusion_step(scenes, visible, entered: int | None) -> int:
    """The last step before the hazard enters the ego's path at which it is hidden from every sensor
    (else 1 s before it enters, or mid-episode when it never does)."""
    if entered is None:
        return len(scenes) // 2
    hidden = [t for t in range(entered) if not visible[t][scenes[t].actors.hazard].any()]
    return hidden[-1] if hidden else max(entered - 10, 0)


def frame_image(env: gym.Env, sensors: SensorSuite, scenes, visible, t: int) -> np.ndarray:
    base = env.unwrapped
    scene = scenes[t]
    obs, _ = sensors.observe_with_visibility(scene, base.roadmap)
    labels = build_labels(scenes, t)
    # label grids are [x cell, y cell]; flipping both axes shows forward up and left on the left
    occupancy = np.concatenate([o[::-1, ::-1] for o in labels["occupancy"]], axis=1)  # 4 future steps
    panels = {
        "top-down, north up (white outline: hidden)": render_top_down(scene, base.roadmap, base.route, visible[t],
                                                                      size=320),
        "label: BEV object heat": labels["bev_map"][0][::-1, ::-1],
        "label: occupancy +0.5..+2 s": occupancy,
    }
    return dashboard_image(obs, scene, base.roadmap, visible[t], panels)


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    for f in fields(Args):
        if f.type == "bool" or isinstance(f.default, bool):
            parser.add_argument(f"--{f.name.replace('_', '-')}", action="store_true")
        else:
            parser.add_argument(f"--{f.name.replace('_', '-')}", type=type(f.default), default=f.default)
    args = Args(**vars(parser.parse_args(argv)))
    try:
        args.scenario = dos_envs.scenario_name(args.scenario)
    except ValueError as err:
        parser.error(str(err))
    env_id = dos_envs.env_id(args.scenario)
    agent = resolve_agent(args.agent).build()
    env = gym.make(env_id, config=agent.env_config)
    scenes, visible, entered = record_episode(env, agent, args.case)
    sensors = SensorSuite()  # the paper rig, whatever the driver needed
    suffix = "gif" if args.video else "png"
    out = Path(args.out or f"dashboard_{args.scenario}_{args.case}.{suffix}")
    if args.video:
        frames = [Image.fromarray(frame_image(env, sensors, scenes, visible, t))
                  for t in range(0, len(scenes), args.video_every)]
        frames[0].save(out, save_all=True, append_images=frames[1:], duration=100 * args.video_every, loop=0)
    else:
        if args.step == "auto":
            t = occlusion_step(scenes, visible, entered)
        else:
            t = int(args.step)
            if not 0 <= t < len(scenes):
                parser.error(f"--step must be in 0..{len(scenes) - 1} for this episode, got {t}")
        Image.fromarray(frame_image(env, sensors, scenes, visible, t)).save(out)
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
