"""Benchmark of ``acq simulate``: simulated seconds per wall second, against the floor.

The floor is what the same run spends rendering and PNG-encoding the frames alone; the rest is
physics, message serialisation and writing. Run: ``.venv/bin/python bench/simulate.py``.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

from acquisition.sim import simulate_clip
from acquisition.simulate import write_simulated_session
from schemas.conditions import ClipName


def run(size: tuple[int, int], seconds: float, seed: int) -> None:
    """Simulate and write one clip at ``size``; print its figures."""
    clip_name = ClipName.parse("C_M1_T1_01")
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        clip = simulate_clip(clip_name, seed=seed, clip_seconds=seconds, image_size=size)
        t1 = time.perf_counter()
        stats = write_simulated_session(clip, Path(tmp) / "C_M1_T1_01.mcap")
        t2 = time.perf_counter()
        mb = stats.path.stat().st_size / 1e6
    wall = t2 - t0
    floor = stats.render_s + stats.encode_s
    print(
        f"{size[0]}x{size[1]}, {seconds:.0f} s clip: {seconds / wall:6.2f} simulated s per wall s "
        f"(physics {t1 - t0:.2f} s, writing {t2 - t1:.2f} s, total {wall:.2f} s)\n"
        f"    floor: render {stats.render_s:.2f} s + PNG encode {stats.encode_s:.2f} s "
        f"= {floor:.2f} s for {stats.frames} frames "
        f"({1000 * stats.render_s / stats.frames:.1f} + {1000 * stats.encode_s / stats.frames:.1f} "
        f"ms/frame); total / floor = {wall / floor:.2f}; "
        f"{stats.messages} messages, {mb:.1f} MB"
    )


def main() -> None:
    """Parse arguments and run both sizes."""
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--seconds", type=float, default=20.0)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    for size in ((960, 540), (320, 180)):
        run(size, args.seconds, args.seed)


if __name__ == "__main__":
    main()
