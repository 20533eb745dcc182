"""`dos-collect stats --out data/`: frames per scenario and source, command and light-state balance, noise and
clean-label fractions, bytes per frame. Reads the index only (no shard is opened)."""
from __future__ import annotations

from collections import Counter
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from typing import Any

from dos_envs.simulation.scene import LightState
from dos_envs.contract import COMMANDS as COMMAND_NAMES
from dos_envs.plumbing.cli import option

COMMANDS = dict(enumerate(COMMAND_NAMES))


@dataclass
class StatsArgs:
    """Print the statistics of a collected dataset (its index only)."""

    out: str = option("data", "dataset root")


def dataset_stats(entries: Iterable[Mapping[str, Any]]) -> dict[str, Any]:
    """Sums over index entries: episodes, frames, bytes, per-scenario/source frames, histograms."""
    entries = list(entries)
    frames = Counter()
    commands, lights = Counter(), Counter()
    for e in entries:
        frames[(e["scenario"], e["source"])] += e["frames"]
        commands.update({int(k): v for k, v in e["commands"].items()})
        lights.update({int(k): v for k, v in e["light_states"].items()})
    total = sum(e["frames"] for e in entries)
    nbytes = sum(e["bytes"] for e in entries)
    return {
        "episodes": len(entries),
        "frames": total,
        "bytes": nbytes,
        "bytes_per_frame": nbytes / max(total, 1),
        "frames_by_scenario": dict(sorted(frames.items())),
        "commands": dict(sorted(commands.items())),
        "light_states": dict(sorted(lights.items())),
        "noise_frames": sum(e["noise_frames"] for e in entries),
        "clean_frames": sum(e["clean_frames"] for e in entries),
    }


def format_stats(stats: Mapping[str, Any]) -> str:
    total = max(stats["frames"], 1)

    def share(counts: Mapping[int, int], names: Mapping[int, str]) -> str:
        return ", ".join(f"{names.get(k, k)} {100 * v / total:.1f}%" for k, v in counts.items())

    lines = [f"episodes {stats['episodes']}, frames {stats['frames']}, {stats['bytes'] / 2**20:.1f} MiB, "
             f"{stats['bytes_per_frame'] / 1024:.1f} KiB/frame"]
    lines += [f"  {scenario:<18} {source:<10} {n:>9} frames" for (scenario, source), n in
              stats["frames_by_scenario"].items()]
    lines.append("commands:     " + share(stats["commands"], COMMANDS))
    lines.append("light states: " + share(stats["light_states"], {s.value: s.name.lower() for s in LightState}))
    lines.append(f"noise frames {100 * stats['noise_frames'] / total:.1f}%, "
                 f"clean waypoint labels {100 * stats['clean_frames'] / total:.1f}%")
    return "\n".join(lines)
