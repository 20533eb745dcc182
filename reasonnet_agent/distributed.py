"""Data-parallel training (torchrun): which rank this process is, its device, and the two collectives the
trainer needs. One process (no torchrun) is a world of one, for which every call here is a no-op."""
from __future__ import annotations

import datetime
import os
from dataclasses import dataclass

import torch


@dataclass(frozen=True)
class Dist:
    rank: int = 0
    world: int = 1
    local_rank: int = 0

    @property
    def main(self) -> bool:
        """Rank 0, the one that writes logs, checkpoints and the feature cache."""
        return self.rank == 0

    @property
    def device(self) -> torch.device:
        return torch.device(f"cuda:{self.local_rank}" if torch.cuda.is_available() else "cpu")


def init_distributed() -> Dist:
    """Data-parallel ranks from torchrun's environment (gloo on CPU, NCCL on GPU); one process otherwise."""
    world = int(os.environ.get("WORLD_SIZE", "1"))
    if world == 1:
        return Dist()
    backend = "nccl" if torch.cuda.is_available() else "gloo"
    # Rank 0 builds the stage-2 feature cache while the others wait at a barrier: allow for it.
    torch.distributed.init_process_group(backend, timeout=datetime.timedelta(hours=2))
    dist = Dist(torch.distributed.get_rank(), world, int(os.environ.get("LOCAL_RANK", "0")))
    if backend == "nccl":
        torch.cuda.set_device(dist.local_rank)
    return dist


def barrier(dist: Dist) -> None:
    """Wait for every rank (rank 0 writes what the others then read, or validates while they wait)."""
    if dist.world > 1:
        torch.distributed.barrier()


def all_mean(values: dict[str, float], dist: Dist) -> dict[str, float]:
    """The mean over the ranks of each value (the loss terms each rank computed on its slice of the batch)."""
    if dist.world == 1:
        return values
    t = torch.tensor(list(values.values()), dtype=torch.float64)
    torch.distributed.all_reduce(t)
    return dict(zip(values, (t / dist.world).tolist()))
