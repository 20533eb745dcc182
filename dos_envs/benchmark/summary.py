"""The paper's table from episode records: per scenario and over all, each metric as mean ± std over repeats.

Per repeat, over that repeat's finished episodes: DS, RC, IS are means over routes (both members of every
counterfactual pair), CR (collisions), Red (red-light infractions) and Blocked (blocked episodes) are counts
per km driven. SR is pair scoring (design §3, "Twins"): the % of scenes whose every recorded member succeeded,
the case and its hazard-free twin; SR_hazard and SR_twin are each member's own SR. The LB1.0 columns score the
hazard members alone, as the paper does. The std is the population std over repeats (ddof=0), so a single
repeat reads ± 0. Error records are left out.
"""
from __future__ import annotations

import csv
import io
import math
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from dos_envs.benchmark.records import atomic_path, write_json

Metrics = dict[str, Any]

COLLISION_KEYS = ("collisions_pedestrian", "collisions_vehicle", "collisions_layout")


def per_km(count: float, metres: float) -> float:
    """`count` per km driven; NaN when nothing was driven and nothing counted, inf when something was."""
    if metres > 0:
        return count / (metres / 1000.0)
    return math.inf if count else math.nan


def _mean(values: list[float]) -> float:
    return float(np.mean(values))


def _distance(episodes: list[Metrics]) -> float:
    return sum(m["distance_m"] for m in episodes)


def _success_rate(episodes: list[Metrics], key: str = "success") -> float:
    return 100.0 * _mean([float(bool(m[key])) for m in episodes]) if episodes else math.nan


def _members(episodes: list[Metrics], twin: bool) -> list[Metrics]:
    return [m for m in episodes if bool(m.get("twin", False)) == twin]


def pair_success_rate(episodes: list[Metrics]) -> float:
    """The % of scenes (a case, or a procedural variant's seed) all of whose recorded members succeeded: a
    case whose hazard the agent survives counts only if it also drives the twin without the hazard, where
    blanket caution is not excused, and the other way round."""
    scenes: dict[tuple, bool] = {}
    for m in episodes:
        scenes[m["scene"]] = scenes.get(m["scene"], True) and bool(m["success"])
    return 100.0 * _mean([float(ok) for ok in scenes.values()]) if scenes else math.nan


@dataclass(frozen=True)
class Column:
    """A table column: how to score one repeat's episodes, and how many decimals to print."""

    name: str
    score: Callable[[list[Metrics]], float]
    decimals: int


COLUMNS: tuple[Column, ...] = (
    Column("DS", lambda eps: _mean([m["driving_score"] for m in eps]), 1),
    Column("RC", lambda eps: _mean([m["route_completion"] for m in eps]), 1),
    Column("IS", lambda eps: _mean([m["infraction_score"] for m in eps]), 2),
    Column("CR", lambda eps: per_km(sum(m[k] for m in eps for k in COLLISION_KEYS), _distance(eps)), 2),
    Column("Red", lambda eps: per_km(sum(m["red_light"] for m in eps), _distance(eps)), 2),
    Column("Blocked", lambda eps: per_km(sum(bool(m["blocked"]) for m in eps), _distance(eps)), 2),
    Column("SR", pair_success_rate, 1),
    Column("SR_hazard", lambda eps: _success_rate(_members(eps, twin=False)), 1),
    Column("SR_twin", lambda eps: _success_rate(_members(eps, twin=True)), 1),
    # the hazard members under CARLA leaderboard 1.0's rules (no minimum-speed rule), as the paper reports
    Column("DS_LB1", lambda eps: _mean([m["driving_score_lb1"] for m in _members(eps, twin=False)] or [math.nan]), 1),
    Column("SR_LB1", lambda eps: _success_rate(_members(eps, twin=False), "success_lb1"), 1),
)


@dataclass(frozen=True)
class Stat:
    mean: float
    std: float
    per_repeat: list[float]


@dataclass(frozen=True)
class Row:
    """One table row: a scenario (or "all") with each column's statistic over repeats."""

    label: str
    scenario: str
    episodes: int
    stats: dict[str, Stat]


def table_row(label: str, scenario: str, records: list[dict[str, Any]]) -> Row:
    """The row of the finished episodes among `records`, grouped by repeat."""
    by_repeat: dict[int, list[Metrics]] = {}
    for record in records:
        if record.get("error") is None:  # a pair's members share their scene (a case, or a variant's seed)
            scene = (record.get("scenario"), record.get("case"), record.get("seed"))
            by_repeat.setdefault(record["repeat"], []).append({**record["metrics"], "scene": scene})
    stats = {}
    for column in COLUMNS:
        values = [column.score(by_repeat[repeat]) for repeat in sorted(by_repeat)]
        values = [v for v in values if not math.isnan(v)]
        if values:
            stats[column.name] = Stat(float(np.mean(values)), float(np.std(values)), values)
        else:
            stats[column.name] = Stat(math.nan, math.nan, [])
    return Row(label, scenario, sum(len(episodes) for episodes in by_repeat.values()), stats)


@dataclass
class Summary:
    """What a run produced: the table rows, the errored episodes, and where everything was written."""

    agent: str
    privileged: bool
    rows: list[Row]
    errors: list[dict[str, Any]]  # scenario, case, repeat, record path, last line of the error
    out_dir: Path
    ran: int = 0  # episodes run by this call
    skipped: int = 0  # episodes kept from an earlier run
    spec: dict[str, Any] = field(default_factory=dict)

    def table(self) -> str:
        """The table as aligned text: one row per scenario and "all", plus the privileged column."""
        header = ["Scenario", *(column.name for column in COLUMNS), "Privileged"]
        privileged = "yes" if self.privileged else "no"
        lines = [header] + [
            [row.label, *(_format_stat(row.stats[c.name], c.decimals) for c in COLUMNS), privileged]
            for row in self.rows
        ]
        widths = [max(len(line[i]) for line in lines) for i in range(len(header))]
        text = ["  ".join(cell.ljust(width) for cell, width in zip(line, widths)).rstrip() for line in lines]
        text.insert(1, "  ".join("-" * width for width in widths))
        return "\n".join(text)

    def csv(self) -> str:
        """One CSV row per table row: episodes, then each column's mean and std."""
        buffer = io.StringIO()
        writer = csv.writer(buffer, lineterminator="\n")
        stat_names = [f"{c.name}_{part}" for c in COLUMNS for part in ("mean", "std")]
        writer.writerow(["scenario", "label", "agent", "privileged", "episodes", *stat_names])
        for row in self.rows:
            stats = [value for c in COLUMNS for value in (row.stats[c.name].mean, row.stats[c.name].std)]
            writer.writerow([row.scenario, row.label, self.agent, self.privileged, row.episodes, *stats])
        return buffer.getvalue()

    def write(self) -> None:
        """Write `summary.csv` and `summary.json` into the output folder."""
        with atomic_path(self.out_dir / "summary.csv") as tmp:
            tmp.write_text(self.csv())
        # NaN/inf are not JSON: they are written as null.
        write_json(self.out_dir / "summary.json", _finite_or_none({**asdict(self), "out_dir": str(self.out_dir)}))


def _format_stat(stat: Stat, decimals: int) -> str:
    if math.isnan(stat.mean):
        return "-"
    return f"{stat.mean:.{decimals}f} ± {stat.std:.{decimals}f}"


def _finite_or_none(value: Any) -> Any:
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, dict):
        return {key: _finite_or_none(item) for key, item in value.items()}
    if isinstance(value, (list, tuple)):
        return [_finite_or_none(item) for item in value]
    return value
