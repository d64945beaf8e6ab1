"""Training on several processes: the process group, rank 0's duties, and summed metrics.

``acq train`` under ``torchrun --nproc-per-node N`` (or ``acq train --nproc N``) finds
``RANK``, ``WORLD_SIZE``, ``LOCAL_RANK``, ``MASTER_ADDR`` and ``MASTER_PORT`` in its
environment and joins a process group: NCCL when training on CUDA (one GPU per process,
``cuda:LOCAL_RANK``), gloo on CPU. Without ``WORLD_SIZE`` (or with 1) nothing here starts and
training is one plain process.

Only rank 0 touches the run directory (prepares it, writes ``config.json``, metrics and
checkpoints) and shows progress; :func:`main_first` runs such a step on rank 0 and hands its
error, if any, to every rank so that none waits forever on a rank that gave up.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from datetime import timedelta
from typing import TypeVar

import numpy as np
import torch
import torch.distributed as dist
from numpy.typing import NDArray

from estimators.errors import ModelConfigError

T = TypeVar("T")

#: How long a rank waits for the others at a collective before it fails (a crashed rank).
TIMEOUT = timedelta(minutes=30)


@dataclass(frozen=True)
class DistContext:
    """This process's place among the training processes."""

    rank: int = 0
    world_size: int = 1
    local_rank: int = 0
    owns_group: bool = False
    """Whether :func:`from_env` started the process group (and :func:`close` ends it)."""

    @property
    def distributed(self) -> bool:
        """More than one process."""
        return self.world_size > 1

    @property
    def is_main(self) -> bool:
        """Rank 0: the one that writes the run directory."""
        return self.rank == 0


def _env_int(name: str, default: int) -> int:
    raw = os.environ.get(name)
    if raw is None or raw == "":
        return default
    try:
        return int(raw)
    except ValueError as exc:
        raise ModelConfigError(f"environment {name}={raw!r}: expected an integer") from exc


def from_env(device_type: str) -> DistContext:
    """Join the process group the environment describes (see the module docstring).

    ``device_type`` is ``cpu`` or ``cuda``: NCCL for CUDA, gloo for CPU. A group that already
    exists (a caller set it up) is used as it is and left open."""
    world = _env_int("WORLD_SIZE", 1)
    if world <= 1:
        return DistContext()
    rank, local = _env_int("RANK", 0), _env_int("LOCAL_RANK", 0)
    if not 0 <= rank < world:
        raise ModelConfigError(f"environment RANK={rank} outside WORLD_SIZE={world}")
    if device_type == "cuda":
        if local >= torch.cuda.device_count():
            raise ModelConfigError(
                f"LOCAL_RANK={local}: only {torch.cuda.device_count()} CUDA device(s) here; "
                "run at most one process per GPU"
            )
        torch.cuda.set_device(local)
    if dist.is_initialized():
        return DistContext(dist.get_rank(), dist.get_world_size(), local, owns_group=False)
    backend = "nccl" if device_type == "cuda" else "gloo"
    dist.init_process_group(backend=backend, init_method="env://", timeout=TIMEOUT)
    return DistContext(rank, world, local, owns_group=True)


def close(ctx: DistContext) -> None:
    """End the process group if :func:`from_env` started it."""
    if ctx.owns_group and dist.is_initialized():
        dist.destroy_process_group()


def main_first(ctx: DistContext, step: Callable[[], T]) -> T | None:
    """Run ``step`` on rank 0 only; every rank raises rank 0's exception if it failed.

    Returns ``step``'s result on rank 0 and None elsewhere."""
    if not ctx.distributed:
        return step()
    result: T | None = None
    error: BaseException | None = None
    if ctx.is_main:
        try:
            result = step()
        except Exception as exc:  # handed to the other ranks, then raised here too
            error = exc
    box: list[BaseException | None] = [error]
    dist.broadcast_object_list(box, src=0)
    if box[0] is not None:
        raise box[0]
    return result


def all_sum(values: Sequence[float] | NDArray[np.float64], ctx: DistContext) -> NDArray[np.float64]:
    """The element-wise sum of ``values`` over all ranks (float64; the values themselves with
    one process). The tensor lives on the group's device: CUDA for NCCL, else CPU."""
    arr = np.asarray(values, dtype=np.float64)
    if not ctx.distributed:
        return arr
    dev = torch.device("cuda", ctx.local_rank) if dist.get_backend() == "nccl" else None
    t = torch.as_tensor(arr, device=dev)
    dist.all_reduce(t, op=dist.ReduceOp.SUM)
    out: NDArray[np.float64] = t.cpu().numpy()
    return out
