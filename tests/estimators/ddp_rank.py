"""One rank of the distributed-training test, run as ``python -m tests.estimators.ddp_rank
RANK PORT DATASET RUN TRACE``: joins a 2-process gloo group on loopback, trains the S network
one epoch, resumes the run to two, and writes which rows its datasets were asked for (in
order) and what train returned to ``TRACE/rankRANK.json``."""

from __future__ import annotations

import json
import os
import sys
from pathlib import Path

import torch
import torch.distributed as dist

from estimators.data import FrameDataset
from estimators.models import ModelConfig, ModelKind
from estimators.runs import TrainConfig
from estimators.train import train

WORLD = 2
PER_RANK_BATCH = 16


def config(root: Path, out: Path, batch: int, epochs: int) -> TrainConfig:
    """The S network on the tiny dataset (fast on one CPU thread)."""
    model = ModelConfig(kind=ModelKind.S, s_hidden=(64, 64, 32))
    return TrainConfig(
        dataset=str(root), out=str(out), model=model, epochs=epochs, batch_size=batch, lr=1e-3
    )


def main(rank: int, port: int, root: Path, out: Path, trace: Path) -> None:
    """See the module docstring."""
    os.environ.update(
        MASTER_ADDR="127.0.0.1",
        MASTER_PORT=str(port),
        RANK=str(rank),
        LOCAL_RANK=str(rank),
        WORLD_SIZE=str(WORLD),
    )
    torch.set_num_threads(1)
    # Started here, so that both train() calls use it (train leaves a group it did not start).
    dist.init_process_group("gloo", init_method="env://")
    seen: list[tuple[str, int]] = []
    original = FrameDataset.__getitem__

    def recording(self: FrameDataset, row: int) -> object:
        seen.append((self.split.value, row))
        return original(self, row)

    FrameDataset.__getitem__ = recording  # type: ignore[assignment,method-assign]
    first = train(config(root, out, PER_RANK_BATCH, 1), show_progress=False)
    second = train(config(root, out, PER_RANK_BATCH, 2), resume=True, show_progress=False)
    dist.destroy_process_group()
    report = {
        "seen": seen,
        "epochs_run": [first.epochs_run, second.epochs_run],
        "val": [first.last_val_loss, second.last_val_loss],
        "global_batch": second.global_batch,
    }
    (trace / f"rank{rank}.json").write_text(json.dumps(report))


if __name__ == "__main__":
    r, p, d, o, t = sys.argv[1:6]
    main(int(r), int(p), Path(d), Path(o), Path(t))
