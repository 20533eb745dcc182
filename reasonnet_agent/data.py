"""From a collected dataset (`dos-collect`) to the model: the batch adapter, the validation split, the
episode-blocked sampler, image augmentation and the stage-2 perception-feature cache.

- `to_model(batch, burn_in)` is the one function from a `ClipDataset` batch (+ rendered sensors) to the
  model's observations and the `Targets` of the supervised frames.
- The split keeps every `val_every`-th procedural episode (by its number, hence by its seed) for
  validation; the train-case episodes are always training data and the eval cases are never collected.
- `EpisodeBlockSampler` shuffles clips within blocks of a few episodes, so a loader worker decodes each
  shard once per epoch instead of once per clip; batches are global and each rank takes its slice.
- Stage 2 freezes perception (eval mode, no augmentation), so its output per frame is a pure function of
  the frame: `build_feature_cache` computes it once and `FeatureClips` serves it with the labels.
"""
from __future__ import annotations

import dataclasses
import hashlib
import importlib
import json
import math
import os
from collections.abc import Callable, Iterator, Mapping
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch.utils.data import DataLoader, Dataset, Sampler

from dos_envs.contract import CAMERA_NAMES
from dos_envs.plumbing.files import file_sha256
from dos_envs.simulation.scene import LightState
from experts.dataset.index import INDEX_NAME, read_index
from experts.dataset.torch_dataset import ClipDataset, SensorRenderer, clip_frames

from .losses import Targets
from .model.perception import PerceptionFeatures

SENSOR_KEYS = (*CAMERA_NAMES, "lidar", "lidar_mask", "lidar_past", "lidar_mask_past")
FEATURE_FIELDS = tuple(f.name for f in dataclasses.fields(PerceptionFeatures))  # a cache holds those the model has


class DatasetError(ValueError):
    """A dataset the trainer cannot use; the message names the path and the problem."""


def dataset_identity(root: str | os.PathLike) -> dict[str, Any]:
    """What a checkpoint records of its training data: the root, the hash of its index (which holds
    every shard's sha256) and its collection settings. Raises DatasetError for a missing or empty root
    and for a shard that is missing or does not match its hash."""
    root = Path(root)
    index = root / INDEX_NAME
    if not root.is_dir():
        raise DatasetError(f"dataset {root} does not exist (collect one with dos-collect --out {root})")
    if not index.is_file():
        raise DatasetError(f"{root} is not a dataset: no {INDEX_NAME} (collect one with dos-collect --out {root})")
    try:
        entries = read_index(root)
    except ValueError as e:
        raise DatasetError(f"dataset {root}: {e}") from None
    if not entries:
        raise DatasetError(f"dataset {root} is empty: its {INDEX_NAME} lists no episode")
    for e in entries:  # a corrupt shard is named now, not deep inside a loader worker mid-epoch
        shard = root / e["path"]
        if not shard.is_file():
            raise DatasetError(f"dataset {root}: shard {shard} listed in {INDEX_NAME} is missing")
        if file_sha256(shard) != e["sha256"]:
            raise DatasetError(f"dataset {root}: shard {shard} is corrupt (its sha256 differs from {INDEX_NAME}); "
                               f"rerun the dos-collect command to re-collect it")
    settings_path = root / "dataset.json"
    settings = json.loads(settings_path.read_text()) if settings_path.is_file() else {}
    return {"root": str(root), "index_sha256": hashlib.sha256(index.read_bytes()).hexdigest(),
            "episodes": len(entries), "frames": sum(e["frames"] for e in entries), "settings": settings}


def demonstrator_rig_differences(settings: Mapping[str, Any], sensors: Mapping[str, Any]) -> list[str]:
    """The dotted sensor keys (`enabled` aside) where the rig that decided what a dataset's demonstrator saw
    (its collection's env config, over the demonstrator's own) differs from `sensors`, the rig the model trains
    on: a non-privileged demonstrator that sees through another rig reacts to what the model cannot see."""
    if "expert" not in settings:
        return []
    from dos_envs.envs.base import resolve_env_config  # noqa: PLC0415

    module, _, name = settings["expert"].partition(":")
    expert = getattr(importlib.import_module(module), name)
    if getattr(expert, "privileged", True):
        return []
    seen = resolve_env_config({**getattr(expert, "env_config", {}), **json.loads(settings.get("env_config", "{}"))})["sensors"]
    return [f"{name}.{key}" for name, fields in sorted(seen.items()) for key, value in sorted(fields.items())
            if key != "enabled" and sensors[name][key] != value]


def is_validation(entry: Mapping[str, Any], val_every: int) -> bool:
    return val_every > 0 and entry["source"] == "procedural" and entry["number"] % val_every == 0


def past_sweep(sensors: Mapping[str, Any], frames: int) -> tuple[int, SensorRenderer] | None:
    """`ClipDataset`'s `past`: the LiDAR sweep `frames` frames before each frame (cameras off: they would
    be rendered for nothing); None when `frames` is 0 (the model's `lidar_past_frames` off)."""
    if frames == 0:
        return None
    lidar_only = {name: {**sensors[name], "enabled": name == "lidar"} for name in sensors}
    return frames, SensorRenderer(lidar_only)


def clip_dataset(root: str | os.PathLike, split: str, val_every: int, clip_len: int, stride: int,
                 sensors: Mapping[str, Any] | None, past_frames: int = 0, lead: int = 0, label_frames: int = 0) -> ClipDataset:
    """The train or val clips of `root`; `sensors` (a sensor config) re-renders the cameras and LiDAR, and
    with `past_frames` the LiDAR sweep that many frames before each frame too (`past_sweep`); with `lead`,
    clips start up to that many frames before their episode, and with `label_frames` only their last that many
    frames carry the dense labels (`ClipDataset`)."""
    if split not in ("train", "val"):
        raise ValueError(f"split must be 'train' or 'val', got {split!r}")
    render = None if sensors is None else SensorRenderer(dict(sensors))
    past = None if sensors is None else past_sweep(sensors, past_frames)
    ds = ClipDataset(root, clip_len=clip_len, stride=stride, render=render, cache_shards=EpisodeBlockSampler.BLOCK + 1,
                     select=lambda e: is_validation(e, val_every) == (split == "val"), past=past, lead=lead,
                     label_frames=label_frames)
    if len(ds) == 0:
        raise DatasetError(f"dataset {root} has no {split} clips of {clip_len} frames "
                           f"({len(ds.entries)} {split} episodes; val_every={val_every})")
    return ds


REST_SPEED = 0.5  # [m/s] slower than this, a frame counts as "at rest" for `balance_lights_at_rest`


def balance_lights_at_rest(ds: ClipDataset, max_repeat: int = 4) -> None:
    """Re-weight stage 1's single-frame clips so that at rest the ego's own speed does not tell the light.

    The demonstrator stands at a red line for seconds and leaves within half a second of the green: in the
    CPU dataset, 1,933 frames at rest under red and 243 under green, and none moving under red. A light head that
    reads the speed token learns "at rest: red" and never sees a green at the line. Here the at-rest frames of
    every light state but the commonest are all taken (not only those `ds` already holds) and repeated, at
    most `max_repeat` times, until they are as many as the commonest state's at-rest clips in `ds`.
    Changes `ds.clips` in place (the repeats sit in their own episodes, so the episode-blocked sampler still
    decodes each shard once per block)."""
    held = set(map(tuple, ds.clips.tolist()))
    rest_lights: dict[int, list[tuple[int, int]]] = {}
    for episode in range(len(ds.entries)):
        arrays = ds.shard(episode).arrays
        for t in np.flatnonzero((arrays["speed"] < REST_SPEED) & (arrays["light_state"] != LightState.NONE)):
            rest_lights.setdefault(int(arrays["light_state"][t]), []).append((episode, int(t)))
    in_ds = {state: sum(c in held for c in clips) for state, clips in rest_lights.items()}
    target = max(in_ds.values(), default=0)
    extra = []
    for state, clips in rest_lights.items():
        if in_ds[state] < target:
            repeat = min(max_repeat, math.ceil(target / len(clips)))
            new = [c for c in clips if c not in held] + clips * (repeat - 1)  # repeats round by round
            extra.extend(new[: target - in_ds[state]])
    if extra:
        ds.clips = np.concatenate([ds.clips, np.array(extra, dtype=np.int64).reshape(-1, 2)])


def to_model(batch: Mapping[str, Any], burn_in: int = 0, bev_label: str = "bev_map") -> tuple[dict[str, torch.Tensor], Targets]:
    """A ClipDataset batch (B, T, ...) -> (observations (B, T, ...), Targets of frames burn_in..T-1).

    The dataset stores speed as (B, T); the model's observation is (B, T, 1) like the env's, and its ego pose
    (B, T, 3) is the stored ego position and heading. Waypoint targets count only where the frame's future was
    driven without injected noise (`label_clean`) and the step lies inside the episode (`future_valid`). The BEV-map
    target is the batch's `bev_label` array (`TrainConfig.bev_label`)."""
    if bev_label not in batch:
        raise DatasetError(f"the dataset has no {bev_label!r} label (bev_map_visible: collected with visibility, format 3)")
    obs = {k: batch[k] for k in SENSOR_KEYS if k in batch}
    obs.update(speed=batch["speed"][..., None], command=batch["command"], target_point=batch["target_point"],
               ego_pose=torch.cat([batch["ego_position"], batch["ego_heading"][..., None]], dim=-1).float())
    n = batch["speed"].shape[1] - burn_in  # supervised frames: the last n of each label (a clip's dense labels may hold only those)
    if batch[bev_label].shape[1] < n:
        raise ValueError(f"the batch's labels hold {batch[bev_label].shape[1]} frames; burn_in={burn_in} supervises {n}")

    def label(key: str) -> torch.Tensor:
        return batch[key][:, -n:]

    valid = label("future_valid").bool()
    targets = Targets(
        waypoints=label("waypoints").float(),
        waypoint_valid=valid & label("label_clean")[..., None].bool(),
        bev_map=label(bev_label).float(),
        occupancy=label("occupancy").float(),
        future_valid=valid,
        light_state=label("light_state").long(),
        stop_sign=label("stop_sign").long(),
        occupancy_hidden=label("occupancy_hidden").bool() if "occupancy_hidden" in batch else None,
    )
    return obs, targets


class EpisodeBlockSampler(Sampler[list[int]]):
    """Batches of clip indices for one rank: per epoch, episodes are shuffled, grouped in blocks of
    BLOCK episodes, and the clips of each block shuffled; the order is cut into global batches of
    `batch_size` (the tail is dropped) and rank r takes slice r of each. Deterministic in (seed, epoch);
    `start` skips the batches an interrupted epoch already trained on."""

    BLOCK = 4

    def __init__(self, clip_episodes: np.ndarray, batch_size: int, seed: int, rank: int = 0, world: int = 1,
                 shuffle: bool = True):
        if batch_size % world:
            raise ValueError(f"batch_size {batch_size} must be divisible by the {world} data-parallel ranks")
        self.clip_episodes, self.batch_size, self.seed = np.asarray(clip_episodes), batch_size, seed
        self.rank, self.world, self.shuffle = rank, world, shuffle
        self.epoch, self.start = 0, 0

    def order(self) -> np.ndarray:
        if not self.shuffle:
            return np.arange(len(self.clip_episodes))
        rng = np.random.default_rng([self.seed, self.epoch])
        episodes = rng.permutation(np.unique(self.clip_episodes))
        parts = []
        for i in range(0, len(episodes), self.BLOCK):
            clips = np.flatnonzero(np.isin(self.clip_episodes, episodes[i : i + self.BLOCK]))
            parts.append(rng.permutation(clips))
        return np.concatenate(parts)

    def batches_per_epoch(self) -> int:
        return len(self.clip_episodes) // self.batch_size if self.shuffle else math.ceil(len(self.clip_episodes) / self.batch_size)

    def __len__(self) -> int:
        return self.batches_per_epoch() - self.start

    def __iter__(self) -> Iterator[list[int]]:
        order, per_rank = self.order(), self.batch_size // self.world
        for b in range(self.start, self.batches_per_epoch()):
            batch = order[b * self.batch_size : (b + 1) * self.batch_size]
            yield batch[self.rank * per_rank : (self.rank + 1) * per_rank].tolist() if self.shuffle else batch.tolist()


def augment_images(obs: dict[str, torch.Tensor], generator: torch.Generator) -> dict[str, torch.Tensor]:
    """The appendix's image augmentation: random scaling 0.9-1.1 (zoom about the centre, same size out)
    and colour jitter (brightness, contrast, saturation 0.8-1.2), per image. uint8 in, uint8 out."""
    out = dict(obs)
    for name in CAMERA_NAMES:
        if name not in obs:
            continue
        x = obs[name]
        shape = x.shape
        img = x.reshape(-1, *shape[-3:]).permute(0, 3, 1, 2).float() / 255.0  # (N, 3, H, W)
        n = img.shape[0]
        u = torch.rand(n, 4, generator=generator)
        scale = 0.9 + 0.2 * u[:, 0]
        theta = torch.zeros(n, 2, 3)
        theta[:, 0, 0] = theta[:, 1, 1] = 1.0 / scale
        grid = torch.nn.functional.affine_grid(theta, list(img.shape), align_corners=False)
        img = torch.nn.functional.grid_sample(img, grid, padding_mode="border", align_corners=False)
        brightness, contrast, saturation = (0.8 + 0.4 * u[:, i, None, None, None] for i in (1, 2, 3))
        img = img * brightness
        mean = img.mean(dim=(1, 2, 3), keepdim=True)
        img = (img - mean) * contrast + mean
        grey = img.mean(dim=1, keepdim=True)
        img = (img - grey) * saturation + grey
        out[name] = (img.clamp(0, 1) * 255).round().to(torch.uint8).permute(0, 2, 3, 1).reshape(shape)
    return out


# ----- stage 2: perception-feature cache -----

def cache_key(model: torch.nn.Module, dataset: Mapping[str, Any], sensors: Mapping[str, Any]) -> str:
    """Names a feature cache by what its content depends on: the perception weights, the dataset, the sensors."""
    h = hashlib.sha256()
    for name, t in sorted(model.perception.state_dict().items()):
        h.update(name.encode())
        h.update(t.detach().cpu().contiguous().numpy().tobytes())
    h.update(json.dumps({"index": dataset["index_sha256"], "sensors": sensors}, sort_keys=True).encode())
    return h.hexdigest()[:16]


@torch.no_grad()
def build_feature_cache(model: torch.nn.Module, root: str | os.PathLike, sensors: Mapping[str, Any], cache_dir: Path,
                        batch_size: int = 32, workers: int = 1, progress: bool = True,
                        select: Callable[[dict], bool] | None = None) -> None:
    """Run the frozen perception of `model` over every frame of the dataset once: one float32 .npy per
    episode and feature (memory-mapped when read), each episode's folder renamed into place when
    complete, so an interrupted build resumes with the episodes it has not finished."""
    from tqdm import tqdm

    cache_dir.mkdir(parents=True, exist_ok=True)
    ds = ClipDataset(root, clip_len=1, render=SensorRenderer(dict(sensors)), cache_shards=1, select=select,
                     past=past_sweep(sensors, model.cfg.lidar_past_frames))
    todo = [i for i, e in enumerate(ds.entries) if not (cache_dir / e["name"]).is_dir()]
    clips = np.flatnonzero(np.isin(ds.clips[:, 0], todo))  # episode-major, frames in order
    loader = DataLoader(torch.utils.data.Subset(ds, clips.tolist()), batch_size=batch_size, num_workers=workers)
    model.eval()
    pending: dict[int, list[dict[str, np.ndarray]]] = {}
    with tqdm(total=len(clips), unit="frame", desc="perception cache", disable=not progress, dynamic_ncols=True) as bar:
        for batch in loader:
            obs, _ = to_model(batch)
            flat = {k: v.flatten(0, 1) for k, v in model.prepare(obs, leading_dims=2).items()}
            feats = model.perception(flat)
            for j, episode in enumerate(batch["episode"].tolist()):
                pending.setdefault(episode, []).append({f: getattr(feats, f)[j].numpy() for f in FEATURE_FIELDS
                                                        if getattr(feats, f) is not None})
                if len(pending[episode]) == ds.entries[episode]["frames"]:
                    _write_episode(cache_dir / ds.entries[episode]["name"], pending.pop(episode))
            bar.update(len(batch["episode"]))


def _write_episode(folder: Path, frames: list[dict[str, np.ndarray]]) -> None:
    tmp = folder.with_name(folder.name + f".{os.getpid()}.tmp")
    tmp.mkdir(parents=True, exist_ok=True)
    for f in frames[0]:
        np.save(tmp / f"{f}.npy", np.stack([fr[f] for fr in frames]))
    os.replace(tmp, folder)


class FeatureClips(Dataset):
    """A `ClipDataset` (labels and measurements, no rendering) plus the cached perception features of
    each clip's frames under `features_<field>` keys ((T, ...) float32)."""

    def __init__(self, clips: ClipDataset, cache_dir: Path):
        self.clips, self.cache_dir = clips, cache_dir
        missing = [e["name"] for e in clips.entries if not (cache_dir / e["name"]).is_dir()]
        if missing:
            raise DatasetError(f"feature cache {cache_dir} lacks {len(missing)} episode(s), e.g. {missing[0]}")
        self._arrays: dict[int, dict[str, np.ndarray]] = {}

    def __len__(self) -> int:
        return len(self.clips)

    def features(self, episode: int) -> dict[str, np.ndarray]:
        if episode not in self._arrays:
            folder = self.cache_dir / self.clips.entries[episode]["name"]
            self._arrays[episode] = {f: np.load(folder / f"{f}.npy", mmap_mode="r") for f in FEATURE_FIELDS
                                     if (folder / f"{f}.npy").is_file()}
        return self._arrays[episode]

    def __getitem__(self, i: int) -> dict[str, Any]:
        item = self.clips[i]
        frames = clip_frames(item["start"], self.clips.clip_len)
        for f, arr in self.features(item["episode"]).items():
            item[f"features_{f}"] = torch.from_numpy(arr[frames])  # fancy indexing copies: the map is read-only
        return item

    def __getstate__(self):  # loader workers open their own memory maps
        return {**self.__dict__, "_arrays": {}}


def batch_features(batch: Mapping[str, Any]) -> PerceptionFeatures | None:
    """The cached features of a FeatureClips batch, leading (B, T) flattened to B*T as the model wants."""
    if "features_bev" not in batch:
        return None
    return PerceptionFeatures(**{f: batch[f"features_{f}"].flatten(0, 1) for f in FEATURE_FIELDS if f"features_{f}" in batch})
