"""Benchmark of ``acq simulate``: simulated seconds per wall second, against the floor.

The floor is rendering and PNG-encoding the same frames alone, one after the other in one
thread, with the encoder the writer uses, timed in a pass of its own beside the run; the run
adds physics, message serialisation and writing (and renders and encodes on two threads beside
them). total / floor is the run's wall time over the floor's. On a shared machine whose load
changes from second to second, ``--repeat N`` alternates N runs with N floor passes and takes
the fastest of each (the load only ever slows a pass down). The run's CPU time (all threads) is
printed beside its wall time. Run: ``.venv/bin/python bench/simulate.py --seconds 10``.
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time
from pathlib import Path

from acquisition.encoding import encode_image
from acquisition.sim import simulate_clip
from acquisition.sim.clip import SimulatedClip
from acquisition.simulate import WriteStats, write_simulated_session
from schemas.conditions import ClipName

CLIP = ClipName.parse("C_M1_T1_01")


def _floor(clip: SimulatedClip) -> tuple[float, float]:
    """Seconds to render, and to PNG-encode, every frame of ``clip`` alone (one thread)."""
    render_s = encode_s = 0.0
    for i in range(len(clip.camera.host_receive_ns)):
        t0 = time.perf_counter()
        image = clip.render(i)
        t1 = time.perf_counter()
        encode_image(image, "png")
        render_s += t1 - t0
        encode_s += time.perf_counter() - t1
    return render_s, encode_s


Run = tuple[float, float, float, WriteStats, float, SimulatedClip]


def _run(size: tuple[int, int], seconds: float, seed: int) -> Run:
    """One run: physics s, writing s, CPU s, its stats, the file's MB and the clip."""
    with tempfile.TemporaryDirectory() as tmp:
        c0, t0 = time.process_time(), time.perf_counter()
        clip = simulate_clip(CLIP, seed=seed, clip_seconds=seconds, image_size=size)
        t1 = time.perf_counter()
        stats = write_simulated_session(clip, Path(tmp) / f"{CLIP.name}.mcap")
        t2, c2 = time.perf_counter(), time.process_time()
        mb = stats.path.stat().st_size / 1e6
    return t1 - t0, t2 - t1, c2 - c0, stats, mb, clip


def run(size: tuple[int, int], seconds: float, seed: int, repeat: int) -> None:
    """Simulate and write one clip at ``size`` (``repeat`` times, beside as many floor
    passes); print its figures."""
    runs: list[Run] = []
    floors: list[tuple[float, float]] = []
    for _ in range(max(1, repeat)):
        runs.append(_run(size, seconds, seed))
        floors.append(_floor(runs[-1][5]))  # the run's clip: its static scene is built
    physics, writing, cpu, stats, mb, _ = min(runs, key=lambda r: r[0] + r[1])
    wall = physics + writing
    render_s, encode_s = min(floors, key=sum)
    floor = render_s + encode_s
    walls = ", ".join(f"{r[0] + r[1]:.2f}" for r in runs)
    print(
        f"{size[0]}x{size[1]}, {seconds:.0f} s clip: {seconds / wall:6.2f} simulated s per wall s "
        f"(physics {physics:.2f} s, writing {writing:.2f} s, total {wall:.2f} s, "
        f"CPU {cpu:.2f} s; runs {walls} s)\n"
        f"    floor: render {render_s:.2f} s + PNG encode {encode_s:.2f} s "
        f"= {floor:.2f} s for {stats.frames} frames "
        f"({1000 * render_s / stats.frames:.1f} + {1000 * encode_s / stats.frames:.1f} "
        f"ms/frame); total / floor = {wall / floor:.2f}; "
        f"{stats.messages} messages, {mb:.1f} MB; load {os.getloadavg()[0]:.2f}"
    )


def main() -> None:
    """Parse arguments and run both sizes."""
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--seconds", type=float, default=20.0)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--repeat", type=int, default=1, help="runs and floor passes, each")
    args = parser.parse_args()
    for size in ((960, 540), (320, 180)):
        run(size, args.seconds, args.seed, args.repeat)


if __name__ == "__main__":
    main()
