"""A picture of a DOS-Town with routes drawn on it: `python -m dos_envs.tools.town_map --out town.png`.

Without `--seeds`, the benchmark's town 0 with its ten evaluation routes (a dot where each starts); with
`--seeds 1,2,3`, the procedural routes of those reset seeds instead (each on its own training town, so only
the first seed's town is drawn beneath them, and the others' routes are drawn over it for their shape).
Signalised junctions are marked with a lamp, all-way stops with an octagon, and each scenario instance on a
route with its kind's marker in the route's colour.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import gymnasium as gym
import numpy as np

import dos_envs
from dos_envs.envs.town import NUM_ROUTES
from dos_envs.plumbing.cli import parse_args
from dos_envs.sensors.palette import GROUND_COLOURS
from dos_envs.simulation.town import BLOCK, Town


@dataclass
class Args:
    out: str = field(default="town.png", metadata={"help": "where the PNG goes"})
    seeds: str = field(default="", metadata={"help": "comma-separated procedural reset seeds (default: the ten "
                                                     "benchmark routes)"})
    dpi: int = field(default=120, metadata={"help": "resolution of the PNG"})


def main(argv: list[str] | None = None) -> None:
    args = parse_args(Args, argv, description=__doc__)
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    env = gym.make(dos_envs.TOWN_ENV_ID, config={"sensors": {"enabled": False}}).unwrapped
    resets = ([{"options": {"route": k}} for k in range(NUM_ROUTES)] if not args.seeds
              else [{"seed": int(s)} for s in args.seeds.split(",")])
    routes = []
    for kwargs in resets:
        env.reset(**kwargs)
        label = f"route {kwargs['options']['route']}" if "options" in kwargs else f"seed {kwargs['seed']}"
        routes.append((label, env.route, env.route_length, env.params["town_seed"], env.episode.scenarios))
    town = Town.get(routes[0][3])
    roadmap = town.layout.roadmap
    step = 4  # 1 m per pixel
    image = GROUND_COLOURS[roadmap.grid[::step, ::step]]
    extent = (roadmap.x_min, roadmap.x_min + roadmap.grid.shape[1] * roadmap.resolution,
              roadmap.y_min, roadmap.y_min + roadmap.grid.shape[0] * roadmap.resolution)
    fig, ax = plt.subplots(figsize=(11, 8.5))
    ax.imshow(image, origin="lower", extent=extent)
    colours = plt.cm.tab10(np.linspace(0, 1, 10))
    for k, (label, route, length, _, _) in enumerate(routes):
        offset = (k - len(routes) / 2) * 0.6  # side by side where routes share a road
        normal = np.stack([-np.sin(h := np.r_[route.seg_heading, route.seg_heading[-1]]), np.cos(h)], -1)
        pts = route.points + normal * offset
        colour = colours[k % 10]
        ax.plot(pts[:, 0], pts[:, 1], color=colour, lw=2.0, label=f"{label}: {length / 1000:.2f} km")
        ax.plot(*pts[0], "o", color=colour, ms=7, mec="black")
        ax.annotate("", xy=pts[-1], xytext=pts[-8], arrowprops=dict(arrowstyle="-|>", color=colour, lw=2))
    markers = dict(zip(sorted({s.name for *_, scenarios in routes for s in scenarios}), "^vsDP*Xh"))
    for k, (_, route, _, _, scenarios) in enumerate(routes):
        for scenario in scenarios:
            ax.plot(*route.position(scenario.route_s), marker=markers[scenario.name], ms=6, mfc=colours[k % 10],
                    mec="black", mew=0.6, ls="none", zorder=5)
    for name, marker in markers.items():
        ax.plot([], [], marker, mfc="white", mec="black", ls="none", label=f"scenario: {name}")
    for node in town.nodes:
        x, y = node[1] * BLOCK, node[0] * BLOCK
        ax.plot(x, y, marker="o" if town.signalised[node] else "8", ms=9, mfc="gold" if town.signalised[node] else "red",
                mec="black", ls="none")
    ax.plot([], [], "o", mfc="gold", mec="black", ls="none", label="signalised junction")
    ax.plot([], [], "8", mfc="red", mec="black", ls="none", label="all-way stop")
    ax.set_title(f"DOS-Town {town.seed}: " + ("the ten evaluation routes" if not args.seeds else "procedural routes"))
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=8)
    fig.tight_layout()
    fig.savefig(args.out, dpi=args.dpi)
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
