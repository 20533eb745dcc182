"""Road layouts: highway-env lane networks plus everything drawn around them.

A `Layout` holds a highway-env `RoadNetwork` (the lanes vehicles drive on), the rasterised `RoadMap`
(what sensors see on the ground), stop lines, traffic-light and stop-sign placements and sidewalk
walkways. Builders: `street` (#1, #2), `intersection` (#3, #4, one `Junction`) and `junction_layout`, any
number of junctions whose arms meet end to end (DOS-Town's grid, `dos_envs.simulation.town`).
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from highway_env.road.lane import AbstractLane, CircularLane, PolyLaneFixedWidth, StraightLane
from highway_env.road.road import RoadNetwork

from dos_envs.simulation.geometry import Frame
from dos_envs.simulation.path import Path
from dos_envs.simulation.scene import Ground, RoadMap

MARK_WIDTH = 0.15  # painted line width [m]
SIDEWALK_WIDTH = 3.0
CROSSWALK_DEPTH = 3.0  # [m] between the box and the stop line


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

    def stop_points_on(self, path: Path) -> list[tuple[float, str]]:
        """Stop lines a path crosses heading the same way: (path s, approach)."""
        out = []
        for approach, line in self.stop_lines.items():
            s, lat = path.project(line.position[None])
            if abs(lat[0]) <= line.half_width + 0.5 and 0 < s[0] < path.length:
                if abs(np.cos(path.heading_at(s[0]) - line.heading)) > 0.9:
                    out.append((float(s[0]), approach))
        return sorted(out)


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


@dataclass
class Junction:
    """One 4-way junction, centred at `centre`, right-hand traffic.

    Each arm has `lanes[arm]` lanes each way: inbound towards the centre (lane 0 innermost; a left-turn-only
    lane when `dedicated_left` and there are two or more, else it also goes straight) and outbound away from
    it, `arm_lengths[arm]` metres long from the centre (a town's four-lane avenue crosses a two-lane street
    in one junction); the ground of an arm in `dead_ends` is painted 10 m
    past its lanes. Node names: `{name}{arm}_far` -> `{name}{arm}_in` (inbound, ending at the stop line),
    `{name}{arm}_in` -> `{name}{b}_out` (connectors through the box), `{name}{b}_out` -> `{name}{b}_far`
    (outbound); stop lines and signals are keyed by the approach `{name}{arm}`."""

    centre: tuple[float, float]
    name: str
    arm_lengths: dict[str, float]
    lanes: dict[str, int]
    lane_width: float = 3.5
    dedicated_left: bool = True
    dead_ends: frozenset[str] = frozenset(ARMS)
    # [m] the signal poles stand this far past the box's edge, at the far right corner; past the crosswalk in
    # a small junction, whose tight right turns would otherwise sweep the corner where they stand
    pole_setback: float = 1.0
    parking_width: float = 0.0  # [m] a parking lane along both curbs of every arm (0: none)
    parking_setback: float = 12.0  # [m] the parking lanes end this far before the stop lines
    # [m] from the crosswalk back to the stop line; a town's is deeper, so that a truck turning right from
    # a one-lane street clears a car waiting at the line of the street it turns into
    stop_setback: float = 0.5

    @property
    def box_half(self) -> float:
        """Half the size of the box: the roadway plus a little room for the stop line."""
        return max(self.lanes.values()) * self.lane_width + 1.0

    @property
    def entry(self) -> float:
        """Distance from the centre to the stop lines, where the inbound lanes end."""
        return self.box_half + CROSSWALK_DEPTH + self.stop_setback

    def _frame(self, arm: str):
        """Maps the canonical south arm's coordinates onto `arm`, at the junction's place."""
        return Frame(self.centre, ARMS[arm]).point

    @property
    def parking_start(self) -> float:
        """Distance from the centre to where the parking lanes begin."""
        return self.entry + self.parking_setback

    def _extent(self, arm: str) -> float:
        return self.arm_lengths[arm] + (10.0 if arm in self.dead_ends else 0.0)

    def add_lanes(self, net: RoadNetwork, speed_limit: float) -> None:
        lw, n, entry = self.lane_width, self.name, self.entry
        for arm, angle in ARMS.items():
            R, length, lanes = self._frame(arm), self.arm_lengths[arm], self.lanes[arm]
            for i in range(lanes):
                x = (i + 0.5) * lw
                net.add_lane(f"{n}{arm}_far", f"{n}{arm}_in",
                             StraightLane(R([x, -length]), R([x, -entry]), width=lw, speed_limit=speed_limit))
            for i in range(lanes):
                x = -(i + 0.5) * lw
                net.add_lane(f"{n}{arm}_out", f"{n}{arm}_far",
                             StraightLane(R([x, -entry]), R([x, -length]), width=lw, speed_limit=speed_limit))
            # Connectors from this arm's inbound lanes, built in the canonical frame then placed; lane i goes
            # straight on into outbound lane i, or the outermost one where the road ahead has fewer.
            dedicated = lanes > 1 and self.dedicated_left
            for i in range(1, lanes) if dedicated else range(lanes):
                xo = (min(i, self.lanes[OPPOSITE[arm]] - 1) + 0.5) * lw
                net.add_lane(f"{n}{arm}_in", f"{n}{OPPOSITE[arm]}_out",
                             StraightLane(R([(i + 0.5) * lw, -entry]), R([xo, entry]), width=lw, speed_limit=speed_limit))
            # Left turn: innermost inbound lane -> innermost outbound lane of the left arm, via a quarter circle
            # tangent to both (approach the box edge straight, then turn).
            # (highway-env's `clockwise` means increasing phase: its screen y axis points down)
            left = CircularLane(R([-entry, -entry]), entry + 0.5 * lw, angle + 0.0, angle + np.pi / 2, clockwise=True,
                                width=lw, speed_limit=speed_limit)
            net.add_lane(f"{n}{arm}_in", f"{n}{LEFT_OF[arm]}_out", left)
            # Right turn: outermost inbound lane -> outermost outbound lane of the right arm, via a quarter circle
            # tangent to both, with a straight run into (or out of) the box where the two roads' widths differ.
            xr, xro = (lanes - 0.5) * lw, (self.lanes[RIGHT_OF[arm]] - 0.5) * lw
            radius = entry - max(xr, xro)
            if radius > 1.0:
                if xr == xro:
                    right = CircularLane(R([entry, -entry]), radius, angle + np.pi, angle + np.pi / 2, clockwise=False,
                                         width=lw, speed_limit=speed_limit)
                else:
                    phase = np.linspace(np.pi, np.pi / 2, 16)
                    arc = np.stack([xr + radius + radius * np.cos(phase), -xro - radius + radius * np.sin(phase)], -1)
                    points = np.array([[xr, -entry], *arc, [entry, -xro]])
                    points = points[np.r_[True, np.linalg.norm(np.diff(points, axis=0), axis=1) > 1e-6]]
                    right = PolyLaneFixedWidth([tuple(R(p)) for p in points], width=lw, speed_limit=speed_limit)
                net.add_lane(f"{n}{arm}_in", f"{n}{RIGHT_OF[arm]}_out", right)

    # The ground is painted in three passes over all of a layout's junctions (sidewalks, roadway, markings),
    # so that where two junctions' arms meet, one's sidewalk never covers the other's road.
    def _road_half(self, arm: str) -> float:
        """Half the arm's roadway width (its centre is the centre line: as many lanes each way)."""
        return self.lanes[arm] * self.lane_width

    def paint_sidewalks(self, roadmap: RoadMap) -> None:
        for arm in ARMS:  # the strips overlap at the corners, which stay sidewalk; roadway is painted on top
            R, road_half = self._frame(arm), self._road_half(arm)
            _paint_strip(roadmap, R([0.0, -self._extent(arm)]), R([0.0, self.box_half + SIDEWALK_WIDTH]),
                         road_half + SIDEWALK_WIDTH, Ground.SIDEWALK)
            if self.parking_width:  # the curbs step out by the parking lanes
                _paint_strip(roadmap, R([0.0, -self._extent(arm)]), R([0.0, -self.parking_start]),
                             road_half + self.parking_width + SIDEWALK_WIDTH, Ground.SIDEWALK)

    def paint_roadway(self, roadmap: RoadMap) -> None:
        c = self.box_half
        for arm in ARMS:
            R, road_half = self._frame(arm), self._road_half(arm)
            _paint_strip(roadmap, R([0.0, -self._extent(arm)]), R([0.0, -c]), road_half, Ground.ROAD)
            if self.parking_width:
                for x in (road_half + self.parking_width / 2, -(road_half + self.parking_width / 2)):
                    _paint_strip(roadmap, R([x, -self._extent(arm)]), R([x, -self.parking_start]),
                                 self.parking_width / 2, Ground.PARKING)
        roadmap.paint_polygon(np.array([[-c, -c], [c, -c], [c, c], [-c, c]]) + np.asarray(self.centre, float), Ground.ROAD)

    def paint_markings(self, roadmap: RoadMap, stop_lines: dict[str, StopLine],
                       poles: dict[str, tuple[np.ndarray, float]]) -> None:
        """Lines, dashes, crosswalks and stop lines; records each approach's stop line and signal pole."""
        lw, c, entry = self.lane_width, self.box_half, self.entry
        for arm, angle in ARMS.items():
            R, extent, lanes = self._frame(arm), self._extent(arm), self.lanes[arm]
            _paint_strip(roadmap, R([0.0, -extent]), R([0.0, -entry]), 2 * MARK_WIDTH, Ground.LANE_MARK)  # centre line
            if self.parking_width:  # the parking lanes' edges
                for x in (lanes * lw, -lanes * lw):
                    _paint_strip(roadmap, R([x, -extent]), R([x, -self.parking_start]), MARK_WIDTH, Ground.LANE_MARK)
            for i in range(1, lanes):
                _paint_dashes(roadmap, R([i * lw, -extent]), R([i * lw, -entry]))
                _paint_dashes(roadmap, R([-i * lw, -extent]), R([-i * lw, -entry]))
            # zebra crosswalk across the whole arm between the box and the stop line
            x_lo, x_hi = -lanes * lw, lanes * lw
            for xz in np.arange(x_lo + 0.4, x_hi - 0.2, 1.0):
                _paint_strip(roadmap, R([xz, -c - CROSSWALK_DEPTH]), R([xz, -c]), 0.25, Ground.CROSSWALK)
            _paint_strip(roadmap, R([0.1, -entry]), R([x_hi, -entry]), 0.25, Ground.STOP_LINE)  # across the inbound lanes
            heading = angle + np.pi / 2
            approach = f"{self.name}{arm}"
            stop_lines[approach] = StopLine(approach, R([x_hi / 2, -entry]), heading, x_hi / 2)
            # the signal for this approach stands at the far right corner, facing the approaching traffic
            poles[approach] = (R([x_hi + 1.2, c + self.pole_setback]), heading)


def junction_layout(junctions: list[Junction], bounds: tuple[float, float, float, float],
                    speed_limit: float = 13.9) -> Layout:
    """Junctions whose arms meet end to end (or end in `dead_ends`) on one ground map over `bounds`
    (x_min, x_max, y_min, y_max)."""
    net = RoadNetwork()
    for junction in junctions:
        junction.add_lanes(net, speed_limit)
    roadmap = RoadMap.blank(*bounds)
    stop_lines: dict[str, StopLine] = {}
    poles: dict[str, tuple[np.ndarray, float]] = {}
    for junction in junctions:
        junction.paint_sidewalks(roadmap)
    for junction in junctions:
        junction.paint_roadway(roadmap)
    for junction in junctions:
        junction.paint_markings(roadmap, stop_lines, poles)
    return Layout(net, roadmap, stop_lines, poles, lane_width=junctions[0].lane_width)


def intersection(
    lanes: int = 2,
    lane_width: float = 3.5,
    arm_length: float = 90.0,
    speed_limit: float = 13.9,
    dedicated_left: bool = True,
) -> Layout:
    """A lone signalised 4-way `Junction` centred at the origin, named "": the canonical south arm's inbound
    lanes run north at x = (i + 0.5) * lane_width, its nodes are "s_far", "s_in", "s_out", its approach "s"."""
    junction = Junction((0.0, 0.0), "", {arm: arm_length for arm in ARMS}, {arm: lanes for arm in ARMS},
                        lane_width, dedicated_left)
    extent = arm_length + 10
    return junction_layout([junction], (-extent, extent, -extent, extent), speed_limit)
