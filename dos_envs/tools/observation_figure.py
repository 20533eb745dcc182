"""The README's picture of the observation types: one moment of one case seen three ways.

    python -m dos_envs.tools.observation_figure [--env dos/ParkedCars-v0 --case 5 --time 6.0 --out docs/img/observation_types.png]

Left: the ground truth (top-down, hidden actors outlined in white); then the front camera of the `sensors`
type, the `kinematics` rows drawn as boxes in the ego frame, and the six `bev` channels. The expert drives up
to `--time` seconds, or by default to the first moment the scenario's hazard is hidden within 30 m ahead of
the ego: it is in the ground truth and nowhere else.
"""
from __future__ import annotations

from dataclasses import dataclass

import gymnasium as gym
import numpy as np

from dos_envs.observations import BEV_CHANNEL_NAMES, OBSERVATION_SCHEMA, SCALES, BEVObservation, KinematicsObservation
from dos_envs.plumbing.cli import parse_args


@dataclass
class Args:
    """Draw one moment of a DOS case under every observation type."""

    env: str = "dos/ParkedCars-v0"
    case: int = 5
    time: float | None = None
    out: str = "docs/img/observation_types.png"


def main(argv=None) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.patches import Rectangle

    from experts.expert import PrivilegedExpert

    args = parse_args(Args, argv)
    env = gym.make(args.env, config={}, render_mode="rgb_array").unwrapped  # the paper rig renders the camera
    expert = PrivilegedExpert()
    expert.reset()
    obs, info = env.reset(options={"case": args.case})
    while not _moment(info["privileged"], args.time):
        obs, _, terminated, truncated, info = env.step(expert.act(obs, info))
        if terminated or truncated:
            break
    truth = info["privileged"]
    defaults = OBSERVATION_SCHEMA.defaults()
    kinematics = KinematicsObservation(defaults, env.sensors.observation_space)
    bev = BEVObservation(defaults, env.sensors.observation_space).observe(truth, env.roadmap, {})["bev"]
    rows = kinematics.observe(truth, env.roadmap, {})["actors"]
    camera = obs["front"]

    fig = plt.figure(figsize=(15, 5.2))
    grid = fig.add_gridspec(2, 6, width_ratios=[1.3, 1.3, 1.1, 0.55, 0.55, 0.55])
    panels = [(fig.add_subplot(grid[:, 0]), env.render(), ""),
              (fig.add_subplot(grid[:, 1]), camera, '"sensors": front camera (one of 6)')]
    for ax, image, title in panels:
        ax.imshow(image)
        ax.set_title(title, fontsize=9)
        ax.axis("off")
    panels[0][0].set_title("ground truth (hidden actors outlined)", fontsize=9)
    ax = fig.add_subplot(grid[:, 2])
    for row in rows[rows[:, 0] > 0]:  # x forward (up), y left (left): drawn as seen from above
        x, y = row[4:6] * SCALES["position"]
        length, width = row[10:12] * SCALES["size"]
        angle = np.degrees(np.arctan2(row[9], row[8]))
        colour = "tab:green" if row[3] else ("tab:purple" if row[2] else "tab:blue")
        box = Rectangle((-y - width / 2, x - length / 2), width, length, angle=-angle, rotation_point="center",
                        color=colour, alpha=0.7)
        ax.add_patch(box)
    ax.add_patch(Rectangle((-0.95, -2.3), 1.9, 4.6, color="black"))
    ax.set_xlim(-25, 25)
    ax.set_ylim(-20, 50)
    ax.set_aspect("equal")
    ax.set_title('"kinematics": the seen actors\n(car blue, truck purple, pedestrian green)', fontsize=9)
    ax.tick_params(labelsize=7)
    for k, name in enumerate(BEV_CHANNEL_NAMES):
        ax = fig.add_subplot(grid[k // 3, 3 + k % 3])
        ax.imshow(bev[k][:, ::-1], origin="lower", cmap="magma", vmin=0, vmax=255)  # forward up, left left
        ax.set_title(f'"bev": {name}', fontsize=8)
        ax.axis("off")
    fig.tight_layout()
    fig.savefig(args.out, dpi=80)
    print(f"wrote {args.out} ({args.env} case {args.case} at {env.episode.world.time:.1f} s)")


def _moment(truth, time: float | None) -> bool:
    """`time` reached, or (no time given) the hazard hidden within 30 m ahead."""
    if time is not None:
        return truth.scene.time >= time - 1e-9
    actors = truth.scene.actors
    x, y = truth.scene.to_ego_frame(actors.position).T
    return bool((actors.hazard & ~truth.visible & (x > 0) & (x < 30) & (abs(y) < 10)).any())


if __name__ == "__main__":
    main()
