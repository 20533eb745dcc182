"""Checkpoints: written atomically, and self-describing, so whoever loads one rebuilds the exact model.

A checkpoint holds the model's state and, beside it, the resolved model config, the sensor config the
model was trained with (`dos_envs.sensors.resolve_config` form), the dataset's identity (root, index
hash, collection settings), the training config, the stage and, for `--resume`, the optimiser state, the
step and the random-number states.
"""
from __future__ import annotations

import dataclasses
import os
from pathlib import Path
from typing import Any

import torch

from dos_envs.sensors.config import resolve_config

from .config import ReasonNetConfig, config_from_dict
from .model.reasonnet import ReasonNet

FORMAT = 1


class CheckpointError(ValueError):
    """A checkpoint that is missing, unreadable, or does not fit what it is loaded for."""


def save_checkpoint(path: str | os.PathLike, state: dict[str, Any]) -> None:
    """torch.save to a temporary file in the same folder, fsync, then rename over `path`."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f"{path.name}.{os.getpid()}.tmp")
    try:
        with open(tmp, "wb") as f:
            torch.save({"format": FORMAT, **state}, f)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)


def read_checkpoint(path: str | os.PathLike) -> dict[str, Any]:
    path = Path(path)
    if not path.is_file():
        raise CheckpointError(f"no checkpoint at {path}")
    try:
        state = torch.load(path, map_location="cpu", weights_only=False)
    except Exception as e:  # noqa: BLE001 - any unpickling failure means the same thing here
        raise CheckpointError(f"checkpoint {path} cannot be read: {type(e).__name__}: {e}") from None
    if not isinstance(state, dict) or state.get("format") != FORMAT:
        raise CheckpointError(f"{path} is not a ReasonNet checkpoint of format {FORMAT}")
    return state


def model_state(model: ReasonNet, cfg: ReasonNetConfig, sensors: dict[str, Any], stage: int) -> dict[str, Any]:
    return {"model": model.state_dict(), "model_config": dataclasses.asdict(cfg), "sensors": sensors, "stage": stage}


def load_model(path: str | os.PathLike, stage: int | None = None) -> tuple[ReasonNet, dict[str, Any]]:
    """The model a checkpoint describes, with its weights (in eval mode), and the checkpoint's metadata."""
    state = read_checkpoint(path)
    cfg = config_from_dict(state["model_config"], source=f"checkpoint {path}")
    model = ReasonNet(cfg, stage=stage or state["stage"])
    model.load_state_dict(state["model"])
    meta = {k: v for k, v in state.items() if k not in ("model", "optimizer", "rng")}
    return model.eval(), meta


def check_sensors(meta: dict[str, Any], env_sensors: dict[str, Any] | None, source: str = "the environment") -> None:
    """The sensors of `source` (overrides or a resolved config) must be those the checkpoint was
    trained with; a mismatch names every differing key with both values."""
    trained, used = resolve_config(meta["sensors"]), resolve_config(env_sensors or {})
    diff = [f"{name}.{key}: trained {trained[name][key]!r}, {source} {used[name][key]!r}"
            for name in trained for key in trained[name] if trained[name][key] != used[name][key]]
    if diff:
        raise CheckpointError("sensor config differs from the checkpoint's: " + "; ".join(diff))
