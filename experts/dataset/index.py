"""The dataset index: `<root>/index.jsonl`, one JSON object per episode shard, sorted by episode name.

An entry: name, scenario, source ("procedural" | "case"), number, repeat, case, seed, frames, bytes, sha256
(of the shard file, which the writer makes deterministic), path (relative to the root), and the per-episode
histograms the `stats` command sums: commands, light_states, noise_frames, clean_frames.

While a collection runs, the collector appends one line per finished shard; the shards on disk are the
truth, so `reconcile` (run when a collection starts and when it ends) drops lines whose shard is missing,
tolerates a torn last line, adds the shards that were written but not yet indexed when the collector was
killed, and rewrites the file sorted and atomically: an interrupted and an uninterrupted run of the same
command end with identical index files.

Resuming trusts no shard it has not checked: with `verify` (when a collection starts), an indexed shard
must hash to its entry's sha256, and a shard not yet indexed must be exactly the bytes its content
serialises to (`verify_shard`); a shard that fails (a flipped byte, truncated, empty) is deleted, so the
collection writes it again. Sizes alone missed flipped bytes, and an unreadable shard stopped the resume.
Lines of one episode repeated in the index (e.g. by hand) count once: `read_index` keeps the last.
"""
from __future__ import annotations

import json
import os
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any

import numpy as np

from dos_envs.plumbing.files import file_sha256
from experts.dataset.shard import SHARD_SUFFIX, Shard, ShardError, verify_shard

INDEX_NAME = "index.jsonl"
SHARD_DIR = "shards"
META_KEYS = ("name", "scenario", "source", "number", "repeat", "case", "seed")


def summarize(meta: Mapping[str, Any], arrays: Mapping[str, np.ndarray], relpath: str, sha256: str,
              nbytes: int) -> dict[str, Any]:
    """The index entry of one shard from its metadata and arrays."""

    def histogram(values: np.ndarray) -> dict[str, int]:
        keys, counts = np.unique(values, return_counts=True)
        return {str(int(k)): int(c) for k, c in zip(keys, counts)}

    return {
        **{k: meta[k] for k in META_KEYS},
        "frames": int(arrays["time"].shape[0]),
        "bytes": int(nbytes),
        "sha256": sha256,
        "path": relpath,
        "commands": histogram(arrays["command"]),
        "light_states": histogram(arrays["light_state"]),
        "noise_frames": int(np.count_nonzero(arrays["noise_active"])),
        "clean_frames": int(np.count_nonzero(arrays["label_clean"])),
    }


def entry_from_shard(root: Path, path: Path, shard: Shard | None = None) -> dict[str, Any]:
    shard = Shard(path) if shard is None else shard
    return summarize(shard.meta, shard.arrays, path.relative_to(root).as_posix(), file_sha256(path),
                     path.stat().st_size)


def read_index(root: str | os.PathLike, tolerant: bool = False) -> list[dict[str, Any]]:
    """The entries of `<root>/index.jsonl`, one per episode name (the last line of a repeated name wins);
    with `tolerant`, unparsable lines (a torn append) are skipped."""
    path = Path(root) / INDEX_NAME
    if not path.exists():
        if tolerant:
            return []
        raise FileNotFoundError(f"no dataset index at {path} (collect a dataset with dos-collect first)")
    entries: dict[Any, dict[str, Any]] = {}
    for lineno, line in enumerate(path.read_text().splitlines(), 1):
        try:
            entry = json.loads(line)
        except json.JSONDecodeError:
            entry = None
        if not isinstance(entry, dict) or "name" not in entry:
            if tolerant:
                continue
            raise ValueError(f"{path}:{lineno}: not an index entry (a JSON object with a name)")
        entries.pop(entry["name"], None)  # a repeated name moves to where its last line is
        entries[entry["name"]] = entry
    return list(entries.values())


def append_entry(root: str | os.PathLike, entry: Mapping[str, Any]) -> None:
    with open(Path(root) / INDEX_NAME, "a") as f:
        f.write(json.dumps(dict(entry), sort_keys=True) + "\n")
        f.flush()
        os.fsync(f.fileno())


def write_index(root: str | os.PathLike, entries: Iterable[Mapping[str, Any]]) -> None:
    """Replace the index atomically with `entries` sorted by name."""
    path = Path(root) / INDEX_NAME
    tmp = path.with_name(f"{INDEX_NAME}.{os.getpid()}.tmp")
    lines = [json.dumps(dict(e), sort_keys=True) + "\n" for e in sorted(entries, key=lambda e: e["name"])]
    tmp.write_text("".join(lines))
    os.replace(tmp, path)


def reconcile(root: str | os.PathLike, verify: bool = True) -> dict[str, dict[str, Any]]:
    """Make the index agree with the shards on disk (see module docstring); returns name -> entry.

    With `verify`, every shard is checked (hashed; unindexed ones also re-serialised) and the corrupt ones
    deleted; without, an indexed shard of the indexed size is trusted (for the end of a collection, whose
    new shards were hashed as they were written)."""
    root = Path(root)
    on_disk = {p.relative_to(root).as_posix(): p for p in (root / SHARD_DIR).rglob(f"*{SHARD_SUFFIX}")}
    entries = {}
    for e in read_index(root, tolerant=True):
        p = on_disk.get(e.get("path", ""))
        if p is not None and p.stat().st_size == e.get("bytes") and (not verify or file_sha256(p) == e.get("sha256")):
            entries[e["path"]] = e
    for rel, p in on_disk.items():
        if rel not in entries:
            try:
                entries[rel] = entry_from_shard(root, p, verify_shard(p) if verify else None)
            except ShardError:
                p.unlink()  # corrupt, truncated or empty: the collection writes it again
    write_index(root, entries.values())
    return {e["name"]: e for e in entries.values()}
