"""Top-down RGB view centred on the ego (north up): ground semantics, route, actors, light states.

Hidden actors (not visible to any ego sensor) are drawn with a white outline so videos show the occlusion.
It is the env's `render()` and the dashboard's map panel; it lives with the sensors because it draws in the
cameras' palette (`dos_envs.sensors.palette`) and marks what their visibility flags say is hidden.
"""
from __future__ import annotations

import numpy as np

from dos_envs.sensors.palette import ACTOR_COLOURS, GROUND_COLOURS, Look
from dos_envs.simulation.geometry import box_corners, polygon_mask
from dos_envs.simulation.path import Path
from dos_envs.simulation.scene import ActorKind, LightState, RoadMap, Scene

EGO_COLOUR = np.array((255, 140, 0), np.uint8)  # the paper's figures draw the ego in orange
ROUTE_COLOUR = np.array((255, 255, 255), np.uint8)
LAMP_LOOK = {LightState.RED: Look.LAMP_RED, LightState.YELLOW: Look.LAMP_YELLOW, LightState.GREEN: Look.LAMP_GREEN,
             LightState.NONE: Look.LAMP_OFF}


def render_top_down(scene: Scene, roadmap: RoadMap, route: Path | None = None, visible: np.ndarray | None = None,
                    size: int = 480, meters: float = 64.0) -> np.ndarray:
    """(size, size, 3) uint8 image covering `meters` around the ego."""
    res = meters / size
    x_min = scene.ego_position[0] - meters / 2
    y_min = scene.ego_position[1] - meters / 2
    centres = (np.arange(size) + 0.5) * res
    px, py = np.meshgrid(x_min + centres, y_min + centres)  # row i <-> y_min + (i + 0.5) res
    img = GROUND_COLOURS[roadmap.lookup(np.stack([px, py], -1))]
    grid = (x_min, y_min, res, (size, size))

    def fill(polygon, colour):
        mask, (i0, j0) = polygon_mask(polygon, *grid)
        if mask is not None:
            img[i0:i0 + mask.shape[0], j0:j0 + mask.shape[1]][mask] = colour

    if route is not None:
        for a, b in zip(route.points[:-1], route.points[1:]):
            d = (b - a) / (np.linalg.norm(b - a) + 1e-9) * 0.15
            n = np.array([-d[1], d[0]])
            fill(np.array([a + n, b + n, b - n, a - n]), ROUTE_COLOUR)
    actors = scene.actors
    corners = box_corners(actors.position, actors.heading, np.maximum(actors.length, 0.6),
                          np.maximum(actors.width, 0.6)) if len(actors) else []
    for k in range(len(actors)):
        kind = ActorKind(actors.kind[k])
        if kind == ActorKind.TRAFFIC_LIGHT:
            colour = ACTOR_COLOURS[LAMP_LOOK[LightState(actors.light_state[k])]]
        elif kind == ActorKind.STOP_SIGN:
            colour = ACTOR_COLOURS[Look.STOP_SIGN]
        elif actors.parked[k]:
            colour = ACTOR_COLOURS[Look.PARKED_CAR]
        else:
            colour = ACTOR_COLOURS[{ActorKind.CAR: Look.CAR, ActorKind.TRUCK: Look.TRUCK,
                                    ActorKind.PEDESTRIAN: Look.PEDESTRIAN}[kind]]
        if visible is not None and not visible[k]:
            grown = box_corners(actors.position[k], actors.heading[k], max(actors.length[k], 0.6) + 0.6,
                                max(actors.width[k], 0.6) + 0.6)[0]
            fill(grown, np.array((255, 255, 255), np.uint8))
        fill(corners[k], colour)
    fill(box_corners(scene.ego_position, scene.ego_heading, scene.ego_extent[0], scene.ego_extent[1])[0], EGO_COLOUR)
    return np.ascontiguousarray(img[::-1])  # image row 0 is the north edge
