"""Accumulate one episode frame by frame, then compute its labels (they need the future) and pack it.

Per-frame arrays the recorder adds to the shard layout of `shard.py` (T frames):
    speed (T,) float32 m/s, command (T,) int64, target_point (T, 2) float32 (ego frame)  - measurements
    light_state (T,) int64 (LightState), stop_sign (T,) int64                            - sign labels
    expert_action (T, 2) float32: the expert's clean action (the imitation target)
    executed_action (T, 2) float32: what was sent to the simulator (expert + injected noise)
    noise_active (T,) bool: noise was added to the executed action at this frame
    bev_map (T, 8, 50, 50), occupancy (T, 4, 50, 50) float32, future_valid (T, 4) bool,
    waypoints (T, 4, 2) float32                                                            - `dos_envs.labels`
    actor_visible (M,) bool, rows aligned with the packed actors: visible to the ego's sensors, and
    occupancy_hidden (T, 4, 50, 50) bool: the future occupancy of the actors hidden at t, and
    bev_map_visible (T, 8, 50, 50) float32: the BEV map of the actors visible at t                - when recorded
    label_clean (T,) bool: no noise was executed from t until the last waypoint, so the waypoints of
        frame t are the expert's own intention (mask the waypoint loss with it; the action label is always clean)
"""
from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

from dos_envs import labels
from dos_envs.simulation.scene import RoadMap, Scene
from dos_envs.views import PrivilegedView
from experts.dataset.shard import pack_roadmap, pack_scenes

LABEL_KEYS = ("bev_map", "occupancy", "future_valid", "waypoints")
VISIBILITY_LABEL_KEYS = ("occupancy_hidden", "bev_map_visible")  # labels that need the visibility flags
FRAME_FIELDS = {  # per-frame values recorded at each step -> dtype
    "speed": np.float32, "command": np.int64, "target_point": np.float32, "light_state": np.int64,
    "stop_sign": np.int64, "expert_action": np.float32, "executed_action": np.float32, "noise_active": bool,
}


class EpisodeRecorder:
    """`add` one frame per policy step, then `finish(roadmap)` for the shard arrays."""

    def __init__(self, frame_rate: float = 10.0, record_visibility: bool = False):
        self.frame_rate, self.record_visibility = frame_rate, record_visibility
        self.scenes: list[Scene] = []
        self.visible: list[np.ndarray] = []
        self.rows: dict[str, list] = {k: [] for k in FRAME_FIELDS}

    def __len__(self) -> int:
        return len(self.scenes)

    def add(self, privileged: PrivilegedView | Mapping[str, Any], expert_action: np.ndarray,
            executed_action: np.ndarray, noise_active: bool) -> None:
        """Record the frame described by the env's `info["privileged"]` (read by name, so any env whose info
        holds a dict with these names can be collected) and the actions taken from it."""
        scene: Scene = privileged["scene"]
        self.scenes.append(scene)
        if self.record_visibility:
            self.visible.append(np.asarray(privileged["visible"], dtype=bool).reshape(len(scene.actors)))
        values = {
            "speed": scene.ego_speed,
            "command": int(privileged["command"]),
            "target_point": np.asarray(privileged["target_point"]).reshape(2),
            "light_state": int(privileged["light_state"]),
            "stop_sign": int(bool(privileged["stop_sign"])),
            "expert_action": np.asarray(expert_action).reshape(2),
            "executed_action": np.asarray(executed_action).reshape(2),
            "noise_active": bool(noise_active),
        }
        for key, value in values.items():
            self.rows[key].append(value)

    def finish(self, roadmap: RoadMap) -> dict[str, np.ndarray]:
        """All arrays of the episode's shard: packed scenes, road map, measurements, actions, labels."""
        if not self.scenes:
            raise ValueError("an episode needs at least one frame")
        out = {**pack_scenes(self.scenes), **pack_roadmap(roadmap)}
        out.update({k: np.array(v, dtype=FRAME_FIELDS[k]) for k, v in self.rows.items()})
        hidden = [s.actors.id[~v] for s, v in zip(self.scenes, self.visible)] if self.record_visibility else None
        per_frame = [labels.build_labels(self.scenes, t, self.frame_rate, hidden_ids=None if hidden is None else hidden[t])
                     for t in range(len(self.scenes))]
        keys = (*LABEL_KEYS, *VISIBILITY_LABEL_KEYS) if self.record_visibility else LABEL_KEYS
        out.update({k: np.stack([f[k] for f in per_frame]) for k in keys})
        if self.record_visibility:
            out["actor_visible"] = np.concatenate(self.visible)
        out["label_clean"] = clean_horizon(out["noise_active"], self.frame_rate)
        return out


def clean_horizon(noise_active: np.ndarray, frame_rate: float) -> np.ndarray:
    """(T,) bool: no noise in frames [t, t + horizon), horizon = the last waypoint's offset in frames."""
    horizon = int(round(labels.FUTURE_STEPS * labels.FUTURE_DT * frame_rate))
    noisy = np.concatenate([[0], np.cumsum(noise_active.astype(np.int64))])
    t = np.arange(len(noise_active))
    end = np.minimum(t + horizon, len(noise_active))
    return noisy[end] - noisy[t] == 0
