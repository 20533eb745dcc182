"""DOS-Town's road network: a grid of junctions fixed by a seed, and the paths that drive through it.

The town is `ROWS` x `COLS` junctions, `BLOCK` metres apart, joined by two-lane roads (one lane each way)
with a parking lane along each curb that ends short of the junctions; the arms at the town's border are dead
ends `EDGE` metres long, roads leading out of town. Each junction is signalised (its own fixed-time plan and
offset) or an all-way stop, drawn from the town's seed. Junction (r, c) lies at (c * BLOCK, r * BLOCK): rows
run south to north, columns west to east.

A path through the town is a `Drive`: it leaves junction `start` by arm `first_arm` and turns at each
junction it reaches as `turns` says. Drives never visit a junction twice and never use the dead ends, so
every junction on one has a stop line, a command and a crossing road.
"""
from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from dos_envs.common.layout import (ARMS, CROSSWALK_DEPTH, LEFT_OF, OPPOSITE, RIGHT_OF, SIDEWALK_WIDTH, Junction,
                                    Layout, junction_layout)
from dos_envs.common.geometry import Frame
from dos_envs.common.path import Path
from dos_envs.common.world import TrafficSignal

ROWS, COLS = 4, 5
BLOCK = 180.0  # [m] between junction centres
EDGE = 60.0  # [m] the dead-end arms at the border
LANE_WIDTH = 3.5
PARKING_WIDTH = 2.4  # [m] the parking lanes along every block's curbs
CURB_Y = -(LANE_WIDTH + PARKING_WIDTH / 2)  # a parking lane's centre in its traffic's street frame (Curb)
SIDEWALK_Y = LANE_WIDTH + PARKING_WIDTH + SIDEWALK_WIDTH / 2  # the sidewalks' centres there: at +-SIDEWALK_Y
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

    def junctions(self) -> list[tuple[Node, str, str]]:
        """(junction, arm entered by, arm left by) for each junction the drive turns at."""
        out, node, arm = [], self.start, self.first_arm
        for turn in self.turns:
            node = _neighbour(node, arm)
            enter = OPPOSITE[arm]
            arm = leave_arm(enter, turn)
            out.append((node, enter, arm))
        return out


@dataclass(frozen=True)
class Curb:
    """One parking lane, in the street frame of the traffic beside it (`frame`: x along its direction of
    travel, y to its left, the centre line at y = 0): its centre at y = `y` from x0 to x1. `block` is the
    (junction, arm) that traffic leaves by (None on a dead end's inbound side, which leads into town)."""

    frame: Frame
    y: float
    x0: float
    x1: float
    block: tuple[Node, str] | None


def _neighbour(node: Node, arm: str) -> Node:
    dr, dc = STEP[arm]
    return node[0] + dr, node[1] + dc


def _inside(node: Node) -> bool:
    return 0 <= node[0] < ROWS and 0 <= node[1] < COLS


class Town:
    """One town: its layout (lanes, ground, stop lines, signal poles) and which junctions are signalised.
    Use `Town.get(seed)`: building the ground map takes a moment, and a town never changes."""

    def __init__(self, seed: int):
        self.seed = seed
        rng = np.random.default_rng([0x70E7, seed])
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
        junctions = []
        for node in self.nodes:
            dead = frozenset(arm for arm in ARMS if not _inside(_neighbour(node, arm)))
            lengths = {arm: EDGE if arm in dead else BLOCK / 2 for arm in ARMS}
            junctions.append(Junction(self.centre(node), junction_name(node), lengths, 1, 1,
                                      LANE_WIDTH, dedicated_left=False, dead_ends=dead,
                                      pole_setback=CROSSWALK_DEPTH + 1.0, parking_width=PARKING_WIDTH))
        self.parking_start = junctions[0].parking_start  # [m] from a junction's centre
        self.curbs = self._curbs()
        margin = EDGE + 15.0
        bounds = (-margin, (COLS - 1) * BLOCK + margin, -margin, (ROWS - 1) * BLOCK + margin)
        self.layout: Layout = junction_layout(junctions, bounds)

    @staticmethod
    @lru_cache(maxsize=4)
    def get(seed: int) -> "Town":
        return Town(seed)

    @staticmethod
    def centre(node: Node) -> tuple[float, float]:
        return node[1] * BLOCK, node[0] * BLOCK

    def inbound_frame(self, node: Node, arm: str) -> Frame:
        """The street frame of traffic coming into `node` by `arm` (the junction's centre at x = 0)."""
        return Frame(self.centre(node), ARMS[arm] + np.pi / 2)

    def _curbs(self) -> list[Curb]:
        """Every parking lane: on each block the right curb of each direction, from `parking_start` past one
        junction to `parking_start` before the next (or the dead end's end)."""
        start, out = self.parking_start, []
        for node in self.nodes:
            for arm in ARMS:
                inside = _inside(_neighbour(node, arm))
                out.append(Curb(Frame(self.centre(node), ARMS[arm] - np.pi / 2), CURB_Y, start,
                                BLOCK - start if inside else EDGE, (node, arm)))
                if not inside:
                    out.append(Curb(self.inbound_frame(node, arm), CURB_Y, -EDGE, -start, None))
        return out

    def approaches(self, node: Node) -> list[str]:
        return [junction_name(node) + arm for arm in ARMS]

    @staticmethod
    def arms_inside(node: Node) -> list[str]:
        """The arms of `node` that lead to another junction (not out of town)."""
        return [arm for arm in ARMS if _inside(_neighbour(node, arm))]

    def block_length(self, node: Node, arm: str) -> float:
        """Length of the block that leaves `node` by `arm`, from its box to the next junction's stop line."""
        return sum(self.layout.lane(*ids).length for ids in self.lanes(Drive(node, arm, ()))[:2])

    # -- drives ----------------------------------------------------------------------------------------
    def lanes(self, drive: Drive) -> list[tuple[str, str, int]]:
        """The highway-env lane ids a drive follows, from the start of its first block to the end of its last."""
        out = []
        node, arm = drive.start, drive.first_arm
        for next_node, enter, leave in drive.junctions() + [(None, None, None)]:
            name = junction_name(node)
            out.append((f"{name}{arm}_out", f"{name}{arm}_far", 0))  # the first half of the block
            ahead = _neighbour(node, arm)
            ahead_name, ahead_arm = junction_name(ahead), OPPOSITE[arm]
            out.append((f"{ahead_name}{ahead_arm}_far", f"{ahead_name}{ahead_arm}_in", 0))  # the second half
            if next_node is None:
                break
            out.append((f"{ahead_name}{enter}_in", f"{ahead_name}{leave}_out", 0))  # through the junction
            node, arm = next_node, leave
        return out

    def path(self, drive: Drive) -> tuple[Path, list[tuple[float, str]]]:
        """The drive's path, ending `end_fraction` along its last block, and per junction it turns at: the
        path s of its stop line and the turn."""
        ids = self.lanes(drive)
        path = self.layout.path(*ids)
        stops, s = [], 0.0
        turns = iter(drive.turns)
        for start, end, index in ids:
            s += self.layout.lane(start, end, index).length
            if end.endswith("_in"):  # an inbound lane ends at the stop line
                turn = next(turns, None)
                if turn is not None:
                    stops.append((s, turn))
        last = self.layout.lane(*ids[-1]).length + self.layout.lane(*ids[-2]).length
        keep = path.s <= path.length - (1.0 - drive.end_fraction) * last
        return Path(path.points[keep]), stops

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
                here = _neighbour(here, arm)
                visited.add(here)
                options = [t for t in TURNS if _inside(nxt := _neighbour(here, leave_arm(OPPOSITE[arm], t)))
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
