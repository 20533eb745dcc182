"""DOS-Town's road network: a grid of junctions fixed by a seed, and the paths that drive through it.

The town is `ROWS` x `COLS` junctions, `BLOCK` metres apart, joined by two-lane streets (one lane each way)
and, along one row and one column drawn from the seed, four-lane avenues (two lanes each way), each with a
parking lane along each curb that ends short of the junctions; the arms at the town's border are dead ends
`EDGE` metres long, roads leading out of town. Each junction is signalised (its own fixed-time plan and
offset) or an all-way stop, drawn from the town's seed. Junction (r, c) lies at (c * BLOCK, r * BLOCK): rows
run south to north, columns west to east.

A path through the town is a `Drive`: it leaves junction `start` by arm `first_arm` and turns at each
junction it reaches as `turns` says. Drives never visit a junction twice and never use the dead ends, so
every junction on one has a stop line, a command and a crossing road. On an avenue a drive picks its lane as
a driver does: the inner lane for a left turn, the outer one for a right turn into an avenue, its own lane
straight on, changing lanes mid-block where the next turn needs it, or around a `Detour` (an obstacle
standing in a lane).
"""
from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from dos_envs.simulation.geometry import Frame
from dos_envs.simulation.layout import (ARMS, CROSSWALK_DEPTH, LEFT_OF, OPPOSITE, RIGHT_OF, SIDEWALK_WIDTH, Junction,
                                    Layout, junction_layout)
from dos_envs.simulation.path import SAMPLE_STEP, Path
from dos_envs.simulation.signals import TrafficSignal

ROWS, COLS = 4, 5
BLOCK = 180.0  # [m] between junction centres
EDGE = 60.0  # [m] the dead-end arms at the border
LANE_WIDTH = 3.5
AVENUE_LANES = 2  # each way; a street has one
PARKING_WIDTH = 2.4  # [m] the parking lanes along every block's curbs
STOP_SETBACK = 1.5  # [m] behind the crosswalks (`Junction.stop_setback`)
LANE_CHANGE = 30.0  # [m] of road a drive takes to change lanes
DETOUR_CLEARANCE = 12.0  # [m] between a detour's lane change and the obstacle's centre
SIGNAL_SHARE = 0.7  # of the junctions; the others are all-way stops
# [s] each signalised junction's two greens; short, so that no red outlasts the benchmark's 25 s blocked rule
GREEN_RANGE = (10.0, 16.0)
STEP = {"n": (1, 0), "s": (-1, 0), "e": (0, 1), "w": (0, -1)}  # arm -> the neighbour it leads to
TURNS = ("straight", "left", "right")

Node = tuple[int, int]


def junction_name(node: Node) -> str:
    """The junction's prefix in node and approach names: junction (1, 2) has approach "j12s", lane nodes
    "j12s_in" and so on."""
    return f"j{node[0]}{node[1]}"


def leave_arm(enter_arm: str, turn: str) -> str:
    """The arm a vehicle leaves by when it came in on `enter_arm` and turns `turn`."""
    return {"straight": OPPOSITE, "left": LEFT_OF, "right": RIGHT_OF}[turn][enter_arm]


@dataclass(frozen=True)
class Drive:
    """A path through the town: from junction `start`, leave by `first_arm`, then turn as `turns` says at
    each junction reached; it ends `end_fraction` of the way along the block after the last turn."""

    start: Node
    first_arm: str
    turns: tuple[str, ...]
    end_fraction: float = 0.6

    def blocks(self) -> list[tuple[Node, str]]:
        """(junction, arm left by) for each block the drive runs along, the first one included."""
        return [(self.start, self.first_arm)] + [(node, leave) for node, _, leave in self.junctions()]

    def junctions(self) -> list[tuple[Node, str, str]]:
        """(junction, arm entered by, arm left by) for each junction the drive turns at."""
        out, node, arm = [], self.start, self.first_arm
        for turn in self.turns:
            node = neighbour(node, arm)
            enter = OPPOSITE[arm]
            arm = leave_arm(enter, turn)
            out.append((node, enter, arm))
        return out


@dataclass(frozen=True)
class Curb:
    """One parking lane, in the street frame of the traffic beside it (`frame`: x along its direction of
    travel, y to its left, the centre line at y = 0), from x0 to x1, on a road of `lanes` lanes each way.
    `block` is the (junction, arm) that traffic leaves by (None on a dead end's inbound side, which leads
    into town)."""

    frame: Frame
    lanes: int
    x0: float
    x1: float
    block: tuple[Node, str] | None

    @property
    def y(self) -> float:
        """The parking lane's centre."""
        return -(self.lanes * LANE_WIDTH + PARKING_WIDTH / 2)

    @property
    def sidewalk_y(self) -> float:
        """The sidewalks' centres are at +-sidewalk_y."""
        return self.lanes * LANE_WIDTH + PARKING_WIDTH + SIDEWALK_WIDTH / 2

    @staticmethod
    def lane_y(lane: int) -> float:
        """Lane `lane`'s centre (0: the inner lane, next to the centre line)."""
        return -(lane + 0.5) * LANE_WIDTH


@dataclass(frozen=True)
class Detour:
    """An obstacle standing in lane `lane` of a block, centred `x` along its curb frame: drives in that lane
    change out of it before and may change back after."""

    x: float
    lane: int


@dataclass(frozen=True)
class BlockLanes:
    """A drive's lanes along one block (its curb frame's x from x0 to the stop line at x1): `y(x)` is the
    drive's lateral place, lane `arrive` at x0, lane `leave` at x1, changes in between."""

    curb: Curb
    x0: float
    x1: float
    changes: tuple[tuple[float, float, int], ...]  # (x where a change starts, where it ends, lane after)
    arrive: int

    @property
    def leave(self) -> int:
        return self.changes[-1][2] if self.changes else self.arrive

    def y(self, x: np.ndarray) -> np.ndarray:
        y = np.full_like(x, Curb.lane_y(self.arrive))
        for start, end, after in self.changes:
            u = np.clip((x - start) / (end - start), 0.0, 1.0)
            y = y + (Curb.lane_y(after) - y) * u * u * (3 - 2 * u)  # smoothstep: no kink at either end
        return y


def neighbour(node: Node, arm: str) -> Node:
    dr, dc = STEP[arm]
    return node[0] + dr, node[1] + dc


def _inside(node: Node) -> bool:
    return 0 <= node[0] < ROWS and 0 <= node[1] < COLS


class Town:
    """One town: its layout (lanes, ground, stop lines, signal poles), its avenues and which junctions are
    signalised. Use `Town.get(seed)`: building the ground map takes a moment, and a town never changes."""

    def __init__(self, seed: int):
        self.seed = seed
        rng = np.random.default_rng([0x70E7, seed])
        avenues = np.random.default_rng([0x70E7, seed, 1])  # its own stream: the signal plans stay the towns'
        self.avenue_row, self.avenue_col = int(avenues.integers(ROWS)), int(avenues.integers(COLS))
        self.nodes: list[Node] = [(r, c) for r in range(ROWS) for c in range(COLS)]
        self.signalised = {node: bool(rng.random() < SIGNAL_SHARE) for node in self.nodes}
        plans = {}
        for node in self.nodes:
            if self.signalised[node]:
                green, cross = rng.uniform(*GREEN_RANGE, size=2)
                ns_red = cross + 3.0 + 2 * 1.0  # the cross phase's green and yellow, two all-reds
                plans[junction_name(node)] = TrafficSignal.north_south_first(
                    green=green, yellow=3.0, all_red=1.0, cross_green=cross, green_at=rng.uniform(0.0, ns_red))
        self.signal = TrafficSignal.combine(plans)  # fixed per town, as a real town's lights are
        self.stop_sign_approaches = {a for node in self.nodes if not self.signalised[node] for a in self.approaches(node)}
        self.junctions: dict[Node, Junction] = {}
        for node in self.nodes:
            dead = frozenset(arm for arm in ARMS if not _inside(neighbour(node, arm)))
            lengths = {arm: EDGE if arm in dead else BLOCK / 2 for arm in ARMS}
            self.junctions[node] = Junction(self.centre(node), junction_name(node), lengths,
                                            {arm: self.lanes(node, arm) for arm in ARMS}, LANE_WIDTH,
                                            dedicated_left=False, dead_ends=dead, pole_setback=CROSSWALK_DEPTH + 1.0,
                                            stop_setback=STOP_SETBACK,
                                            parking_width=PARKING_WIDTH)
        self.parking_start = max(j.parking_start for j in self.junctions.values())  # [m] from a junction's centre
        self.curbs = self._curbs()
        margin = EDGE + 15.0
        bounds = (-margin, (COLS - 1) * BLOCK + margin, -margin, (ROWS - 1) * BLOCK + margin)
        self.layout: Layout = junction_layout(list(self.junctions.values()), bounds)

    @staticmethod
    @lru_cache(maxsize=4)
    def get(seed: int) -> "Town":
        return Town(seed)

    @staticmethod
    def centre(node: Node) -> tuple[float, float]:
        return node[1] * BLOCK, node[0] * BLOCK

    def lanes(self, node: Node, arm: str) -> int:
        """Lanes each way on the road that leaves `node` by `arm`."""
        avenue = node[0] == self.avenue_row if arm in ("e", "w") else node[1] == self.avenue_col
        return AVENUE_LANES if avenue else 1

    def inbound_frame(self, node: Node, arm: str) -> Frame:
        """The street frame of traffic coming into `node` by `arm` (the junction's centre at x = 0)."""
        return Frame(self.centre(node), ARMS[arm] + np.pi / 2)

    def curb(self, node: Node, arm: str) -> Curb:
        """The right curb of traffic leaving `node` by `arm`, whose frame is the block's: x from the centre of
        `node` along the traffic, the stop line at the next junction at x = BLOCK - its entry."""
        return self._curbs_by_block[(node, arm)]

    def _curbs(self) -> list[Curb]:
        """Every parking lane: on each block the right curb of each direction, from `parking_start` past one
        junction to `parking_start` before the next (or the dead end's end)."""
        start, out = self.parking_start, []
        for node in self.nodes:
            for arm in ARMS:
                inside, lanes = _inside(neighbour(node, arm)), self.lanes(node, arm)
                out.append(Curb(Frame(self.centre(node), ARMS[arm] - np.pi / 2), lanes, start,
                                BLOCK - start if inside else EDGE, (node, arm)))
                if not inside:
                    out.append(Curb(self.inbound_frame(node, arm), lanes, -EDGE, -start, None))
        self._curbs_by_block = {curb.block: curb for curb in out if curb.block is not None}
        return out

    def approaches(self, node: Node) -> list[str]:
        return [junction_name(node) + arm for arm in ARMS]

    @staticmethod
    def arms_inside(node: Node) -> list[str]:
        """The arms of `node` that lead to another junction (not out of town)."""
        return [arm for arm in ARMS if _inside(neighbour(node, arm))]

    def block_span(self, node: Node, arm: str) -> tuple[float, float]:
        """The block's roadway in its curb frame: from `node`'s box to the next junction's stop line."""
        ahead = neighbour(node, arm)
        return self.junctions[node].entry, BLOCK - self.junctions[ahead].entry

    def block_length(self, node: Node, arm: str) -> float:
        """Length of the block that leaves `node` by `arm`, from its box to the next junction's stop line."""
        x0, x1 = self.block_span(node, arm)
        return x1 - x0

    # -- drives ----------------------------------------------------------------------------------------
    def _turn_lanes(self, node: Node, enter: str, turn: str) -> tuple[int, int]:
        """At `node`, entered by `enter` and turning `turn`: the inbound lane to be in and the outbound lane
        the turn ends in (-1 for both straight on: the drive keeps its lane). Mirrors `Junction.add_lanes`."""
        if turn == "left":
            return 0, 0
        if turn == "right":
            return self.lanes(node, enter) - 1, self.lanes(node, leave_arm(enter, turn)) - 1
        return -1, -1

    def block_lanes(self, drive: Drive, detours: dict[tuple[Node, str], Detour] | None = None) -> list[BlockLanes]:
        """The drive's lanes on each of its blocks, the first one included (see the module docstring)."""
        detours = detours or {}
        turns = list(drive.turns) + [None]
        out, arrive = [], None
        for (node, arm), turn in zip(drive.blocks(), turns):
            lanes = self.lanes(node, arm)
            ahead = neighbour(node, arm)
            want, after = self._turn_lanes(ahead, OPPOSITE[arm], turn) if turn else (-1, -1)
            if arrive is None:  # the drive starts in the lane its first turn needs
                arrive = want if want >= 0 else 0
            arrive = min(arrive, lanes - 1)
            leave = want if want >= 0 else arrive
            x0, x1 = self.block_span(node, arm)
            changes = self._changes(x0, x1, arrive, leave, detours.get((node, arm)))
            block = BlockLanes(self.curb(node, arm), x0, x1, changes, arrive)
            out.append(block)
            arrive = after if after >= 0 else block.leave
        return out

    @staticmethod
    def _changes(x0: float, x1: float, arrive: int, leave: int, detour: Detour | None) -> tuple:
        """Lane changes along a block from lane `arrive` to `leave`: mid-block, or around the detour."""
        if detour is None or (arrive != detour.lane and leave != detour.lane):
            if arrive == leave:
                return ()
            mid = (x0 + x1) / 2
            return ((mid - LANE_CHANGE / 2, mid + LANE_CHANGE / 2, leave),)
        out_at, back_at = detour.x - DETOUR_CLEARANCE - LANE_CHANGE, detour.x + DETOUR_CLEARANCE
        other = 1 - detour.lane  # an obstacle stands only on an avenue (two lanes each way)
        changes = []
        if arrive == detour.lane:
            changes.append((out_at, out_at + LANE_CHANGE, other))
        if leave == detour.lane:
            changes.append((back_at, back_at + LANE_CHANGE, leave))
        return tuple(changes)

    def path(self, drive: Drive, detours: dict[tuple[Node, str], Detour] | None = None
             ) -> tuple[Path, list[tuple[float, str]]]:
        """The drive's path, ending `end_fraction` along its last block, and per junction it turns at: the
        path s of its stop line and the turn."""
        pieces, stops, s = [], [], 0.0
        blocks = self.block_lanes(drive, detours)
        junctions = drive.junctions()
        for k, block in enumerate(blocks):
            x = np.linspace(block.x0, block.x1, max(int(np.ceil((block.x1 - block.x0) / SAMPLE_STEP)), 1) + 1)
            frame = block.curb.frame
            c, si = np.cos(frame.angle), np.sin(frame.angle)
            y = block.y(x)
            points = np.stack([c * x - si * y, si * x + c * y], -1) + np.asarray(frame.origin, float)
            if k == len(blocks) - 1:  # the last block ends part of the way along
                points = points[x <= block.x0 + drive.end_fraction * (block.x1 - block.x0) + 1e-6]
            pieces.append(points)
            s += float(np.linalg.norm(np.diff(points, axis=0), axis=1).sum())
            if k < len(junctions):
                turn = drive.turns[k]
                stops.append((s, turn))
                node, enter, leave = junctions[k]
                name = junction_name(node)
                # a turn has one connector; straight on, lane i's is the i-th (`Junction.add_lanes`)
                lane = self.layout.lane(f"{name}{enter}_in", f"{name}{leave}_out", block.leave if turn == "straight" else 0)
                connector = Path.from_lanes([lane]).points
                pieces.append(connector)
                s += float(np.linalg.norm(np.diff(connector, axis=0), axis=1).sum())
                s += float(np.linalg.norm(connector[0] - points[-1]))  # (0: the connector starts at the line)
        return Path(np.concatenate(pieces)), stops

    def random_drive(self, rng: np.random.Generator, min_length: float, max_length: float = np.inf,
                     start: tuple[Node, str] | None = None, end_fraction: float = 0.6) -> Drive:
        """A drive of about a length drawn from [min_length, max_length] (counted in whole blocks, at least
        `min_length`) that never revisits a junction: a random walk over the grid, restarted where it runs
        into a corner."""
        target = float(rng.uniform(min_length, max_length)) if np.isfinite(max_length) else min_length
        for _ in range(1000):
            if start is None:
                node = self.nodes[int(rng.integers(len(self.nodes)))]
                arms = self.arms_inside(node)
                first = arms[int(rng.integers(len(arms)))]
            else:
                node, first = start
            visited, arm, here, turns = {node}, first, node, []
            length = BLOCK
            while length < target:
                here = neighbour(here, arm)
                visited.add(here)
                options = [t for t in TURNS if _inside(nxt := neighbour(here, leave_arm(OPPOSITE[arm], t)))
                           and nxt not in visited]
                if not options:
                    break
                turn = options[int(rng.integers(len(options)))]
                turns.append(turn)
                arm = leave_arm(OPPOSITE[arm], turn)
                length += BLOCK
            if min_length <= length <= max_length + BLOCK:
                return Drive(node, first, tuple(turns), end_fraction)
        raise RuntimeError(f"no drive of {min_length:.0f}-{max_length:.0f} m found in town {self.seed}")
