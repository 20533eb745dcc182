"""The episode shard: one `.npz` file per episode, written atomically, readable with plain `np.load`.

Why `.npz`: an episode is a few hundred frames and a few MB once decompressed, so a loader worker reads the
whole shard once (one `np.load`, members decompressed on first access) and then serves any frame or clip of
it from memory: that is the random access a clip sampler needs, with no custom reader to maintain and files
any numpy user can open. The writer here differs from `np.savez_compressed` in one way: every zip member
gets a fixed timestamp and the members are written in sorted order, so the same episode always gives the
same bytes, and the sha256 of the file is a content hash the index can compare across runs and machines.

Atomicity: the file is written to `<name>.<pid>.tmp` in the same directory, flushed, fsync'ed and moved over
the final name with `os.replace`; a killed writer leaves at most a `.tmp` file, which `remove_stale_tmp`
deletes and which no reader ever looks at.

Layout (T frames, M = total actor rows of the episode, arrays named as in `Scene` / `Actors`):
    time (T,), ego_position (T, 2), ego_heading (T,), ego_velocity (T, 2), ego_extent (T, 3)
    actor_offsets (T + 1,) int64: actors of frame t are rows actor_offsets[t]:actor_offsets[t + 1]
    actor_<field> (M, ...) for every `Actors` field (id, kind, position, heading, ...)
    roadmap_grid (rows, cols) uint8, roadmap_origin (3,) = (x_min, y_min, resolution)
    meta: the UTF-8 JSON of the episode's metadata as uint8
    + any per-frame arrays (T, ...) the recorder adds (measurements, actions, labels; see `recorder.py`).
"""
from __future__ import annotations

import dataclasses
import hashlib
import io
import json
import os
import zipfile
import zlib
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from dos_envs.plumbing.files import file_sha256
from dos_envs.simulation.scene import Actors, RoadMap, Scene

SHARD_SUFFIX = ".npz"
TMP_SUFFIX = ".tmp"
_ZIP_EPOCH = (1980, 1, 1, 0, 0, 0)
_ACTOR_FIELDS = tuple(f.name for f in dataclasses.fields(Actors))


class ShardError(RuntimeError):
    """A shard that cannot be read (truncated, corrupt, or not a shard); the message names the file."""


def pack_scenes(scenes: Sequence[Scene]) -> dict[str, np.ndarray]:
    """A list of scenes -> the struct-of-arrays layout above (ego arrays per frame, ragged actor rows)."""
    counts = [len(s.actors) for s in scenes]
    out = {
        "time": np.array([s.time for s in scenes], dtype=np.float64),
        "ego_position": np.array([s.ego_position for s in scenes], dtype=np.float64).reshape(-1, 2),
        "ego_heading": np.array([s.ego_heading for s in scenes], dtype=np.float64),
        "ego_velocity": np.array([s.ego_velocity for s in scenes], dtype=np.float64).reshape(-1, 2),
        "ego_extent": np.array([s.ego_extent for s in scenes], dtype=np.float64).reshape(-1, 3),
        "actor_offsets": np.concatenate([[0], np.cumsum(counts)]).astype(np.int64),
    }
    empty = Actors.empty()
    for name in _ACTOR_FIELDS:
        parts = [getattr(s.actors, name) for s in scenes] or [getattr(empty, name)]
        out[f"actor_{name}"] = np.concatenate(parts, axis=0)
    return out


def unpack_scene(arrays: Mapping[str, np.ndarray], t: int) -> Scene:
    """Frame t of a packed episode back as a `Scene`."""
    lo, hi = arrays["actor_offsets"][t], arrays["actor_offsets"][t + 1]
    actors = Actors(**{name: np.asarray(arrays[f"actor_{name}"][lo:hi]) for name in _ACTOR_FIELDS})
    return Scene(
        time=float(arrays["time"][t]),
        ego_position=np.array(arrays["ego_position"][t]),
        ego_heading=float(arrays["ego_heading"][t]),
        ego_velocity=np.array(arrays["ego_velocity"][t]),
        ego_extent=tuple(float(v) for v in arrays["ego_extent"][t]),
        actors=actors,
    )


def pack_roadmap(roadmap: RoadMap) -> dict[str, np.ndarray]:
    return {
        "roadmap_grid": np.asarray(roadmap.grid, dtype=np.uint8),
        "roadmap_origin": np.array([roadmap.x_min, roadmap.y_min, roadmap.resolution], dtype=np.float64),
    }


def unpack_roadmap(arrays: Mapping[str, np.ndarray]) -> RoadMap:
    x_min, y_min, res = (float(v) for v in arrays["roadmap_origin"])
    return RoadMap(np.asarray(arrays["roadmap_grid"]), x_min, y_min, res)


def shard_bytes(arrays: Mapping[str, np.ndarray], meta: Mapping[str, Any]) -> bytes:
    """The bytes of the shard holding `arrays` + `meta`: a function of the content alone (see above)."""
    members = dict(arrays)
    members["meta"] = np.frombuffer(json.dumps(dict(meta), sort_keys=True).encode(), dtype=np.uint8)
    raw = io.BytesIO()
    with zipfile.ZipFile(raw, "w", compression=zipfile.ZIP_DEFLATED, compresslevel=6) as zf:
        for key in sorted(members):
            info = zipfile.ZipInfo(f"{key}.npy", date_time=_ZIP_EPOCH)
            info.compress_type = zipfile.ZIP_DEFLATED
            buf = io.BytesIO()
            np.lib.format.write_array(buf, np.ascontiguousarray(members[key]), allow_pickle=False)
            zf.writestr(info, buf.getvalue())
    return raw.getvalue()


def write_shard(path: str | os.PathLike, arrays: Mapping[str, np.ndarray], meta: Mapping[str, Any]) -> str:
    """Write `arrays` + `meta` to `path` atomically and deterministically; returns the file's sha256."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    data = shard_bytes(arrays, meta)
    tmp = path.with_name(f"{path.name}.{os.getpid()}{TMP_SUFFIX}")
    try:
        with open(tmp, "wb") as raw:
            raw.write(data)
            raw.flush()
            os.fsync(raw.fileno())
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)
    return hashlib.sha256(data).hexdigest()


def verify_shard(path: str | os.PathLike) -> Shard:
    """Read the shard at `path` and check that its bytes are exactly those its content serialises to; raises
    ShardError otherwise. This is as strong as comparing with a stored sha256 (a flipped byte anywhere, in an
    array, the metadata or the zip directory, is found, even where the zip CRCs do not cover it), for a shard
    that has no hash to compare with yet: one written by a collector killed before it indexed the shard."""
    shard = Shard(path)
    if hashlib.sha256(shard_bytes(shard.arrays, shard.meta)).hexdigest() != file_sha256(path):
        raise ShardError(f"corrupt shard {shard.path}: its bytes differ from its content's serialisation")
    return shard


_READ_ERRORS = (zipfile.BadZipFile, zlib.error, EOFError, ValueError, KeyError, OSError, json.JSONDecodeError)


class Shard:
    """One episode read fully into memory: `arrays` (name -> ndarray), `meta`, `scene(t)`, `roadmap`."""

    def __init__(self, path: str | os.PathLike):
        self.path = Path(path)
        try:
            with np.load(self.path, allow_pickle=False) as npz:
                self.arrays = {key: npz[key] for key in npz.files}
            self.meta = json.loads(self.arrays.pop("meta").tobytes().decode())
            self.num_frames = int(self.arrays["time"].shape[0])
        except _READ_ERRORS as e:
            raise ShardError(f"corrupt or truncated shard {self.path}: {type(e).__name__}: {e}") from e

    def __len__(self) -> int:
        return self.num_frames

    def scene(self, t: int) -> Scene:
        return unpack_scene(self.arrays, t)

    @property
    def roadmap(self) -> RoadMap:
        return unpack_roadmap(self.arrays)


def remove_stale_tmp(directory: str | os.PathLike) -> list[Path]:
    """Delete the temporary files killed writers left below `directory`; returns them."""
    stale = sorted(Path(directory).rglob(f"*{TMP_SUFFIX}"))
    for p in stale:
        p.unlink(missing_ok=True)
    return stale
