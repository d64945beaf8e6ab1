"""Accuracy of the reduced-precision online path: a trained V+S run's RMSE in bf16 against fp32.

Scores the run's checkpoint on a split of a curated dataset twice, frame by frame as the
online loop does (uint8 crop in, normalisation in the graph): once in fp32 (eager torch), once
on the ``bf16`` runtime (TorchScript frozen under bfloat16 autocast, ``estimators.online``),
and prints both RMSEs (N, over fx, fy, fz) and their relative difference (goal < 1 %). Needs a
CPU with AMX or AVX-512-BF16. Run::

    .venv/bin/python bench/bf16_rmse.py --run demo-out/runs/vs --dataset demo-out/dataset
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from estimators.data import FrameDataset
from estimators.online import VsStep, bf16_supported, make_infer
from estimators.runs import load_run


def main() -> None:
    """Parse arguments, score both ways, print the figures."""
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--run", type=Path, required=True, help="A trained V+S run directory.")
    p.add_argument("--dataset", type=Path, required=True)
    p.add_argument("--split", default="test_seen")
    p.add_argument("--frames", type=int, default=600, help="Rows scored (evenly spaced).")
    args = p.parse_args()
    if not bf16_supported():
        print("bf16: this CPU lacks amx_bf16 and avx512_bf16; nothing to compare")
        return
    run = load_run(args.run, device="cpu")
    cfg = run.config.train
    ds = FrameDataset(
        args.dataset,
        args.split,
        image_size=cfg.model.image_size,
        ablate=cfg.ablate,
        normalisation=run.normalisation,
    )
    rows = np.unique(np.linspace(0, len(ds) - 1, min(args.frames, len(ds))).astype(int))
    step = VsStep(run.model.eval())
    first = ds[int(rows[0])]
    examples = (first["image"].numpy()[None], first["state"].numpy()[None])
    paths = {
        "fp32": make_infer(step, examples, ["image", "state"], ["force"], "torch"),
        "bf16": make_infer(step, examples, ["image", "state"], ["force"], "bf16"),
    }
    truth = ds.rows.force_n[rows]
    preds = {name: np.zeros((len(rows), 3), np.float32) for name in paths}
    seconds = dict.fromkeys(paths, 0.0)
    for k, row in enumerate(rows.tolist()):
        sample = ds[row]
        image, state = sample["image"].numpy()[None], sample["state"].numpy()[None]
        for name, infer in paths.items():
            t0 = time.perf_counter()
            z = infer(image, state)[0]
            seconds[name] += time.perf_counter() - t0
            preds[name][k] = run.normalisation.force_n(z[0])
    rmse = {n: float(np.sqrt(np.mean((preds[n] - truth) ** 2))) for n in preds}
    rel = abs(rmse["bf16"] - rmse["fp32"]) / rmse["fp32"]
    gap = float(np.sqrt(np.mean((preds["bf16"] - preds["fp32"]) ** 2)))
    print(
        f"{args.run} on {args.split} ({len(rows)} frames, {cfg.model.backbone} "
        f"{cfg.model.image_size} px), torch {torch.__version__}:"
    )
    for name in paths:
        ms = 1e3 * seconds[name] / len(rows)
        print(f"  {name}: RMSE {rmse[name]:.4f} N   ({ms:.2f} ms a frame)")
    print(f"  |RMSE bf16 - RMSE fp32| / RMSE fp32 = {100 * rel:.3f} %  (goal < 1 %)")
    print(f"  RMS of bf16 - fp32 predictions: {gap:.4f} N")


if __name__ == "__main__":
    main()
