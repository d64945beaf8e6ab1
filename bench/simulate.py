"""Benchmark of ``acq simulate``: simulated seconds per wall second, against the floor.

The floor is rendering and PNG-encoding the same frames alone, one after the other in one
thread, timed in a pass of its own beside the run; the run adds physics, message serialisation
and writing (and renders and encodes on a second thread). total / floor is the run's wall time
over the floor's. Run: ``.venv/bin/python bench/simulate.py``.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

from acquisition.sim import simulate_clip
from acquisition.sim.clip import SimulatedClip
from acquisition.simulate import encode_frame, write_simulated_session
from schemas.conditions import ClipName


def _floor(clip: SimulatedClip) -> tuple[float, float]:
    """Seconds to render, and to PNG-encode, every frame of ``clip`` alone (one thread)."""
    render_s = encode_s = 0.0
    for i in range(len(clip.camera.host_receive_ns)):
        t0 = time.perf_counter()
        image = clip.render(i)
        t1 = time.perf_counter()
        encode_frame(image, "png")
        render_s += t1 - t0
        encode_s += time.perf_counter() - t1
    return render_s, encode_s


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
    render_s, encode_s = _floor(clip)
    floor = render_s + encode_s
    print(
        f"{size[0]}x{size[1]}, {seconds:.0f} s clip: {seconds / wall:6.2f} simulated s per wall s "
        f"(physics {t1 - t0:.2f} s, writing {t2 - t1:.2f} s, total {wall:.2f} s)\n"
        f"    floor: render {render_s:.2f} s + PNG encode {encode_s:.2f} s "
        f"= {floor:.2f} s for {stats.frames} frames "
        f"({1000 * render_s / stats.frames:.1f} + {1000 * encode_s / stats.frames:.1f} "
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
