"""A debugging/video dashboard: the five camera views, LiDAR from above with hidden actors marked, and any
extra panels (e.g. BEV or occupancy label images from the environment)."""
from __future__ import annotations

import matplotlib

matplotlib.use("Agg")  # headless; must precede pyplot

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.patches import Polygon  # noqa: E402

from dos_envs.sensors.raycast import ground_under  # noqa: E402
from dos_envs.simulation.geometry import box_corners  # noqa: E402
from dos_envs.simulation.scene import RoadMap, Scene  # noqa: E402

TOP_DOWN_EXTENT = (-25.0, 45.0, -35.0, 35.0)  # ego frame x_min, x_max, y_min, y_max in metres


def _top_down(ax, obs: dict, scene: Scene, visible: np.ndarray) -> None:
    """LiDAR points (coloured by height) and actor boxes in the ego frame, x up the panel, y to the left."""
    if "lidar" in obs:
        points = obs["lidar"][obs["lidar_mask"].astype(bool)]
        ax.scatter(-points[:, 1], points[:, 0], c=points[:, 2], s=0.3, cmap="viridis", vmin=0.0, vmax=4.0)
    actors = scene.actors
    if len(actors):
        corners = scene.to_ego_frame(box_corners(actors.position, actors.heading, actors.length, actors.width))
        for box, seen in zip(corners, visible):
            outline = np.stack([-box[:, 1], box[:, 0]], axis=-1)
            ax.add_patch(Polygon(outline, closed=True, fill=not seen, alpha=1.0 if seen else 0.35,
                                 edgecolor="limegreen" if seen else "red", facecolor="red",
                                 linestyle="-" if seen else "--", linewidth=1.0))
            if not seen:
                centre = outline.mean(axis=0)
                ax.plot(*centre, marker="x", color="red", markersize=5)
    length, width, _ = scene.ego_extent
    ego = box_corners(np.zeros(2), 0.0, length, width)[0]
    ax.add_patch(Polygon(np.stack([-ego[:, 1], ego[:, 0]], -1), closed=True, color="white"))
    x_min, x_max, y_min, y_max = TOP_DOWN_EXTENT
    ax.set_xlim(-y_max, -y_min)
    ax.set_ylim(x_min, x_max)
    ax.set_facecolor("black")
    ax.set_aspect("equal")
    ax.set_xticks([])
    ax.set_yticks([])
    ax.set_title(f"LiDAR + actors (red x: hidden, {int((~visible).sum())} of {len(visible)})", fontsize=8)


def dashboard_image(
    obs: dict, scene: Scene, roadmap: RoadMap, visible: np.ndarray, extra_panels: dict[str, np.ndarray] | None = None,
    heading: str = "",
) -> np.ndarray:
    """Compose one (H, W, 3) uint8 RGB dashboard.

    Args:
        obs: a `SensorSuite` observation (missing sensors are skipped).
        scene: the scene it was taken of; actors are drawn from it in the top-down panel.
        roadmap: the ground map (drawn faintly under the top-down panel for orientation).
        visible: (N,) bool visible-to-ego flags; hidden actors are marked in red.
        extra_panels: title -> image (H, W) or (H, W, 3), e.g. BEV or occupancy labels.
        heading: a line above the panels (the dashboard's: the time and the ego's speed).
    """
    extra_panels = extra_panels or {}
    cameras = [name for name in ("left", "front", "right", "rear", "focus") if name in obs]
    panels = len(cameras) + 1 + len(extra_panels)
    columns = min(max(panels, 1), 4)
    rows = -(-panels // columns)
    fig, axes = plt.subplots(rows, columns, figsize=(3.2 * columns, 3.2 * rows), dpi=100, squeeze=False)
    axes = axes.ravel()
    for ax, name in zip(axes, cameras):
        ax.imshow(obs[name], interpolation="nearest")
        ax.set_title(name, fontsize=8)
    top_down = axes[len(cameras)]
    _draw_roadmap(top_down, scene, roadmap)
    _top_down(top_down, obs, scene, np.asarray(visible, dtype=bool))
    for ax, (title, image) in zip(axes[len(cameras) + 1 :], extra_panels.items()):
        ax.imshow(image, interpolation="nearest", cmap=None if np.ndim(image) == 3 else "magma")
        ax.set_title(title, fontsize=8)
    for ax in axes:
        if ax is not top_down:
            ax.set_xticks([])
            ax.set_yticks([])
    for ax in axes[panels:]:
        ax.axis("off")
    if heading:
        fig.suptitle(heading, fontsize=10)
    fig.tight_layout()
    fig.canvas.draw()
    image = np.asarray(fig.canvas.buffer_rgba())[..., :3].copy()
    plt.close(fig)
    return image


def _draw_roadmap(ax, scene: Scene, roadmap: RoadMap, resolution: float = 0.5) -> None:
    """The road map resampled into the top-down panel's ego-frame extent, as a dim background."""
    x_min, x_max, y_min, y_max = TOP_DOWN_EXTENT
    xs = np.arange(x_max, x_min, -resolution)  # panel rows: forward at the top
    ys = np.arange(y_max, y_min, -resolution)  # panel columns: left at the left
    ego_x, ego_y = np.meshgrid(xs, ys, indexing="ij")
    ground = ground_under(scene, roadmap, ego_x, ego_y)
    ax.imshow(ground, cmap="gray", vmin=0, vmax=12, extent=(-y_max, -y_min, x_min, x_max), interpolation="nearest")

