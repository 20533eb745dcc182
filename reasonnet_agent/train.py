"""dos-train: ReasonNet's two-stage imitation learning on a dataset collected with `dos-collect`.

    dos-train [train] --config configs/train/cpu_stage1.yaml [key=value ...] [--resume]   # perception
    dos-train --config configs/train/cpu_stage2.yaml                              # reasoning (init: stage 1)
    dos-train eval --checkpoint runs/cpu_stage2/model.pt --untrained              # validation metrics, beside
                                                                                  # an untrained model's
    dos-train plot --run runs/cpu_stage2                                          # curves.png
    dos-train ablations --config configs/train/cpu_stage2.yaml [key=value ...]    # the paper's ablation table
    torchrun --nproc_per_node 2 -m reasonnet_agent.train --config ...             # data-parallel (DDP)

`train` is the default command: `dos-train --config X` is `dos-train train --config X`. Every command that
reads a train config takes `key=value` overrides of its keys as plain arguments, anywhere on the line
(`train_config.load_train_config`: values are YAML, dotted keys reach into dicts: sensors.front.width=96).

Stage 1 trains perception with the stage-1 BEV-map and sign heads and the waypoint GRU; stage 2 loads a
stage-1 checkpoint (or continues a stage-2 one with modules its model_overrides add), freezes perception and
trains temporal + global reasoning with the full loss, on clips whose first `burn_in` frames fill the memory
bank. The optimiser is the paper's: AdamW, the two learning rates scaled by batch_size / lr_reference_batch,
weight decay on weights only, gradient clipping, linear warm-up then cosine decay per step. Every run writes
to `out`: `train.csv` and TensorBoard scalars (`tb/`), `checkpoints/last.pt` every `checkpoint_every` steps
(atomic; `--resume` continues from it with the same losses as an uninterrupted run), `model.pt` at the end
(of the schedule, or at `max_steps`), `val.json` of the last validation.

This file is the run from top to bottom: `build_trainer` puts a run together from its pieces (the config:
`train_config.py`; the model and the data: `build.py`; validation: `validation.py`; ranks: `distributed.py`)
and `Trainer.fit` is the loop. The state a checkpoint holds, and what `--resume` restores, is `Checkpoints`.
"""
from __future__ import annotations

import csv
import dataclasses
import json
import math
import os
import random
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
import yaml

from dos_envs.plumbing.cli import option, parse_command

from . import ablations
from .build import RunData, build_model, clip_table
from .checkpoint import CheckpointError, model_state, read_checkpoint, save_checkpoint
from .curves import plot
from .data import DatasetError, EpisodeBlockSampler, balance_lights_at_rest, dataset_identity, demonstrator_rig_differences
from .distributed import Dist, all_mean, barrier, init_distributed
from .losses import reasonnet_loss
from .metrics import metrics_table
from .model.reasonnet import ReasonNet
from .train_config import OVERRIDES_HELP, TrainConfig, load_train_config
from .validation import evaluate, validate


def make_optimizer(model: ReasonNet, tc: TrainConfig) -> torch.optim.AdamW:
    """AdamW over the model's parameter groups (the image backbone at its own lr; norms, biases, embeddings and
    queries out of weight decay), both lrs scaled by batch_size / lr_reference_batch as the paper scales them.
    Each group keeps its `base_lr`, which the schedule multiplies every step."""
    scale = tc.batch_size / tc.lr_reference_batch
    optimizer = torch.optim.AdamW(model.param_groups(tc.lr * scale, tc.lr_image_backbone * scale, tc.weight_decay))
    for g in optimizer.param_groups:
        g["base_lr"] = g["lr"]
    return optimizer


@dataclass(frozen=True)
class Schedule:
    """Steps of the run and the learning-rate factor of each: linear warm-up, then cosine decay to 0."""

    steps_per_epoch: int
    epochs: int
    warmup_steps: int

    @classmethod
    def of(cls, steps_per_epoch: int, tc: TrainConfig) -> Schedule:
        return cls(steps_per_epoch, tc.epochs, round(steps_per_epoch * tc.warmup_epochs))

    @property
    def total_steps(self) -> int:
        return self.steps_per_epoch * self.epochs

    def lr_factor(self, step: int) -> float:
        if step < self.warmup_steps:
            return (step + 1) / self.warmup_steps
        progress = (step - self.warmup_steps) / max(self.total_steps - self.warmup_steps, 1)
        return 0.5 * (1 + math.cos(math.pi * min(progress, 1.0)))


class Checkpoints:
    """A run's two checkpoints in `out`: `checkpoints/last.pt`, everything `--resume` needs to continue with
    the losses of an uninterrupted run (model, optimiser, step, every RNG's state, the config and dataset it
    was written with), and `model.pt`, the model alone (what `dos-bench --agent reasonnet` and stage 2 load)."""

    def __init__(self, tc: TrainConfig, model: ReasonNet, sensors: dict[str, Any], dataset: dict[str, Any],
                 optimizer: torch.optim.Optimizer):
        self.tc, self.model, self.sensors, self.dataset, self.optimizer = tc, model, sensors, dataset, optimizer
        self.last = Path(tc.out) / "checkpoints" / "last.pt"

    def state(self, step: int, epoch: int) -> dict[str, Any]:
        return {**model_state(self.model, self.model.cfg, self.sensors, self.tc.stage), "dataset": self.dataset,
                "train_config": dataclasses.asdict(self.tc), "step": step, "epoch": epoch,
                "optimizer": self.optimizer.state_dict(),
                "rng": {"torch": torch.get_rng_state(), "numpy": np.random.get_state(), "python": random.getstate()}}

    def save(self, step: int, epoch: int) -> None:
        save_checkpoint(self.last, self.state(step, epoch))

    def save_model(self, step: int, epoch: int) -> None:
        state = self.state(step, epoch)
        save_checkpoint(Path(self.tc.out) / "model.pt", {k: v for k, v in state.items() if k not in ("optimizer", "rng")})

    def refuse_existing(self) -> None:
        """A new run must not overwrite (or silently mix its logs with) another one in the same `out`."""
        if self.last.exists():
            raise CheckpointError(f"{self.tc.out} already holds a run; pass --resume to continue it or choose another out=")

    def resume(self) -> int:
        """Restore the model, the optimiser and the RNGs from `last.pt`; the step to continue at. Refuses a
        checkpoint of another config (max_steps aside: raising it is how a stopped run goes on) or dataset."""
        state = read_checkpoint(self.last)
        ours = {k: v for k, v in dataclasses.asdict(self.tc).items() if k != "max_steps"}
        theirs = {k: v for k, v in state["train_config"].items() if k != "max_steps"}
        if ours != theirs:
            diff = {k: (theirs.get(k), v) for k, v in ours.items() if theirs.get(k) != v}
            raise CheckpointError(f"--resume: {self.last} was written by another config (checkpoint, now): {diff}")
        if state["dataset"]["index_sha256"] != self.dataset["index_sha256"]:
            raise CheckpointError(f"--resume: the dataset {self.tc.data} changed since {self.last} was written")
        self.model.load_state_dict(state["model"])
        self.optimizer.load_state_dict(state["optimizer"])
        torch.set_rng_state(state["rng"]["torch"])
        np.random.set_state(state["rng"]["numpy"])
        random.setstate(state["rng"]["python"])
        return state["step"]


class Logger:
    """TensorBoard scalars and a CSV of the same rows; a resumed run drops the rows past its checkpoint."""

    def __init__(self, out: Path, step: int):
        out.mkdir(parents=True, exist_ok=True)
        self.path = out / "train.csv"
        self.rows: list[dict[str, Any]] = []
        if self.path.exists():
            with open(self.path) as f:
                self.rows = [r for r in csv.DictReader(f) if int(r["step"]) <= step]
        self._write()
        from torch.utils.tensorboard import SummaryWriter

        self.tb = SummaryWriter(str(out / "tb"), purge_step=step + 1 if step else None)

    def _write(self) -> None:
        keys = list(dict.fromkeys(k for r in self.rows for k in r)) or ["step"]
        tmp = self.path.with_suffix(".tmp")
        with open(tmp, "w", newline="") as f:
            w = csv.DictWriter(f, fieldnames=keys)
            w.writeheader()
            w.writerows(self.rows)
        os.replace(tmp, self.path)

    def log(self, step: int, values: dict[str, float]) -> None:
        for k, v in values.items():
            self.tb.add_scalar(k, v, step)
        self.rows.append({"step": step, **values})
        self._write()

    def close(self) -> None:
        self.tb.close()


def build_trainer(tc: TrainConfig, dist: Dist = Dist(), resume: bool = False) -> Trainer:
    """Everything a training run needs, in the order that makes a run reproducible from its seed: the model
    (seeded), its data and sampler, schedule, optimiser, the data-parallel wrapper, and the step to start at
    (0, or the checkpoint's with `resume`)."""
    torch.set_num_threads(tc.threads)
    dataset = dataset_identity(tc.data)
    model, sensors = build_model(tc, dist.device)
    differs = demonstrator_rig_differences(dataset["settings"], sensors)
    if differs and dist.main:
        print(f"warning: {tc.data}'s demonstrator saw through another sensor rig than the model's ({', '.join(differs)}): "
              f"collect with --env-config '{{\"sensors\": {{\"enabled\": false, <the model's rig>}}}}' "
              f"(configs/train/cpu_stage1.yaml)", file=sys.stderr)
    data = RunData(tc, model, sensors, dataset, ("train", "val"), dist)
    if tc.stage == 1 and tc.balance_lights_at_rest:
        balance_lights_at_rest(data.sets["train"])
    sampler = EpisodeBlockSampler(clip_table(data.sets["train"])[:, 0], tc.batch_size, tc.seed, dist.rank, dist.world)
    if sampler.batches_per_epoch() == 0:
        raise DatasetError(f"dataset {tc.data} has {len(data.sets['train'])} training clips, fewer than one batch of {tc.batch_size}")
    schedule = Schedule.of(sampler.batches_per_epoch(), tc)
    optimizer = make_optimizer(model, tc)
    net = model
    if dist.world > 1:
        net = torch.nn.parallel.DistributedDataParallel(model, device_ids=[dist.local_rank] if dist.device.type == "cuda" else None)
    checkpoints = Checkpoints(tc, model, sensors, dataset, optimizer)
    step = 0
    if resume:
        step = checkpoints.resume()
    elif dist.main:
        checkpoints.refuse_existing()
    return Trainer(tc, dist, model, net, data, sampler, schedule, optimizer, checkpoints, step)


@dataclass
class Trainer:
    """The training loop of one run (`fit`) over the pieces `build_trainer` made. `net` is `model`, or its
    DistributedDataParallel wrapper; `step` counts optimiser steps."""

    tc: TrainConfig
    dist: Dist
    model: ReasonNet
    net: torch.nn.Module
    data: RunData
    sampler: EpisodeBlockSampler
    schedule: Schedule
    optimizer: torch.optim.Optimizer
    checkpoints: Checkpoints
    step: int = 0

    def __post_init__(self) -> None:
        self.out = Path(self.tc.out)
        self.trainable = [p for p in self.model.parameters() if p.requires_grad]

    def train_step(self, batch: dict[str, Any]) -> dict[str, float]:
        """One optimiser step on `batch`; the loss terms (averaged over the ranks), gradient norm and lr."""
        tc = self.tc
        augment = torch.Generator().manual_seed(tc.seed * 1_000_003 + self.step) if tc.stage == 1 and tc.augment else None
        outputs, targets = self.data.forward(self.net, batch, augment)
        loss, terms = reasonnet_loss(outputs, targets, self.model.cfg)
        self.optimizer.zero_grad(set_to_none=True)
        loss.backward()
        grad_norm = torch.nn.utils.clip_grad_norm_(self.trainable, tc.grad_clip)
        factor = self.schedule.lr_factor(self.step)
        for g in self.optimizer.param_groups:
            g["lr"] = g["base_lr"] * factor
        self.optimizer.step()
        self.step += 1
        values = {"loss": loss.item(), **{f"loss_{k}": v.item() for k, v in terms.items()}}
        return {**all_mean(values, self.dist), "grad_norm": float(grad_norm), "lr": self.optimizer.param_groups[0]["lr"]}

    def fit(self) -> None:
        """Train from `step` to the end of the schedule (or `max_steps`), validating every `val_interval`
        epochs and at the last step, checkpointing every `checkpoint_every` steps; then write `last.pt` and
        `model.pt`: a run that `max_steps` stops has ended as asked, and its model is as usable as a finished
        one's (`--resume` with a larger max_steps goes on and rewrites it). Rank 0 alone logs, validates and
        writes."""
        from tqdm import tqdm

        tc, main, per_epoch = self.tc, self.dist.main, self.schedule.steps_per_epoch
        logger = Logger(self.out, self.step) if main else None
        if main:
            (self.out / "config.yaml").write_text(yaml.safe_dump(dataclasses.asdict(tc), sort_keys=False))
        last = self.schedule.total_steps if not tc.max_steps else min(self.schedule.total_steps, tc.max_steps)
        frames_per_step = tc.batch_size * (tc.loss_frames if tc.stage == 2 else 1)
        bar = tqdm(total=last, initial=self.step, unit="step", disable=not main, dynamic_ncols=True,
                   desc=f"stage {tc.stage}")
        window_start, window_steps = time.perf_counter(), 0  # the frames/s of the steps since the last log row
        while self.step < last:
            epoch, offset = divmod(self.step, per_epoch)
            self.sampler.epoch, self.sampler.start = epoch, offset
            for batch in self.data.loader(self.data.sets["train"], self.sampler):
                values = self.train_step(batch)
                window_steps += 1
                fps = window_steps * frames_per_step / (time.perf_counter() - window_start)
                if main:
                    bar.update()
                    bar.set_postfix(loss=f"{values['loss']:.3f}", fps=f"{fps:.1f}")
                    if self.step % tc.log_every == 0 or self.step == last:
                        logger.log(self.step, {**values, "frames_per_s": fps, "epoch": self.step / per_epoch})
                        window_start, window_steps = time.perf_counter(), 0
                    if self.step % tc.checkpoint_every == 0:
                        self.checkpoints.save(self.step, epoch)
                end_of_epoch = self.step % per_epoch == 0
                if (end_of_epoch and (self.step // per_epoch) % tc.val_interval == 0) or self.step == last:
                    if main:
                        self.validate(logger)
                    barrier(self.dist)
                    window_start, window_steps = time.perf_counter(), 0
                if self.step >= last:
                    break
        bar.close()
        if main:
            self.checkpoints.save(self.step, self.step // per_epoch)
            self.checkpoints.save_model(self.step, self.step // per_epoch)
            logger.close()

    def validate(self, logger: Logger) -> None:
        """Validate now: the metrics logged with a `val_` prefix and written to `val.json`."""
        metrics = validate(self.model, self.data, self.data.sets["val"], self.tc.batch_size)
        logger.log(self.step, {f"val_{k}": v for k, v in metrics.items()})
        (self.out / "val.json").write_text(json.dumps({"step": self.step, **metrics}, indent=1))


# ----- commands -----

@dataclass
class TrainArgs:
    """Train one stage of ReasonNet from a train config."""

    config: str = option(help="the train config, configs/train/<name>.yaml")
    overrides: list[str] = option(help=OVERRIDES_HELP, positional=True, metavar="KEY=VALUE", default_factory=list)
    resume: bool = option(False, "continue the run in out= from its checkpoints/last.pt")


@dataclass
class EvalArgs:
    """Validation metrics of a checkpoint and/or of an untrained model of the same train config."""

    checkpoint: str | None = option(None, "a dos-train checkpoint (model.pt or checkpoints/last.pt)")
    config: str | None = option(None, "the train config of the --untrained model (none: the checkpoint's)")
    split: str = option("val", "the split of the run's dataset scored", choices=("val", "train"))
    untrained: bool = option(False, "also score a freshly initialised model of the train config")
    json: str | None = option(None, "also write the metrics to this file")
    overrides: list[str] = option(help=OVERRIDES_HELP + ", e.g. data=<another dataset>", positional=True,
                                  metavar="KEY=VALUE", default_factory=list)


@dataclass
class PlotArgs:
    """Training and validation curves of a run, drawn into <run>/curves.png."""

    run: str = option(help="a run folder (the out= of dos-train)")


COMMANDS = {"train": TrainArgs, "eval": EvalArgs, "plot": PlotArgs, "ablations": ablations.Args}


def train(args: TrainArgs) -> None:
    """One training run, in this process or as one rank of torchrun's."""
    tc = load_train_config(args.config, args.overrides)
    dist = init_distributed()
    try:
        build_trainer(tc, dist, args.resume).fit()
    finally:
        if dist.world > 1:
            torch.distributed.destroy_process_group()


def main(argv: list[str] | None = None) -> None:
    command, args = parse_command(COMMANDS, argv, prog="dos-train", description="\n\n".join(__doc__.split("\n\n")[:3]),
                                  default="train")
    if command == "ablations":
        raise SystemExit(ablations.run(args))
    try:
        if command == "plot":
            print(plot(args.run))
        elif command == "eval":
            columns = evaluate(args.checkpoint, args.config, args.overrides, args.split, args.untrained)
            print(metrics_table(columns))
            if args.json:
                Path(args.json).write_text(json.dumps(columns, indent=1))
        else:
            train(args)
    except (DatasetError, CheckpointError, FileNotFoundError, ValueError, KeyError, TypeError) as e:
        if os.environ.get("DOS_TRAIN_TRACEBACK"):
            raise
        print(f"dos-train: error: {e}", file=sys.stderr)
        raise SystemExit(2) from None


if __name__ == "__main__":
    main()
