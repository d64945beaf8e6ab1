"""Benchmark of the estimators: loader throughput, training throughput, online loop rate.

1. Loader: ``FrameDataset`` + ``DataLoader`` samples/s over the same frames, against the floor
   of PNG decoding alone (the image bytes already in memory, ``cv2.imdecode`` only), with 0
   and 2 workers; and with the per-batch normalisation (``prepare_images``) on the CPU too.
   The frames are a real curated split: two 10 s clips simulated at 320×180 and curated to
   224 px in a temporary folder (``--synthetic``: the test suite's synthetic frames instead).
2. Training: optimiser steps of S, V, V+S and the RNN at the default sizes (224 px input,
   ResNet-50, 60-step RNN sequences) on in-memory batches; samples/s, against the floor of the
   same model's forward pass alone (eval mode, no gradient).
3. Loop rate: ``estimators.looprate`` (V+S and RNN online loops beside the bare ResNet-50
   forward), on ONNX Runtime and on ``auto`` (the bf16 path where the CPU has it).

Run from the repository root::

    .venv/bin/python bench/estimators.py [--dataset DIR] [--device cuda] [--steps 3]

Without ``--dataset`` a small curated dataset is built in a temporary folder (about a
minute). On a CPU the training batches default to small sizes (``--batch-size``,
``--rnn-batch-size``) so the run stays in minutes; on CUDA to the study's defaults.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

import cv2
import numpy as np
import torch
from torch import nn
from torch.utils.data import DataLoader, Subset

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from estimators.data import FrameDataset, collate_samples, decode_png, loader_worker_init
from estimators.imageinput import prepare_images
from estimators.models import ModelConfig, ModelKind, build_model
from estimators.train import DEFAULTS, loss_fn


def _synthetic_dataset(root: Path, frames: int) -> Path:
    from tests.estimators.fixtures_frames import TinySpec, make_tiny_dataset

    spec = TinySpec(frames_per_clip=max(16, frames // 3), image_px=224, row_group_rows=256)
    return make_tiny_dataset(root, spec)


def _curated_dataset(root: Path, seconds: float) -> Path:
    """A real curated split: two clips simulated at 320×180, curated at 224 px (train)."""
    from dataset.curate import curate_dataset
    from schemas.dataset import CurationParameters
    from schemas.manifest import Split
    from tests.dataset import fixtures_curation as fx

    sessions = root / "sessions"
    clips = ["C_M1_T1_01", "L2_M1_T1_01"]
    for clip in clips:
        fx.write_clip(sessions, clip, seconds=seconds, size=(320, 180))
    manifest = fx.write_manifest(sessions, {Split.TRAIN: clips}, root / "manifest.json")
    out = root / "dataset"
    curate_dataset(manifest, out, CurationParameters(size=224))
    return out


def _decode_floor(raw: list[bytes], repeats: int = 3) -> float:
    """Frames/s of ``cv2.imdecode`` alone over in-memory PNG bytes (best of ``repeats``)."""
    best = 0.0
    for _ in range(repeats):
        t0 = time.perf_counter()
        for b in raw:
            cv2.imdecode(np.frombuffer(b, np.uint8), cv2.IMREAD_COLOR)
        best = max(best, len(raw) / (time.perf_counter() - t0))
    return best


def bench_loader(root: Path, n: int, batch: int, workers: list[int]) -> None:
    """Loader samples/s against PNG decoding alone, on the first ``n`` train frames."""
    ds = FrameDataset(root, "train", image_size=224)
    n = min(n, len(ds))
    raw = [ds.encoded_image(i) for i in range(n)]
    shape = decode_png(raw[0], "first frame").shape
    print(f"loader ({n} frames of {shape[1]}x{shape[0]} PNG from {root}, batch {batch}):")
    cpu = torch.device("cpu")
    for w in workers:
        for normalise in (False, True):
            floor = _decode_floor(raw)  # re-measured beside each run: the machine's load drifts
            fresh = FrameDataset(root, "train", image_size=224)
            loader = DataLoader(
                Subset(fresh, range(n)),
                batch_size=batch,
                num_workers=w,
                worker_init_fn=loader_worker_init,
                collate_fn=collate_samples,
            )
            t0 = time.perf_counter()
            seen = 0
            for b in loader:
                if normalise:
                    prepare_images(b["image"], cpu)
                seen += len(b["force"])
            rate = seen / (time.perf_counter() - t0)
            what = " + batch normalisation" if normalise else ""
            print(
                f"  FrameDataset, {w} worker(s){what:<22}: {rate:8.1f} samples/s  "
                f"({rate / floor:.2f}x the PNG-decode floor of {floor:.1f} frames/s)"
            )


def _inputs(
    kind: ModelKind, batch: int, seq_len: int, dev: torch.device
) -> tuple[torch.Tensor, ...]:
    g = torch.Generator().manual_seed(0)
    if kind is ModelKind.RNN:
        image = torch.randn(batch, seq_len, 3, 224, 224, generator=g)
        state = torch.randn(batch, seq_len, 54, generator=g)
    elif kind is ModelKind.S:
        image, state = torch.empty(batch, 0), torch.randn(batch, 54, generator=g)
    else:
        image, state = (
            torch.randn(batch, 3, 224, 224, generator=g),
            torch.randn(batch, 54, generator=g),
        )
    target = torch.randn(batch, 3, generator=g)
    return image.to(dev), state.to(dev), target.to(dev)


def _sync(dev: torch.device) -> None:
    if dev.type == "cuda":
        torch.cuda.synchronize()


def bench_train(kind: ModelKind, batch: int, steps: int, dev: torch.device, amp: bool) -> None:
    """Training samples/s of one model at the default sizes, against its forward pass alone."""
    seq_len = 60
    model: nn.Module = build_model(ModelConfig(kind=kind)).to(dev)
    image, state, target = _inputs(kind, batch, seq_len, dev)
    opt = torch.optim.Adam(model.parameters(), lr=1e-4)
    dtype = torch.bfloat16 if dev.type == "cuda" else torch.float16

    def train_step() -> None:
        with torch.autocast(dev.type, dtype=dtype, enabled=amp):
            pred = model(image, state)
        loss = loss_fn(pred, target, 1e-3)
        opt.zero_grad(set_to_none=True)
        loss.backward()  # type: ignore[no-untyped-call]
        opt.step()

    model.train()
    train_step()  # warm-up
    _sync(dev)
    t0 = time.perf_counter()
    for _ in range(steps):
        train_step()
    _sync(dev)
    train_rate = steps * batch / (time.perf_counter() - t0)
    model.eval()
    with torch.inference_mode(), torch.autocast(dev.type, dtype=dtype, enabled=amp):
        model(image, state)
        _sync(dev)
        t0 = time.perf_counter()
        for _ in range(steps):
            model(image, state)
        _sync(dev)
    infer_rate = steps * batch / (time.perf_counter() - t0)
    unit = f"sequences of {seq_len}" if kind is ModelKind.RNN else "samples"
    print(
        f"  {kind.value:>3}: train {train_rate:9.2f} {unit}/s  forward alone {infer_rate:9.2f}/s  "
        f"(train/forward {train_rate / infer_rate:.2f}; batch {batch}, {steps} steps)"
    )


def bench_loop_rate(iterations: int, device: str, runtimes: list[str]) -> None:
    """The online loops (``estimators.looprate``) beside the bare ResNet-50 forward."""
    from estimators import looprate

    for runtime in runtimes:
        settings = looprate.LoopSettings(
            iterations=iterations,
            warmup=min(10, iterations),
            device=device,
            runtime=runtime,  # type: ignore[arg-type]
        )
        report = looprate.run_loops(settings)
        print(
            f"loop rate ({iterations} iterations, ResNet-50, 224 px, {report.runtime}, {device}):"
        )
        for r in (report.floor, report.vs, report.rnn):
            print(f"  {r.model:>22}: median {r.median_hz:7.1f} Hz  p95 {r.p95_hz:7.1f} Hz")
        print(
            f"  V+S / RNN median rate ratio: {report.ratio:.2f}; "
            f"V+S latency / bare forward: {report.floor_ratio:.2f}"
        )


def main() -> None:
    """Parse arguments and run the three parts."""
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--dataset", type=Path, help="A curated dataset (default: built here).")
    p.add_argument("--synthetic", action="store_true", help="Synthetic frames, not curated.")
    p.add_argument("--clip-seconds", type=float, default=10.0, help="Per built clip.")
    p.add_argument("--frames", type=int, default=600, help="Frames for the loader part.")
    p.add_argument("--workers", type=int, nargs="+", default=[0, 2])
    p.add_argument("--device", default="cuda" if torch.cuda.is_available() else "cpu")
    p.add_argument("--steps", type=int, default=3, help="Timed training steps per model.")
    p.add_argument("--batch-size", type=int, help="Batch of S, V, V+S (CPU default 8).")
    p.add_argument("--rnn-batch-size", type=int, help="RNN sequences per batch (CPU default 1).")
    p.add_argument("--loop-iterations", type=int, help="Loop-rate iterations (CPU default 100).")
    p.add_argument("--runtimes", nargs="+", default=["onnx", "auto"], help="Loop-rate runtimes.")
    p.add_argument("--skip", nargs="*", default=[], choices=["loader", "train", "loop"])
    args = p.parse_args()
    dev = torch.device(args.device)
    cuda = dev.type == "cuda"
    torch.manual_seed(0)
    print(f"device {dev}; torch {torch.__version__}; {torch.get_num_threads()} CPU threads")
    with tempfile.TemporaryDirectory() as tmp:
        if "loader" not in args.skip:
            if args.dataset is not None:
                root = args.dataset
            elif args.synthetic:
                root = _synthetic_dataset(Path(tmp), args.frames)
            else:
                root = _curated_dataset(Path(tmp), args.clip_seconds)
            bench_loader(root, args.frames, 32, args.workers)
    if "train" not in args.skip:
        print(f"training at default sizes (224 px, ResNet-50, amp {cuda}):")
        for kind in ModelKind:
            study_batch = DEFAULTS[kind][0]
            if kind is ModelKind.RNN:
                batch = args.rnn_batch_size or (study_batch if cuda else 1)
            elif kind is ModelKind.S:
                batch = args.batch_size or (study_batch if cuda else 64)
            else:
                batch = args.batch_size or (study_batch if cuda else 8)
            bench_train(kind, batch, args.steps, dev, amp=cuda)
    if "loop" not in args.skip:
        runtimes = ["torch"] if cuda else args.runtimes
        bench_loop_rate(args.loop_iterations or (1000 if cuda else 100), args.device, runtimes)


if __name__ == "__main__":
    main()
