"""Checkpoints: written atomically, self-describing, so whoever loads one rebuilds the exact model, and safe
to load from anywhere.

A checkpoint holds the model's state and, beside it, the resolved model config, the sensor config the
model was trained with (`dos_envs.sensors.resolve_config` form), the dataset's identity (root, index
hash, collection settings), the training config, the stage and, for `--resume`, the optimiser state, the
step and the random-number states.

It holds nothing but tensors and plain data (dicts, lists, tuples, str, int, float, bool, None), and is read
with `torch.load(weights_only=True)`: a pickle may name any importable callable, and unpickling calls it, so
a checkpoint that needed other objects could run code when a downloaded copy is loaded. `save_checkpoint`
writes numpy values (the numpy random state) as lists and Python numbers and refuses any other object;
`read_checkpoint` refuses a file that needs one. An older, trusted checkpoint that needs them (a resume
checkpoint whose numpy random state was pickled as an array) is converted once, by the only loader here that
unpickles objects:

    python -m reasonnet_agent.checkpoint upgrade OLD.pt NEW.pt    # only for a file you trust
"""
from __future__ import annotations

import argparse
import collections
import dataclasses
import os
import pickle
from pathlib import Path
from typing import Any

import numpy as np
import torch

from dos_envs.sensors.config import resolve_config

from .config import ReasonNetConfig, config_from_dict
from .model.reasonnet import ReasonNet

FORMAT = 1
PLAIN_SCALARS = (str, int, float, bool, type(None))  # exact types: a subclass (np.float64, an enum) pickles by name
UPGRADE = "python -m reasonnet_agent.checkpoint upgrade"


class CheckpointError(ValueError):
    """A checkpoint that is missing, unreadable, unsafe to load, or does not fit what it is loaded for."""


def plain(value: Any, where: str = "state") -> Any:
    """`value` as tensors and plain data: numpy arrays become lists and numpy scalars Python numbers; any other
    object raises a CheckpointError naming `where` (its key path). A container is returned as it is unless
    something in it changed, so that a state_dict keeps its type (OrderedDict) and its `_metadata`."""
    if isinstance(value, torch.Tensor) or type(value) in PLAIN_SCALARS:
        return value
    if isinstance(value, (np.ndarray, np.generic)):
        return plain(value.tolist(), where)
    if type(value) in (list, tuple):
        items = [plain(v, f"{where}[{i}]") for i, v in enumerate(value)]
        return value if all(a is b for a, b in zip(items, value)) else type(value)(items)
    if type(value) in (dict, collections.OrderedDict):
        items = [(plain(k, f"{where} key {k!r}"), plain(v, f"{where}.{k}")) for k, v in value.items()]
        return value if all(a is k and b is v for (a, b), (k, v) in zip(items, value.items())) else type(value)(items)
    raise CheckpointError(f"{where} is a {type(value).__module__}.{type(value).__qualname__}, not a tensor or plain "
                          f"data (dict, list, tuple, str, int, float, bool, None): a checkpoint holds nothing else, "
                          f"so that it loads without unpickling objects")


def save_checkpoint(path: str | os.PathLike, state: dict[str, Any]) -> None:
    """`state` made `plain`, torch.save to a temporary file in the same folder, fsync, then rename over `path`."""
    path = Path(path)
    try:
        data = plain({"format": FORMAT, **state})
    except CheckpointError as e:
        raise CheckpointError(f"cannot write {path}: {e}") from None
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f"{path.name}.{os.getpid()}.tmp")
    try:
        with open(tmp, "wb") as f:
            torch.save(data, f)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)


def read_checkpoint(path: str | os.PathLike) -> dict[str, Any]:
    """The checkpoint at `path`, loaded with weights_only=True: one that needs Python objects is refused, with
    the objects it names and how to convert it if it is trusted."""
    return _load(Path(path), weights_only=True)


def upgrade_checkpoint(old: str | os.PathLike, new: str | os.PathLike) -> None:
    """Rewrite the trusted checkpoint `old` as tensors and plain data at `new` (may be `old`). The one place that
    unpickles arbitrary objects (weights_only=False), which can run code: only for files you trust, such as
    the resume checkpoints an older dos-train wrote, never for a downloaded one."""
    save_checkpoint(new, _load(Path(old), weights_only=False))  # trusted by the caller: see the docstring


def _load(path: Path, weights_only: bool) -> dict[str, Any]:
    """torch.load of a ReasonNet checkpoint; every failure is a CheckpointError naming `path`."""
    if not path.is_file():
        raise CheckpointError(f"no checkpoint at {path}")
    try:
        state = torch.load(path, map_location="cpu", weights_only=weights_only)
    except pickle.UnpicklingError as e:
        if not weights_only:
            raise CheckpointError(f"checkpoint {path} cannot be read: {type(e).__name__}: {e}") from None
        needs = _pickled_objects(path)  # the safe loader met objects beyond tensors and plain data, or no archive
        if needs:
            raise CheckpointError(
                f"refusing to load {path}: it holds pickled Python objects ({', '.join(needs)}), not only tensors "
                f"and plain data, and loading it would have to unpickle arbitrary objects, which can run any code. "
                f"If it is a checkpoint you trust (one an older dos-train wrote), convert it once: "
                f"{UPGRADE} {path} NEW.pt") from None
        raise CheckpointError(f"checkpoint {path} cannot be read: it is no torch.save archive of tensors and "
                              f"plain data") from None
    except Exception as e:  # noqa: BLE001 - a truncated or foreign file: the same thing here
        raise CheckpointError(f"checkpoint {path} cannot be read: {type(e).__name__}: {e}") from None
    if not isinstance(state, dict) or state.get("format") != FORMAT:
        raise CheckpointError(f"{path} is not a ReasonNet checkpoint of format {FORMAT}")
    return state


def _pickled_objects(path: Path) -> list[str]:
    """The globals (classes, functions) a torch.save archive's pickle names beyond tensors and plain data, read
    without unpickling; [] for a file that is no such archive."""
    try:
        return torch.serialization.get_unsafe_globals_in_checkpoint(path)
    except (ValueError, RuntimeError):
        return []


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


def main(argv: list[str] | None = None) -> int:
    """`python -m reasonnet_agent.checkpoint upgrade OLD NEW`: `upgrade_checkpoint` from the command line."""
    parser = argparse.ArgumentParser(prog="python -m reasonnet_agent.checkpoint", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    commands = parser.add_subparsers(dest="command", required=True)
    upgrade = commands.add_parser("upgrade", help="rewrite a trusted older checkpoint as tensors and plain data "
                                                  "(unpickles OLD: only for a file you trust)")
    upgrade.add_argument("old", help="the trusted checkpoint to convert")
    upgrade.add_argument("new", help="where to write the converted checkpoint (may be OLD)")
    args = parser.parse_args(argv)
    try:
        upgrade_checkpoint(args.old, args.new)
        read_checkpoint(args.new)  # what was written loads with the safe loader
    except CheckpointError as e:
        parser.exit(2, f"error: {e}\n")
    print(f"{args.new}: tensors and plain data, loads with weights_only=True")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
