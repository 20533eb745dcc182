"""The paper's ablation table (its Tables 2-4) on DOS, from a dataset, in one resumable command.

    dos-train ablations --config configs/train/cpu_stage2.yaml --out runs/ablations \
        init=checkpoints/cpu_stage1.pt

Every variant is a stage-2 run of `--config` (the same data, stage-1 perception, schedule and seed) with its
`model_overrides` on top (and the command's train-config `key=value` overrides, for every variant), trained by
`dos-train` in a subprocess (`torchrun` with `--nproc` > 1), then driven
by the `reasonnet` agent through `dos-bench` on the eval split. With `--seeds 0,1,2` every variant is trained
once per training seed (`<out>/<variant>/seed<k>/`) and each cell of the table is the mean ± std over them: two
runs of one recipe differ by up to 20 SR points in a scenario on the `cpu` config, more than most variants.
Each step leaves its result on disk: a finished variant is not trained again, an interrupted training
continues from its `checkpoints/last.pt`, and the benchmark keeps its episode records, so rerunning the
command after a crash picks up where it stopped. A `model.pt` put in place by hand (the shipped checkpoint as
`full`) is validated on the config's dataset when its `val.json` is missing. It prints one line per step ("[3/8] no-global seed 0: training") and, at the end, a Markdown table of closed-loop
SR per scenario and DS beside the occupancy AP on occluded actors (the evidence when an ordering differs
from the paper's) and the paper's published SR, written to `<out>/ablations.md`.
"""
from __future__ import annotations

import functools
import json
import os
import statistics
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import torch

import dos_envs
from dos_envs.benchmark.runner import RunSpec, run_benchmark
from dos_envs.benchmark.summary import Summary
from dos_envs.plumbing.cli import option

from .checkpoint import read_checkpoint
from .model.reasonnet import STAGE1_ONLY
from .train_config import OVERRIDES_HELP, TrainConfig, load_train_config
from .validation import evaluate


@dataclass(frozen=True)
class Variant:
    name: str
    overrides: dict[str, Any]  # ReasonNetConfig fields on top of the train config's model_overrides
    paper_sr: tuple[int, int, int, int] | None  # the paper's SR #1-#4 on CARLA's DOS (Tables 2-4); None: not in it
    setting: str  # what changes, as the paper's tables say it
    # an inference-time intervention on the `full` variant's model of the same seed (not trained again)
    wipe_memory: bool = False


VARIANTS = (
    Variant("full", {}, (63, 73, 80, 70), "the config's memory, full selection, global reasoning, consistency loss"),
    Variant("no-temporal", {"short_term_frames": 0, "long_term_frames": 0}, (22, 28, 26, 25), "T_s = T_l = 0"),
    Variant("no-long-term", {"long_term_frames": 0}, (32, 58, 40, 55), "T_l = 0"),
    Variant("selection-random", {"long_term_selection": "random"}, (33, 55, 42, 53), "long-term selection: random"),
    Variant("selection-usage", {"long_term_selection": "usage"}, (45, 62, 53, 62), "long-term selection: usage only"),
    Variant("selection-object", {"long_term_selection": "object"}, (57, 65, 73, 60), "long-term selection: objects only"),
    Variant("no-global", {"use_global_reasoning": False}, (28, 34, 29, 27), "no global reasoning"),
    Variant("no-consistency", {"use_consistency_loss": False}, (60, 72, 77, 68), "no consistency loss"),
    Variant("memory-wipe", {}, None, "`full`'s model, its memory emptied before every frame", wipe_memory=True),
)
BY_NAME = {v.name: v for v in VARIANTS}


@dataclass
class Args:
    """Train and benchmark every ablation of the paper's Tables 2-4 from one stage-2 train config."""

    config: str = option("configs/train/cpu_stage2.yaml", "the stage-2 train config every variant starts from")
    out: str = option("runs/ablations", "one folder per variant and seed under this (<variant>/seed<k>/train, bench)")
    variants: str = option(",".join(BY_NAME), "comma-separated variants to run (the table keeps the paper's order)")
    overrides: list[str] = option(help=OVERRIDES_HELP + ", for every variant, e.g. init=checkpoints/cpu_stage1.pt",
                                  positional=True, metavar="KEY=VALUE", default_factory=list)
    seeds: str | None = option(None, "comma-separated training seeds, the config's when none; with several, a cell "
                                     "is the mean ± std over them")
    nproc: int = option(2, "data-parallel training processes (torchrun) per variant")
    workers: int = option(2, "dos-bench worker processes")
    split: str = option("eval", "dos-bench case split")
    scenarios: str = option("all", "dos-bench scenarios")
    cases: str | None = option(None, "dos-bench cases (overrides --split)")
    repeats: int = option(1, "dos-bench runs of every case (the agent and the cases are deterministic)")

    def __post_init__(self) -> None:
        unknown = [v for v in self.variant_names if v not in BY_NAME]
        if unknown:
            raise ValueError(f"unknown variant(s) {unknown}; valid: {', '.join(BY_NAME)}")
        if self.nproc < 1:
            raise ValueError(f"--nproc must be >= 1, got {self.nproc}")
        if not Path(self.config).is_file():
            raise ValueError(f"no train config at {self.config} (see configs/train/)")
        if self.seeds is None:
            self.seeds = str(self.train_config.seed)
        if not self.seed_values or len(set(self.seed_values)) != len(self.seed_values):
            raise ValueError(f"--seeds must be distinct integers, got {self.seeds!r}")

    @functools.cached_property
    def train_config(self) -> TrainConfig:
        """The train config every variant starts from: --config with the overrides (read once)."""
        return load_train_config(self.config, self.overrides)

    @property
    def variant_names(self) -> list[str]:
        return [v for v in self.variants.split(",") if v]

    @property
    def seed_values(self) -> list[int]:
        try:
            return [int(k) for k in self.seeds.split(",") if k]
        except ValueError:
            raise ValueError(f"--seeds must be comma-separated integers, got {self.seeds!r}") from None


def train_command(args: Args, variant: Variant, seed: int, run_dir: Path) -> list[str]:
    """The dos-train command line of one variant (resuming where its last checkpoint is)."""
    launcher = [sys.executable, "-m", "reasonnet_agent.train", "train"] if args.nproc == 1 else \
        [sys.executable, "-m", "torch.distributed.run", "--standalone", "--nproc_per_node", str(args.nproc),
         "-m", "reasonnet_agent.train", "train"]
    overrides = [f"model_overrides.{k}={json.dumps(v)}" for k, v in variant.overrides.items()]
    resume = ["--resume"] if (run_dir / "checkpoints" / "last.pt").exists() else []
    return [*launcher, "--config", args.config, *args.overrides, f"out={run_dir}", f"seed={seed}", *overrides, *resume]


def check_perception(model: Path, init: str) -> None:
    """A trained variant must stand on the config's stage 1, whose perception and heads stage 2 freezes (it reads
    their BEV map for the motion cue and the object recall): one trained on another stage 1 (an earlier recipe's, or
    a run before stage 2 kept stage 1's heads) would enter the table as if it were comparable."""
    trained, stage1 = (read_checkpoint(path)["model"] for path in (model, init))
    keys = sorted({k for k in (*trained, *stage1) if k.startswith(tuple(f"{name}." for name in STAGE1_ONLY))})  # another architecture: other keys
    differ = [k for k in keys if k not in trained or k not in stage1 or not torch.equal(trained[k], stage1[k])]
    if differ:
        raise ValueError(f"{model} was trained on another stage 1 than init={init} ({differ[0]} differs): "
                         f"move {model.parents[1]} aside or choose another --out")


def run_variant(args: Args, variant: Variant, seed: int, index: int, total: int) -> tuple[Summary, dict[str, float]]:
    """Train (unless `model.pt` exists) and benchmark one variant with one training seed; its summary and
    validation metrics."""
    root = Path(args.out) / variant.name / f"seed{seed}"
    run_dir = (root if not variant.wipe_memory else Path(args.out) / "full" / f"seed{seed}") / "train"
    model = run_dir / "model.pt"
    tag = f"[{index}/{total}] {variant.name} seed {seed}"
    tc = args.train_config
    if variant.wipe_memory and not model.exists():
        raise ValueError(f"{variant.name} drives the full variant's model of seed {seed}, and {model} does not exist: "
                         f"run the full variant first (--variants full,{variant.name})")
    if model.exists():
        check_perception(model, tc.init)
        print(f"{tag}: trained ({model})", flush=True)
    else:
        command = train_command(args, variant, seed, run_dir)
        print(f"{tag}: training{' (resuming)' if '--resume' in command else ''}: {' '.join(command[1:])}", flush=True)
        subprocess.run(command, check=True, env={**os.environ, "OMP_NUM_THREADS": "1"})
    print(f"{tag}: dos-bench --agent reasonnet --split {args.split}", flush=True)
    kwargs = {"checkpoint": str(model), **({"wipe_memory": True} if variant.wipe_memory else {})}
    spec = RunSpec(agent="reasonnet", agent_kwargs=kwargs, scenarios=args.scenarios,
                   split=args.split, cases=None if args.cases is None else [int(c) for c in args.cases.split(",")],
                   repeats=args.repeats, workers=args.workers, out=root / "bench")
    summary = run_benchmark(spec)
    val = run_dir / "val.json"
    if not val.exists():
        print(f"{tag}: dos-train eval --checkpoint {model} data={tc.data}", flush=True)
        (metrics,) = evaluate(str(model), None, [f"data={tc.data}", f"val_every={tc.val_every}"], "val", False).values()
        val.write_text(json.dumps({"step": read_checkpoint(model)["step"], **metrics}, indent=1))
    return summary, json.loads(val.read_text())


def occluded_ap(validation: dict[str, float]) -> float:
    """Mean occupancy AP on actors hidden from the sensors now, over the horizons (nan without global reasoning)."""
    values = [v for k, v in validation.items() if k.startswith("occupancy_ap_occluded")]
    return sum(values) / len(values) if values else float("nan")


def across_seeds(values: list[float], decimals: int) -> str:
    """One seed: the value; several: mean ± sample std over the seeds; "-" where a value is missing (nan)."""
    if any(v != v for v in values):
        return "-"
    if len(values) == 1:
        return f"{values[0]:.{decimals}f}"
    return f"{statistics.mean(values):.{decimals}f} ± {statistics.stdev(values):.{decimals}f}"


def ablation_table(results: dict[str, list[tuple[Summary, dict[str, float]]]]) -> str:
    """Markdown: a row per variant: ours (pair SR #1-#4, DS all, occluded occupancy AP; over its seeds) beside the
    paper's SR. The memory-wipe row's AP is its model's (the validation reads clips with their memory)."""
    numbers = [f"#{k}" for k in range(1, len(dos_envs.SCENARIOS) + 1)]
    head = ["variant", "setting", "seeds", *(f"pair SR {n}" for n in numbers), "DS all", "occluded occupancy AP",
            *(f"paper SR {n}" for n in numbers)]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for variant in (v for v in VARIANTS if v.name in results):
        name, runs = variant.name, results[variant.name]
        rows = [{row.scenario: row for row in summary.rows} for summary, _ in runs]
        sr = [across_seeds([r[s].stats["SR"].mean if s in r else float("nan") for r in rows], 0) for s in dos_envs.SCENARIOS]
        total = across_seeds([summary.rows[-1].stats["DS"].mean for summary, _ in runs], 1)
        ap = across_seeds([occluded_ap(validation) for _, validation in runs], 3)
        lines.append("| " + " | ".join([f"`{name}`", variant.setting, str(len(runs)), *sr, total, ap,
                                        *(map(str, variant.paper_sr) if variant.paper_sr else ["–"] * 4)]) + " |")
    return "\n".join(lines)


def run(args: Args) -> int:
    """`dos-train ablations`: every variant and seed of `args`, then the table; the exit status."""
    runs = [(name, seed) for name in args.variant_names for seed in args.seed_values]
    results: dict[str, list[tuple[Summary, dict[str, float]]]] = {}
    try:
        for i, (name, seed) in enumerate(runs, 1):
            results.setdefault(name, []).append(run_variant(args, BY_NAME[name], seed, i, len(runs)))
    except ValueError as err:
        print(f"dos-train ablations: error: {err}", file=sys.stderr)
        return 2
    table = ablation_table(results)
    out = Path(args.out) / "ablations.md"
    out.write_text(table + "\n")
    print(table)
    print(f"written to {out}")
    return 0
