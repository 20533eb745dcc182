"""Road layouts: highway-env lane networks plus everything drawn around them.

A `Layout` holds a highway-env `RoadNetwork` (the lanes vehicles drive on), the rasterised `RoadMap`
(what sensors see on the ground), stop lines, traffic-light and stop-sign placements and sidewalk
walkways. Two builders serve the four scenarios: `street` (#1, #2) and `intersection` (#3, #4).
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from highway_env.road.lane import AbstractLane, CircularLane, LineType, StraightLane
from highway_env.road.road import RoadNetwork

from dos_envs.common.path import Path
from dos_envs.common.scene import Ground, RoadMap

MARK_WIDTH = 0.15  # painted line width [m]
SIDEWALK_WIDTH = 3.0


@dataclass
class StopLine:
    """Where traffic on `approach` must stop: a point and the approach's direction of travel."""

    approach: str
    position: np.ndarray  # (2,) centre of the line
    heading: float  # direction of travel of the approaching traffic
    half_width: float  # half the width of the inbound roadway


@dataclass
class Layout:
    network: RoadNetwork
    roadmap: RoadMap
    stop_lines: dict[str, StopLine] = field(default_factory=dict)
    # signal pole placements: approach -> (position, heading of the traffic it controls)
    light_poles: dict[str, tuple[np.ndarray, float]] = field(default_factory=dict)
    lane_width: float = 3.5

    def lane(self, start: str, end: str, index: int) -> AbstractLane:
        return self.network.get_lane((start, end, index))

    def path(self, *lanes: tuple[str, str, int]) -> Path:
        """A drivable path through consecutive lanes, e.g. path(("s_in", "x", 0), ("x", "n_out", 0))."""
        return Path.from_lanes([self.network.get_lane(idx) for idx in lanes])


def _paint_strip(roadmap: RoadMap, start, end, half_width: float, ground: int) -> None:
    """Paint a straight strip of width 2*half_width from start to end."""
    start, end = np.asarray(start, float), np.asarray(end, float)
    d = end - start
    n = np.array([-d[1], d[0]]) / (np.linalg.norm(d) + 1e-12) * half_width
    roadmap.paint_polygon(np.array([start + n, end + n, end - n, start - n]), ground)


def _paint_dashes(roadmap: RoadMap, start, end, dash: float = 3.0, gap: float = 6.0) -> None:
    start, end = np.asarray(start, float), np.asarray(end, float)
    length = float(np.linalg.norm(end - start))
    u = (end - start) / length
    for a in np.arange(0.0, length - dash, dash + gap):
        _paint_strip(roadmap, start + u * a, start + u * (a + dash), MARK_WIDTH, Ground.LANE_MARK)


def street(
    length: float = 220.0,
    forward_lanes: int = 1,
    backward_lanes: int = 1,
    lane_width: float = 3.5,
    parking_right: bool = True,
    parking_left: bool = False,
    parking_width: float = 2.4,
    speed_limit: float = 13.9,
) -> Layout:
    """A straight urban street along +x from x=0 to x=length, right-hand traffic.

    Forward lanes (driving +x) lie at y < 0, lane 0 next to the centre line; backward lanes at y > 0.
    Parking lanes run along the curbs, then sidewalks, then building lots (OFFROAD).
    Nodes: "w" -> "e" forward, "e" -> "w" backward.
    """
    net = RoadNetwork()
    x0, x1 = 0.0, length
    for i in range(forward_lanes):
        y = -(i + 0.5) * lane_width
        net.add_lane("w", "e", StraightLane([x0, y], [x1, y], width=lane_width, speed_limit=speed_limit))
    for i in range(backward_lanes):
        y = (i + 0.5) * lane_width
        net.add_lane("e", "w", StraightLane([x1, y], [x0, y], width=lane_width, speed_limit=speed_limit))

    right_edge = -forward_lanes * lane_width - (parking_width if parking_right else 0.0)
    left_edge = backward_lanes * lane_width + (parking_width if parking_left else 0.0)
    margin = 20.0
    roadmap = RoadMap.blank(x0 - margin, x1 + margin, right_edge - SIDEWALK_WIDTH - 8, left_edge + SIDEWALK_WIDTH + 8)
    xa, xb = x0 - margin, x1 + margin
    _paint_strip(roadmap, [xa, right_edge - SIDEWALK_WIDTH / 2], [xb, right_edge - SIDEWALK_WIDTH / 2],
                 SIDEWALK_WIDTH / 2, Ground.SIDEWALK)
    _paint_strip(roadmap, [xa, left_edge + SIDEWALK_WIDTH / 2], [xb, left_edge + SIDEWALK_WIDTH / 2],
                 SIDEWALK_WIDTH / 2, Ground.SIDEWALK)
    _paint_strip(roadmap, [xa, (right_edge + left_edge) / 2], [xb, (right_edge + left_edge) / 2],
                 (left_edge - right_edge) / 2, Ground.ROAD)
    if parking_right:
        y = -forward_lanes * lane_width - parking_width / 2
        _paint_strip(roadmap, [xa, y], [xb, y], parking_width / 2, Ground.PARKING)
        _paint_strip(roadmap, [xa, y + parking_width / 2], [xb, y + parking_width / 2], MARK_WIDTH, Ground.LANE_MARK)
    if parking_left:
        y = backward_lanes * lane_width + parking_width / 2
        _paint_strip(roadmap, [xa, y], [xb, y], parking_width / 2, Ground.PARKING)
        _paint_strip(roadmap, [xa, y - parking_width / 2], [xb, y - parking_width / 2], MARK_WIDTH, Ground.LANE_MARK)
    _paint_strip(roadmap, [xa, 0.0], [xb, 0.0], 2 * MARK_WIDTH, Ground.LANE_MARK)  # solid centre line
    for i in range(1, forward_lanes):
        _paint_dashes(roadmap, [xa, -i * lane_width], [xb, -i * lane_width])
    for i in range(1, backward_lanes):
        _paint_dashes(roadmap, [xa, i * lane_width], [xb, i * lane_width])
    return Layout(net, roadmap, lane_width=lane_width)


# Intersection arms, named by where they are; rotation maps the canonical south arm onto each.
ARMS = {"s": 0.0, "e": np.pi / 2, "n": np.pi, "w": 3 * np.pi / 2}
LEFT_OF = {"s": "w", "w": "n", "n": "e", "e": "s"}  # arm reached by turning left from an arm's inbound lanes
RIGHT_OF = {v: k for k, v in LEFT_OF.items()}
OPPOSITE = {"s": "n", "n": "s", "e": "w", "w": "e"}


def _rot(angle: float):
    c, s = np.cos(angle), np.sin(angle)
    return lambda p: np.array([c * p[0] - s * p[1], s * p[0] + c * p[1]])


def intersection(
    inbound_lanes: int = 2,
    outbound_lanes: int = 2,
    lane_width: float = 3.5,
    arm_length: float = 90.0,
    speed_limit: float = 13.9,
    dedicated_left: bool = True,
) -> Layout:
    """A signalised 4-way intersection centred at the origin, right-hand traffic.

    Each arm has `inbound_lanes` towards the centre (lane 0 innermost; a left-turn-only lane when
    `dedicated_left` and there are two or more, else it also goes straight) and `outbound_lanes` away from it. The canonical south arm's inbound lanes run
    north at x = (i + 0.5) * lane_width. Nodes per arm a: "{a}_far" -> "{a}_in" (inbound, ends at the stop
    line area), "{a}_in" -> "{b}_out" (connectors through the box), "{b}_out" -> "{b}_far" (outbound).
    """
    net = RoadNetwork()
    half = max(inbound_lanes, outbound_lanes) * lane_width
    c = half + 1.0  # the box's half size: roadway plus a little room for the stop line
    crosswalk = 3.0  # crosswalk depth beyond the box
    entry = c + crosswalk + 0.5  # inbound lanes end here (the stop line)
    for arm, angle in ARMS.items():
        R = _rot(angle)
        for i in range(inbound_lanes):
            x = (i + 0.5) * lane_width
            net.add_lane(f"{arm}_far", f"{arm}_in",
                         StraightLane(R([x, -arm_length]), R([x, -entry]), width=lane_width, speed_limit=speed_limit))
        for i in range(outbound_lanes):
            x = -(i + 0.5) * lane_width
            net.add_lane(f"{arm}_out", f"{arm}_far",
                         StraightLane(R([x, -entry]), R([x, -arm_length]), width=lane_width, speed_limit=speed_limit))
        # Connectors from this arm's inbound lanes, built in the canonical frame then rotated.
        straight_lanes = range(1, inbound_lanes) if (inbound_lanes > 1 and dedicated_left) else range(inbound_lanes)
        for i in straight_lanes:
            x = (i + 0.5) * lane_width
            j = min(i, outbound_lanes - 1)
            xo = (j + 0.5) * lane_width
            net.add_lane(f"{arm}_in", f"{OPPOSITE[arm]}_out",
                         StraightLane(R([x, -entry]), R([xo, entry]), width=lane_width, speed_limit=speed_limit))
        # Left turn: innermost inbound lane -> innermost outbound lane of the left arm, via a quarter circle
        # tangent to both (approach the box edge straight, then turn).
        xl = 0.5 * lane_width
        radius = entry + xl
        # (highway-env's `clockwise` means increasing phase: its screen y axis points down)
        left = CircularLane(R([-entry, -entry]), radius, angle + 0.0, angle + np.pi / 2, clockwise=True,
                            width=lane_width, speed_limit=speed_limit)
        net.add_lane(f"{arm}_in", f"{LEFT_OF[arm]}_out", left)
        # Right turn: outermost inbound lane -> outermost outbound lane of the right arm.
        xr = (inbound_lanes - 0.5) * lane_width
        xro = (outbound_lanes - 0.5) * lane_width
        radius_r = entry - xr
        if radius_r > 1.0 and abs(xr - xro) < 1e-6:
            right = CircularLane(R([entry, -entry]), radius_r, angle + np.pi, angle + np.pi / 2, clockwise=False,
                                 width=lane_width, speed_limit=speed_limit)
            net.add_lane(f"{arm}_in", f"{RIGHT_OF[arm]}_out", right)

    extent = arm_length + 10
    roadmap = RoadMap.blank(-extent, extent, -extent, extent)
    stop_lines, poles = {}, {}
    road_half = (inbound_lanes + outbound_lanes) * lane_width / 2
    xm = (inbound_lanes - outbound_lanes) * lane_width / 2  # roadway centre offset from the centre line
    # Sidewalk strips overlap at the corners, which then stay sidewalk; roadway is painted on top.
    for angle in ARMS.values():
        R = _rot(angle)
        _paint_strip(roadmap, R([xm, -extent]), R([xm, c + SIDEWALK_WIDTH]), road_half + SIDEWALK_WIDTH, Ground.SIDEWALK)
    for angle in ARMS.values():
        R = _rot(angle)
        _paint_strip(roadmap, R([xm, -extent]), R([xm, -c]), road_half, Ground.ROAD)
    roadmap.paint_polygon(np.array([[-c, -c], [c, -c], [c, c], [-c, c]]), Ground.ROAD)
    for arm, angle in ARMS.items():
        R = _rot(angle)
        # centre line (solid) and lane dashes
        _paint_strip(roadmap, R([0.0, -extent]), R([0.0, -entry]), 2 * MARK_WIDTH, Ground.LANE_MARK)
        for i in range(1, inbound_lanes):
            _paint_dashes(roadmap, R([i * lane_width, -extent]), R([i * lane_width, -entry]))
        for i in range(1, outbound_lanes):
            _paint_dashes(roadmap, R([-i * lane_width, -extent]), R([-i * lane_width, -entry]))
        # zebra crosswalk across the whole arm between the box and the stop line
        x_lo, x_hi = -outbound_lanes * lane_width, inbound_lanes * lane_width
        for xz in np.arange(x_lo + 0.4, x_hi - 0.2, 1.0):
            _paint_strip(roadmap, R([xz, -c - crosswalk]), R([xz, -c]), 0.25, Ground.CROSSWALK)
        # stop line across the inbound lanes
        _paint_strip(roadmap, R([0.1, -entry]), R([x_hi, -entry]), 0.25, Ground.STOP_LINE)
        heading = angle + np.pi / 2
        stop_lines[arm] = StopLine(arm, R([x_hi / 2, -entry]), heading, x_hi / 2)
        # the signal for this approach stands at the far right corner, facing the approaching traffic
        poles[arm] = (R([x_hi + 1.2, c + 1.0]), heading)
    return Layout(net, roadmap, stop_lines, poles, lane_width=lane_width)
