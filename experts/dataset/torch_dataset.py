"""`ClipDataset`: clips of consecutive frames for ReasonNet's temporal module, with every label and sensor.

A clip is `clip_len` consecutive frames of one episode (a trainer takes its length from the model: memory
burn-in plus supervised frames; see `reasonnet_agent/data.py`). Each item is a dict of tensors
with a leading time axis (clip_len, ...): every per-frame array of the shard (measurements, actions, labels,
`label_clean`, the ego pose) plus, when a `render` callable is given, the sensors it returns for each frame
from the stored scene and the episode's road map (`render(scene, roadmap) -> dict[str, ndarray]`, e.g.
`SensorRenderer(config)` around `dos_envs.sensors.SensorSuite`). With `past=(k, render)` each frame also
gets what that renderer returns for frame t - k under `<key>_past` keys (zeros before the episode's first
frame, as a streaming agent has no earlier sweep then). Also `episode` (index position), `start` (first
frame) and `present` ((clip_len,) bool). With `lead` > 0 clips also start up to `lead` frames before the
episode (a memory's burn-in before its first frames): those frames repeat frame 0 and are not `present`.
With `label_frames` > 0 the dense labels (the BEV maps and occupancies, `DENSE_LABELS`) hold only the clip's last
`label_frames` frames: a memory's burn-in is not supervised, and those labels are most of a clip's bytes (about
210 KB a frame, against 2 KB for everything else), which the loader workers copy to the trainer.

Each loader worker keeps its last `cache_shards` episodes in memory; a shard that cannot be read raises
`ShardError` naming the file (and with `verify=True` a shard whose sha256 differs from the index does too).
"""
from __future__ import annotations

import os
from collections import OrderedDict
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch.utils.data import Dataset

from dos_envs.plumbing.files import file_sha256
from dos_envs.simulation.scene import RoadMap, Scene
from experts.dataset.index import read_index
from experts.dataset.shard import Shard, ShardError

# Per-episode arrays that are not per-frame values (the packed actors and the road map).
DENSE_LABELS = ("bev_map", "occupancy", "occupancy_hidden", "bev_map_visible")  # (T, C, 50, 50) each
_EPISODE_KEYS = ("actor_offsets", "roadmap_grid", "roadmap_origin")
Renderer = Callable[[Scene, RoadMap], Mapping[str, np.ndarray]]


class SensorRenderer:
    """Picklable `render` callable around the sensor suite; builds it lazily once per loader worker."""

    def __init__(self, config: Mapping[str, Any] | None = None):
        self.config = dict(config or {})
        self._suite = None

    def __call__(self, scene: Scene, roadmap: RoadMap) -> Mapping[str, np.ndarray]:
        if self._suite is None:
            from dos_envs.sensors import SensorSuite

            self._suite = SensorSuite(self.config)
        return self._suite.observe(scene, roadmap)

    def __getstate__(self):
        return {"config": self.config, "_suite": None}


def clip_frames(start: int, clip_len: int) -> np.ndarray:
    """The episode frames a clip starting at `start` reads: frame 0 for the frames before the episode."""
    return np.maximum(np.arange(start, start + clip_len), 0)


class ClipDataset(Dataset):
    """Clips of `clip_len` frames every `stride` frames from the episodes of a collected dataset root
    (those of `scenarios`, and those `select(index_entry)` accepts)."""

    def __init__(self, root: str | os.PathLike, clip_len: int, stride: int = 1,
                 render: Renderer | None = None, scenarios: Sequence[str] | None = None,
                 cache_shards: int = 4, verify: bool = False, select: Callable[[dict], bool] | None = None,
                 past: tuple[int, Renderer] | None = None, lead: int = 0, label_frames: int = 0):
        self.root = Path(root)
        self.clip_len, self.render, self.cache_shards, self.verify = clip_len, render, cache_shards, verify
        if past is not None and past[0] < 1:
            raise ValueError(f"past frames must be >= 1, got {past[0]}")
        self.past = past
        self.entries = [e for e in read_index(self.root) if (scenarios is None or e["scenario"] in scenarios)
                        and (select is None or select(e))]
        if not 0 <= lead < clip_len:
            raise ValueError(f"lead must be in [0, clip_len={clip_len}), got {lead}")
        if not 0 <= label_frames <= clip_len:
            raise ValueError(f"label_frames must be in [0, clip_len={clip_len}], got {label_frames}")
        self.label_frames = label_frames
        starts = [(i, s) for i, e in enumerate(self.entries) for s in range(-lead, e["frames"] - clip_len + 1, stride)]
        self.clips = np.array(starts, dtype=np.int64).reshape(-1, 2)
        self._cache: OrderedDict[int, Shard] = OrderedDict()

    def __len__(self) -> int:
        return len(self.clips)

    def shard(self, episode: int) -> Shard:
        """The loaded shard of index entry `episode` (LRU-cached per worker)."""
        if episode in self._cache:
            self._cache.move_to_end(episode)
            return self._cache[episode]
        entry = self.entries[episode]
        path = self.root / entry["path"]
        if self.verify and file_sha256(path) != entry["sha256"]:
            raise ShardError(f"shard {path} does not match the sha256 in {self.root / 'index.jsonl'}")
        shard = Shard(path)
        if shard.num_frames != entry["frames"]:
            raise ShardError(f"shard {path} has {shard.num_frames} frames, the index says {entry['frames']}")
        self._cache[episode] = shard
        while len(self._cache) > self.cache_shards:
            self._cache.popitem(last=False)
        return shard

    def __getitem__(self, i: int) -> dict[str, Any]:
        episode, start = (int(v) for v in self.clips[i])
        shard = self.shard(episode)
        frames = clip_frames(start, self.clip_len)
        labelled = frames[-self.label_frames:] if self.label_frames else frames
        item = {k: torch.from_numpy(v[labelled if k in DENSE_LABELS else frames]) for k, v in shard.arrays.items()
                if k not in _EPISODE_KEYS and not k.startswith("actor_")}
        roadmap = shard.roadmap if self.render is not None or self.past is not None else None
        if self.render is not None:
            views = [self.render(shard.scene(t), roadmap) for t in frames]
            item.update({k: torch.from_numpy(np.stack([v[k] for v in views])) for k in views[0]})
        if self.past is not None:
            lag, render = self.past
            views = [render(shard.scene(max(t - lag, 0)), roadmap) for t in frames]
            for k in views[0]:
                x = np.stack([v[k] for v in views])
                x[: max(lag - start, 0)] = 0  # frames with no frame lag steps before them
                item[f"{k}_past"] = torch.from_numpy(x)
        item["episode"], item["start"] = episode, start
        item["present"] = torch.arange(start, start + self.clip_len) >= 0
        return item

    def __getstate__(self):  # loader workers start with an empty cache
        return {**self.__dict__, "_cache": OrderedDict()}
