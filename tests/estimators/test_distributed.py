"""Two CPU processes (gloo on loopback) train like one process with the same global batch.

Each rank records which rows its dataset was asked for; the run directory is written by rank 0
alone; the run resumes under the two processes and its checkpoint loads into one process.

Tolerance of the loss comparison, 1e-3 relative: the BatchNorm layers normalise over the global
batch (estimators.syncbn on CPU), so the two runs differ only by float rounding (gradients
summed across ranks, statistics summed in another order). Adam turns even rounding noise
into a step of ±lr on weights whose true gradient is zero (the biases in front of
BatchNorm), which moves the running means that validation uses: measured 1e-4 on
val_loss, under 1e-7 on train_loss. Per-rank BatchNorm (16 rows each instead of 32) measured
1-8 %, ranks that did not share gradients or saw the same rows would differ more.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

from cli.commands.train_launch import command_args, free_port, torchrun_argv
from estimators.data import FrameDataset
from estimators.models import ModelConfig, ModelKind
from estimators.runs import RunPaths, load_run, predict, read_run_config
from estimators.samplers import RowGroupSampler
from estimators.train import train
from tests.estimators.ddp_rank import PER_RANK_BATCH, WORLD, config

LOSS_RTOL = 1e-3


def _spawn(root: Path, out: Path, trace: Path, timeout_s: float = 240.0) -> None:
    """Run the ranks as plain subprocesses (not multiprocessing, whose resource tracker would
    outlive the test as a child of the test process)."""
    port = str(free_port())
    repo = Path(__file__).resolve().parents[2]
    path = os.pathsep.join([str(repo), os.environ.get("PYTHONPATH", "")])
    env = {**os.environ, "PYTHONPATH": path}
    procs = [
        subprocess.Popen(
            [
                sys.executable,
                "-m",
                "tests.estimators.ddp_rank",
                str(r),
                port,
                str(root),
                str(out),
                str(trace),
            ],
            cwd=repo,
            env=env,
        )
        for r in range(WORLD)
    ]
    try:
        codes = [p.wait(timeout=timeout_s) for p in procs]
    except subprocess.TimeoutExpired:
        pytest.fail(f"the {WORLD} training processes did not finish in {timeout_s} s")
    finally:
        for p in procs:
            if p.poll() is None:
                p.kill()
                p.wait()
    assert codes == [0] * WORLD, f"rank exit codes {codes}"


def _runs(seen: list[list[object]]) -> list[tuple[str, list[int]]]:
    """The trace cut into runs of one split: (split, rows) per training or validation pass."""
    out: list[tuple[str, list[int]]] = []
    for split, row in seen:
        assert isinstance(split, str) and isinstance(row, int)
        if not out or out[-1][0] != split:
            out.append((split, []))
        out[-1][1].append(row)
    return out


@pytest.fixture(scope="module")
def two_rank_run(tiny_dataset: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    base = tmp_path_factory.mktemp("ddp")
    (base / "trace").mkdir()
    _spawn(tiny_dataset, base / "run", base / "trace")
    return base


def test_ranks_see_disjoint_shards_of_each_pass(two_rank_run: Path, tiny_dataset: Path) -> None:
    traces = [json.loads((two_rank_run / "trace" / f"rank{r}.json").read_text()) for r in (0, 1)]
    passes = [_runs(t["seen"]) for t in traces]
    # Epoch 0 (first call), epoch 1 (the resumed call): a train and a val pass each.
    assert [s for s, _ in passes[0]] == [s for s, _ in passes[1]] == ["train", "val"] * 2
    n_train = len(FrameDataset(tiny_dataset, "train", load_images=False))
    n_val = len(FrameDataset(tiny_dataset, "val", load_images=False))
    for (split, rows0), (_, rows1) in zip(passes[0], passes[1], strict=True):
        assert not set(rows0) & set(rows1), f"{split}: ranks shared rows"
        assert len(rows0) == len(rows1)
        total = n_train if split == "train" else n_val
        assert sorted(rows0 + rows1) == list(range(total)), split
    # The two training epochs were shuffled differently but identically on both ranks.
    assert passes[0][0][1] != passes[0][2][1]
    assert traces[0]["val"] == traces[1]["val"]
    assert traces[0]["epochs_run"] == [1, 1]
    assert traces[0]["global_batch"] == WORLD * PER_RANK_BATCH


def test_rank_zero_alone_writes_the_run(two_rank_run: Path) -> None:
    rows = [json.loads(x) for x in RunPaths(two_rank_run / "run").metrics.read_text().splitlines()]
    assert [r["epoch"] for r in rows] == [0, 1]
    assert all(r["global_batch"] == WORLD * PER_RANK_BATCH for r in rows)
    assert read_run_config(two_rank_run / "run").train.world_size == WORLD


def test_losses_match_one_process_with_the_global_batch(
    two_rank_run: Path, tiny_dataset: Path, tmp_path: Path
) -> None:
    single = tmp_path / "single"
    train(config(tiny_dataset, single, WORLD * PER_RANK_BATCH, 2), show_progress=False)

    def read(run: Path) -> list[dict[str, float]]:
        return [json.loads(x) for x in RunPaths(run).metrics.read_text().splitlines()]

    ddp, one = read(two_rank_run / "run"), read(single)
    assert [r["step"] for r in ddp] == [r["step"] for r in one] == [6, 12]
    for key in ("train_loss", "val_loss"):
        np.testing.assert_allclose(
            [r[key] for r in ddp], [r[key] for r in one], rtol=LOSS_RTOL, err_msg=key
        )


def test_checkpoint_continues_in_one_process(
    two_rank_run: Path, tiny_dataset: Path, tmp_path: Path
) -> None:
    run = load_run(two_rank_run / "run", device="cpu")
    pred = predict(run, tiny_dataset, "val", batch_size=32)
    assert np.all(np.isfinite(pred.force_n))
    copy = tmp_path / "copy"
    copy.mkdir()
    for name in ("config.json", "metrics.jsonl", "checkpoints"):
        src = two_rank_run / "run" / name
        if src.is_dir():
            (copy / name).mkdir()
            for f in src.iterdir():
                (copy / name / f.name).write_bytes(f.read_bytes())
        else:
            (copy / name).write_bytes(src.read_bytes())
    cfg = config(tiny_dataset, copy, WORLD * PER_RANK_BATCH, 3)
    resumed = train(cfg, resume=True, show_progress=False)
    assert resumed.epochs_run == 1 and resumed.steps == 18 and resumed.world_size == 1


def test_sampler_shards_trim_training_and_keep_every_validation_row(tiny_dataset: Path) -> None:
    rows = FrameDataset(tiny_dataset, "train", load_images=False).rows
    n = len(rows)
    for world in (3, 5):
        shards = []
        for rank in range(world):
            s = RowGroupSampler(rows, shuffle=True, seed=4, window=2)
            s.shard(rank, world, even=True)
            s.set_epoch(1)
            shards.append(list(s))
            assert len(shards[-1]) == len(s) == n // world
        flat = [i for sh in shards for i in sh]
        assert len(set(flat)) == len(flat) == n - n % world
        whole = RowGroupSampler(rows, shuffle=True, seed=4, window=2)
        whole.set_epoch(1)
        assert set(flat) <= set(whole)
        val = []
        for rank in range(world):
            s = RowGroupSampler(rows, shuffle=False, seed=4)
            s.shard(rank, world, even=False)
            val += list(s)
            assert len(list(s)) == len(s)
        assert sorted(val) == list(range(n))


def test_the_launcher_repeats_the_options_without_nproc() -> None:
    import typer.main

    from cli.app import app

    command = typer.main.get_command(app).commands["train"]  # type: ignore[attr-defined]
    ctx = command.make_context(
        "train",
        ["-d", "ds", "-m", "s", "-o", "out", "--nproc", "2", "--no-amp", "-q", "--seed", "3"],
    )
    args = command_args(command.params, ctx.params)
    assert "--nproc" not in args
    assert args[:6] == ["--dataset", "ds", "--model", "s", "--out", "out"]
    assert "--no-amp" in args and "--quiet" in args and "--resume" not in args
    assert args[args.index("--seed") + 1] == "3"
    argv = torchrun_argv(2, args, 12345)
    assert "--nproc-per-node=2" in argv and "--master-addr=127.0.0.1" in argv
    assert argv[argv.index("-m", 3) + 1 :][:2] == ["cli.commands.train_launch", "train"]


def test_group_batchnorm_keeps_batchnorm_names_and_acts_alone_like_it() -> None:
    from estimators.models import build_model
    from estimators.syncbn import GroupBatchNorm, convert

    torch.manual_seed(0)
    plain = build_model(ModelConfig(kind=ModelKind.S, s_hidden=(64, 64, 32)))
    grouped = build_model(ModelConfig(kind=ModelKind.S, s_hidden=(64, 64, 32)))
    grouped.load_state_dict(plain.state_dict())
    grouped = convert(grouped)
    assert any(isinstance(m, GroupBatchNorm) for m in grouped.modules())
    assert list(grouped.state_dict()) == list(plain.state_dict())
    state = torch.randn(8, 54)
    image = torch.empty(0)
    torch.testing.assert_close(grouped(image, state), plain(image, state))  # no group: plain BN
    plain.load_state_dict(grouped.state_dict())
