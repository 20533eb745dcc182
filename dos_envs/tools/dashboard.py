"""`dos-dashboard`: what the ego sees, what is really there and what the agent made of it, for one step.

    dos-dashboard --scenario parked_cars --case 5                 # PNG at the moment of occlusion
    dos-dashboard --scenario parked_cars --case 5 --twin          # its twin, at the same step
    dos-dashboard --scenario left_turn --case 7 --step 60 --out lt.png
    dos-dashboard --scenario red_light_runner --case 5 --video    # GIF of the episode (every 3rd step)
    dos-dashboard --agent reasonnet --scenario parked_cars --case 5 --video --steps 60:130
    dos-dashboard --agent reasonnet --scenario parked_cars --case 5 --video --pair   # case | twin, side by side

The episode is driven by `--agent` (default `visible`, which reacts only to what it sees, so the ego meets
the hazard as the scene intends). Panels: the five cameras, LiDAR from above with hidden actors marked,
the top-down view, and the ground-truth labels of that frame (BEV heat map and future occupancy); then the
agent's own panels where it has any (`Agent.dashboard_panels`: ReasonNet's predicted BEV map, waypoints,
signs, occupancy, and its memory readout's attention for the hazard's cell).
`--step auto` picks the last frame before the hazard enters the ego's path in which it is hidden.
"""
from __future__ import annotations

import sys
from dataclasses import dataclass
from pathlib import Path
from typing import NoReturn

import gymnasium as gym
import numpy as np
from PIL import Image

import dos_envs
from dos_envs.agent import Agent
from dos_envs.analysis.occlusion import hazard_in_path
from dos_envs.benchmark.agents import AgentError, resolve_agent
from dos_envs.labels import build_labels
from dos_envs.plumbing.cli import option, parse_args
from dos_envs.rollout import Step, rollout
from dos_envs.sensors import SensorSuite
from dos_envs.sensors.dashboard import dashboard_image
from dos_envs.sensors.top_down import render_top_down


@dataclass
class Args:
    scenario: str = option("parked_cars", "parked_cars, sudden_brake, left_turn, red_light_runner (or ParkedCars, dos/ParkedCars-v0)")
    case: int = option(5, "0..24")
    twin: bool = option(False, "the case's counterfactual twin (the same scene without its hazard); with --step auto, "
                        "at the step the original's hazard was last hidden")
    step: str = option("auto", 'a 10 Hz step index, or "auto" (the hazard\'s last hidden frame before it enters the path)')
    agent: str = option("visible", "the driver of the episode (a registered agent name)")
    agent_kwargs: dict = option(help="JSON object of agent constructor arguments", default_factory=dict)
    out: str = option("", "output file; '' writes dashboard_<scenario>_<case>[_twin].png (.gif with --video)")
    video: bool = option(False, "a GIF of the episode instead of one PNG")
    video_every: int = option(3, "GIF: one frame every N steps")
    steps: str = option("", "GIF: the steps A:B only (default: the whole episode)")
    pair: bool = option(False, "GIF: the case and its twin side by side, step by step (half size each)")


def record_episode(env: gym.Env, agent: Agent, case: int, twin: bool = False):
    """Drive one episode; return its scenes, visibility flags, the agent's panels at each step and the step the
    hazard entered the path (the env's ground truth at every step; the agent gets only what it declares)."""
    scenes, visible, panels, entered = [], [], [], None

    def observe(step: Step) -> None:
        nonlocal entered
        p = step.info["privileged"]
        scenes.append(p.scene)
        visible.append(p.visible)
        hazard = p.scene.actors.hazard
        focus = p.scene.to_ego_frame(p.scene.actors.position[hazard][0]) if hazard.any() else None
        panels.append(agent.dashboard_panels(focus))
        if entered is None and hazard_in_path(p):
            entered = step.index

    rollout(env, agent, case=case, twin=twin, on_step=observe)
    return scenes, visible, panels, entered


def occlusion_step(scenes, visible, entered: int | None) -> int:
    """The last step before the hazard enters the ego's path at which it is hidden from every sensor
    (else 1 s before it enters, or mid-episode when it never does)."""
    if entered is None:
        return len(scenes) // 2
    hidden = [t for t in range(entered) if not visible[t][scenes[t].actors.hazard].any()]
    return hidden[-1] if hidden else max(entered - 10, 0)


def frame_image(env: gym.Env, sensors: SensorSuite, scenes, visible, agent_panels, t: int) -> np.ndarray:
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
        **agent_panels[t],
    }
    title = f"{base.spec.id if base.spec else type(base).__name__}, t = {scene.time:.1f} s, ego {scene.ego_speed:.1f} m/s"
    return dashboard_image(obs, scene, base.roadmap, visible[t], panels, title)


def side_by_side(case: np.ndarray, twin: np.ndarray) -> Image.Image:
    """One GIF frame of a pair: the case's dashboard left, its twin's right, each at half size."""
    left, right = (Image.fromarray(a).reduce(2) for a in (case, twin))
    frame = Image.new("RGB", (left.width + right.width, max(left.height, right.height)), "white")
    frame.paste(left, (0, 0))
    frame.paste(right, (left.width, 0))
    return frame


def _step_range(text: str, length: int) -> range:
    if not text:
        return range(length)
    first, sep, last = text.partition(":")
    try:
        a, b = int(first or 0), int(last or length) if sep else None
    except ValueError:
        raise ValueError(f"--steps must be A:B (10 Hz step indices), got {text!r}") from None
    if b is None or not 0 <= a < min(b, length):
        raise ValueError(f"--steps must be A:B with 0 <= A < B and A < {length} (this episode's steps), got {text!r}")
    return range(a, min(b, length))


def fail(err: Exception) -> NoReturn:
    print(f"dos-dashboard: error: {err}", file=sys.stderr)
    raise SystemExit(2)


def main(argv: list[str] | None = None) -> None:
    args = parse_args(Args, argv, prog="dos-dashboard", description="\n\n".join(__doc__.split("\n\n")[:2]))
    try:
        args.scenario = dos_envs.scenario_name(args.scenario)
        recipe = resolve_agent(args.agent, args.agent_kwargs)
    except (ValueError, AgentError) as err:
        fail(err)
    agent = recipe.build()
    env = gym.make(dos_envs.env_id(args.scenario), config=recipe.env_config)
    scenes, visible, agent_panels, entered = record_episode(env, agent, args.case, args.twin)
    if args.twin and args.step == "auto" and not args.video:  # the twin has no hazard: find the moment in the original
        original = record_episode(env, agent, args.case)
        args.step = str(min(occlusion_step(original[0], original[1], original[3]), len(scenes) - 1))
    sensors = SensorSuite()  # the paper rig, whatever the driver needed
    suffix = "gif" if args.video else "png"
    tag = "_pair" if args.pair else "_twin" if args.twin else ""
    out = Path(args.out or f"dashboard_{args.scenario}_{args.case}{tag}.{suffix}")
    try:
        if args.pair and not args.video:
            raise ValueError("--pair makes a GIF: add --video")
        if args.pair:
            twin = record_episode(env, agent, args.case, twin=True)
            steps = _step_range(args.steps, min(len(scenes), len(twin[0])))[::args.video_every]
            frames = [side_by_side(frame_image(env, sensors, scenes, visible, agent_panels, t),
                                   frame_image(env, sensors, twin[0], twin[1], twin[2], t)) for t in steps]
        elif args.video:
            steps = _step_range(args.steps, len(scenes))[::args.video_every]
            frames = [Image.fromarray(frame_image(env, sensors, scenes, visible, agent_panels, t)) for t in steps]
        if args.video:
            frames[0].save(out, save_all=True, append_images=frames[1:], duration=100 * args.video_every, loop=0)
        else:
            t = occlusion_step(scenes, visible, entered) if args.step == "auto" else int(args.step)
            if not 0 <= t < len(scenes):
                raise ValueError(f"--step must be in 0..{len(scenes) - 1} for this episode, got {t}")
            Image.fromarray(frame_image(env, sensors, scenes, visible, agent_panels, t)).save(out)
    except ValueError as err:
        fail(err)
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
