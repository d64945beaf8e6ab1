"""Benchmark of ``acq curate``: frames per second per worker, against the codec floor.

The floor is what the same frames cost to decode, crop, resize and PNG-encode alone (the
``dataset.images`` calls curation makes, nothing else), measured in the same run with the same
number of processes. Curation adds hashing the source, reading and decoding every stream,
clock fits, filtering, resampling, the per-clip cache and the shards. Done means a ratio to the
floor of at least 0.85 with one worker and 0.8 per worker with two (``GOALS``).

Each worker count runs on the local process pool and on Ray (``--executors``): a local Ray of
that many CPUs, started before the clock starts and stopped after (its start-up is not timed;
the first task on each Ray worker imports curation, as each pool worker does, and is). The
scaling figure is total frames/s at 2 workers over total frames/s at 1, per executor; done
means >= 1.7 on 2 cores.

Run: ``.venv/bin/python bench/curate.py`` (simulates 960×540 sessions into a temporary folder;
``--sessions DIR`` reuses sessions from ``acq simulate``). The machine may be shared and its
speed drifts within seconds: each worker count runs ``--repeat`` rounds (floor, curation, floor,
...), holds each curation against the floors on either side of it, and prints the median and
every round. Figures from one run compare with each other, not with another run's.
"""

from __future__ import annotations

import argparse
import os
import shutil
import statistics
import tempfile
import time
from concurrent.futures import ProcessPoolExecutor
from multiprocessing import get_context
from pathlib import Path
from typing import Any

from dataset.curate import curate_dataset, image_plan
from dataset.images import ImagePlan, process_frame
from schemas.conditions import ClipName
from schemas.dataset import CurationParameters
from schemas.files import sha256_file
from schemas.manifest import ManifestSource, Split, SplitManifest
from sessions.reader import SessionReader


def simulate(directory: Path, clips: int, seconds: float) -> list[Path]:
    """``clips`` simulated 960×540 sessions of ``seconds`` each."""
    from acquisition.sim import simulate_clip
    from acquisition.simulate import write_simulated_session

    paths = []
    for i in range(clips):
        name = ClipName.parse(f"C_M1_T1_{i + 1:02d}")
        path = directory / f"{name.name}.mcap"
        if not path.exists():
            clip = simulate_clip(name, seed=0, clip_seconds=seconds, image_size=(960, 540))
            write_simulated_session(clip, path)
        paths.append(path)
    return paths


#: The ratio to the floor that done means, per worker count (2 for any larger count).
GOALS = {1: 0.85, 2: 0.8}

_BARRIER: Any = None


def _set_barrier(barrier: Any) -> None:
    global _BARRIER  # noqa: PLW0603 (one per floor process)
    _BARRIER = barrier


def floor_worker(paths: list[Path], params: CurationParameters) -> tuple[int, float]:
    """(frames, seconds) to decode, crop, resize and encode these sessions' frames alone.

    The frames are read first (not timed); all floor processes then start together.
    """
    jobs: list[tuple[Path, int, str, bytes, ImagePlan]] = []
    for path in paths:
        with SessionReader(path) as reader:
            info = reader.info
            cam = reader.read_arrays(images=True).camera
        plan = image_plan(params, info, int(cam.width[0]), int(cam.height[0]))
        jobs.extend(
            (path, i, fmt, data, plan)
            for i, (fmt, data) in enumerate(zip(cam.formats, cam.images, strict=True))
        )
    _BARRIER.wait()
    t0 = time.perf_counter()
    for path, i, fmt, data, plan in jobs:
        process_frame(data, fmt, plan, f"{path}: frame {i}")
    return len(jobs), time.perf_counter() - t0


def floor_fps(paths: list[Path], params: CurationParameters, workers: int) -> float:
    """Floor frames per second per worker, ``workers`` processes running at once, each with
    its share of the sessions (as the curation workers get them)."""
    ctx = get_context("spawn")  # so that curation starts its own fork server, as the CLI does
    barrier = ctx.Barrier(workers)
    shares = [paths[w::workers] for w in range(workers)]
    with ProcessPoolExecutor(
        workers, mp_context=ctx, initializer=_set_barrier, initargs=(barrier,)
    ) as pool:
        results = list(pool.map(floor_worker, shares, [params] * workers))
    return sum(frames / seconds for frames, seconds in results) / workers


def curate_fps(
    paths: list[Path], params: CurationParameters, workers: int, tmp: Path, executor: str
) -> float:
    """Curation frames per second per worker, whole run (cache, shards and info included),
    on the local pool (``process``) or on a local Ray of ``workers`` CPUs (``ray``)."""
    root = paths[0].parent
    manifest = SplitManifest(
        sessions_root=str(root),
        splits={
            Split.TRAIN: [
                ManifestSource(
                    clip=p.stem,
                    path=p.name,
                    sha256=sha256_file(p),
                )
                for p in paths
            ]
        },
    )
    manifest_path = tmp / f"manifest-{workers}.json"
    manifest_path.write_text(manifest.model_dump_json())
    out = tmp / f"dataset-{executor}-{workers}"
    shutil.rmtree(out, ignore_errors=True)  # an earlier round's: it would be reused, not curated
    if executor == "process":
        t0 = time.perf_counter()
        info = curate_dataset(manifest_path, out, params, workers=workers)
        wall = time.perf_counter() - t0
    else:
        from dataset.ray_executor import RayBackend, ray_session

        with ray_session(num_cpus=workers), RayBackend() as backend:
            t0 = time.perf_counter()
            info = curate_dataset(manifest_path, out, params, executor=backend)
            wall = time.perf_counter() - t0
    return info.splits[Split.TRAIN].rows / wall / workers


def main() -> None:
    """Parse arguments, prepare sessions, print floor and curation figures for 1 and 2 workers."""
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument(
        "--sessions", type=Path, default=None, help="Keep sessions here (simulated if missing)."
    )
    parser.add_argument("--clips", type=int, default=2, help="Sessions to simulate (even).")
    parser.add_argument("--seconds", type=float, default=10.0, help="Length of each, s.")
    parser.add_argument("--workers", type=int, nargs="+", default=[1, 2])
    parser.add_argument(
        "--executors", nargs="+", default=["process", "ray"], choices=["process", "ray"]
    )
    parser.add_argument(
        "--repeat",
        type=int,
        default=3,
        help="Rounds per worker count: floor, curation, floor, curation, ... floor; each "
        "curation against the floors on either side of it, the median reported.",
    )
    args = parser.parse_args()
    params = CurationParameters()  # the default: tissue crop, 224×224, interp
    with tempfile.TemporaryDirectory() as tmp_name:
        tmp = Path(tmp_name)
        where = args.sessions if args.sessions is not None else tmp
        where.mkdir(parents=True, exist_ok=True)
        t0 = time.perf_counter()
        paths = simulate(where, args.clips, args.seconds)
        print(
            f"{len(paths)} sessions of {args.seconds:.0f} s at 960x540 ready in "
            f"{time.perf_counter() - t0:.1f} s; load {os.getloadavg()[0]:.2f}"
        )
        total: dict[tuple[str, int], float] = {}
        floors: dict[int, float] = {}
        for workers in args.workers:
            # Floors between curations: the machine may be shared and its speed drifts, so
            # each curation is held against the floors measured just before and just after it.
            floor_runs = [floor_fps(paths, params, workers)]
            runs: dict[str, list[float]] = {ex: [] for ex in args.executors}
            ratios: dict[str, list[float]] = {ex: [] for ex in args.executors}
            for _ in range(args.repeat):
                fps = {ex: curate_fps(paths, params, workers, tmp, ex) for ex in args.executors}
                floor_runs.append(floor_fps(paths, params, workers))
                around = (floor_runs[-2] + floor_runs[-1]) / 2
                for ex, value in fps.items():
                    runs[ex].append(value)
                    ratios[ex].append(value / around)
            floor = statistics.median(floor_runs)
            floors[workers] = floor * workers
            print(
                f"{workers} worker(s): floor {floor:6.1f} frames/s per worker, median "
                f"(decode+crop+resize+encode; {', '.join(f'{f:.1f}' for f in floor_runs)}); "
                f"load {os.getloadavg()[0]:.2f}"
            )
            for ex in args.executors:
                value = statistics.median(runs[ex])
                ratio = statistics.median(ratios[ex])
                total[ex, workers] = value * workers
                print(
                    f"  {ex:7s}: curation {value:6.1f} frames/s per worker, "
                    f"{value * workers:6.1f} in all; ratio to floor {ratio:.2f}, median "
                    f"({', '.join(f'{r:.2f}' for r in ratios[ex])}; "
                    f"goal: >= {GOALS.get(workers, GOALS[2]):.2f})"
                )
        if 1 in args.workers and 2 in args.workers:
            print(
                f"floor  : 2 workers / 1 worker = {floors[2] / floors[1]:.2f} "
                "(what the machine gives two processes now)"
            )
            for ex in args.executors:
                print(
                    f"{ex:7s}: 2 workers / 1 worker = {total[ex, 2] / total[ex, 1]:.2f} "
                    "(goal: >= 1.7 on 2 cores)"
                )


if __name__ == "__main__":
    main()
