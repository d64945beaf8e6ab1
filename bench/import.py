"""Benchmark of ``acq import rosbag``: bag-seconds imported per wall second, against the floor.

The bag is study-style (ROS 1, dVRK 1.7 names): ``--seconds`` (60) of two 960×540 JPEG cameras
at 30 Hz, a 1 kHz force sensor stamped 0, and the dVRK's ten topics at 100 Hz (joints and jaw,
measured and desired, pose, base-oriented twist, wrench, body and spatial Jacobians). Values are
smooth synthetic signals; the frames are a few pre-encoded JPEGs of textured noise, about the
size of the study's.

The floor is reading the bag alone with ``rosbags`` in the same run: every message of the
topics the import uses, deserialised (``AnyReader.messages`` + ``deserialize``), nothing else.
The import adds the conversions, the twist rotation, the session writer's JSON and zstd chunks,
and the bag's sha256. Goal: import ≥ 0.8 of the floor. Also printed: reading without
deserialising (raw bytes), for scale.

Run: ``.venv/bin/python bench/import.py [--seconds 60] [--keep DIR]``. The machine may be
shared: figures from one run compare with each other, not with another run's.
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time
from pathlib import Path

import cv2
import numpy as np
from rosbags.highlevel import AnyReader

from acquisition.importers.export import DVRK17_JOINT_NAMES, BagSink
from acquisition.importers.rosbag_import import import_bag

ARM = "PSM2"


def _frames(n: int, width: int = 960, height: int = 540) -> list[bytes]:
    rng = np.random.default_rng(0)
    out = []
    base = cv2.resize(
        rng.integers(0, 255, (height // 8, width // 8, 3), dtype=np.uint8), (width, height)
    )
    for i in range(n):
        noise = rng.integers(0, 24, (height, width, 3), dtype=np.uint8)
        img = cv2.add(np.roll(base, 7 * i, axis=1), noise)
        ok, buf = cv2.imencode(".jpg", img, [cv2.IMWRITE_JPEG_QUALITY, 90])
        if not ok:
            raise RuntimeError("JPEG encode failed")
        out.append(bytes(buf))
    return out


def make_bag(path: Path, seconds: float) -> tuple[int, int]:
    """Write the benchmark bag; returns (messages, bytes)."""
    sink = BagSink(path, "ros1", chunk_bytes=768 * 1024)
    f = sink.factory
    frames = _frames(16)
    t0 = 1_700_000_000_000_000_000
    dvrk0 = 1234.5
    n = 0
    force_period, dvrk_period, cam_period = 1_000_000, 10_000_000, 33_333_333
    end = int(seconds * 1e9)
    next_dvrk, next_cam, k_cam = 0, 0, 0
    wrench_t = "geometry_msgs/msg/WrenchStamped"
    js_t, pose_t = "sensor_msgs/msg/JointState", "geometry_msgs/msg/PoseStamped"
    tw_t, mat_t = "geometry_msgs/msg/TwistStamped", "std_msgs/msg/Float64MultiArray"
    img_t = "sensor_msgs/msg/CompressedImage"
    jac = np.arange(36, dtype=np.float64) / 36
    for t in range(0, end, force_period):
        s = t / 1e9
        sink.write(
            "/force_sensor",
            wrench_t,
            f.wrench(None, [np.sin(s), np.cos(s), 0.1], [0, 0, 0]),
            t0 + t,
        )
        n += 1
        if t >= next_dvrk:
            d = dvrk0 + s
            q = [0.1 * np.sin(s + i) for i in range(6)]
            q[2] = 0.1 + 0.01 * np.sin(s)
            for topic in ("state_joint_current", "state_joint_desired"):
                sink.write(
                    f"/dvrk/{ARM}/{topic}",
                    js_t,
                    f.joints(d, DVRK17_JOINT_NAMES, q, q, q),
                    t0 + t + 200_000,
                )
            for topic in ("state_jaw_current", "state_jaw_desired"):
                sink.write(
                    f"/dvrk/{ARM}/{topic}",
                    js_t,
                    f.joints(d, ["jaw"], [0.3], [0.0], [0.01]),
                    t0 + t + 210_000,
                )
            ang = 0.2 * s
            quat = [np.sin(ang / 2), 0.0, 0.0, np.cos(ang / 2)]
            sink.write(
                f"/dvrk/{ARM}/position_cartesian_current",
                pose_t,
                f.pose(d, [0.01, 0.02, -0.1], quat),
                t0 + t + 220_000,
            )
            sink.write(
                f"/dvrk/{ARM}/twist_body_current",
                tw_t,
                f.twist(d, [0.001, 0.0, 0.0], [0.0, 0.0, 0.2]),
                t0 + t + 230_000,
            )
            sink.write(
                f"/dvrk/{ARM}/wrench_body_current",
                wrench_t,
                f.wrench(d, [0.1, 0.2, 0.3], [0, 0, 0]),
                t0 + t + 240_000,
            )
            for topic in ("jacobian_body", "jacobian_spatial"):
                sink.write(f"/dvrk/{ARM}/{topic}", mat_t, f.matrix(jac, 6, 6), t0 + t + 250_000)
            n += 10
            next_dvrk += dvrk_period
        if t >= next_cam:
            data = frames[k_cam % len(frames)]
            for side in ("left", "right"):
                sink.write(
                    f"/camera/{side}/image_color/compressed",
                    img_t,
                    f.image(2.0 + s, data, "jpeg"),
                    t0 + t + 5_000_000,
                )
            n += 2
            k_cam += 1
            next_cam += cam_period
    sink.close()
    return n, path.stat().st_size


def floor(path: Path, topics: set[str] | None, deserialize: bool) -> float:
    """Seconds to read (and deserialise) every message of ``topics`` with rosbags."""
    start = time.perf_counter()
    with AnyReader([path]) as r:
        conns = [c for c in r.connections if topics is None or c.topic in topics]
        for c, _t, raw in r.messages(connections=conns):
            if deserialize:
                r.deserialize(raw, c.msgtype)
    return time.perf_counter() - start


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=60.0)
    parser.add_argument("--repeat", type=int, default=2, help="Best of N for each figure.")
    parser.add_argument("--keep", type=Path, default=None, help="Folder to keep the bag in.")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory(prefix="bench-import-") as tmp:
        root = args.keep or Path(tmp)
        root.mkdir(parents=True, exist_ok=True)
        bag = root / "C_M1_T1_01.bag"
        if not bag.exists():
            t = time.perf_counter()
            n, size = make_bag(bag, args.seconds)
            print(
                f"bag: {n} messages, {size / 1e6:.0f} MB, {args.seconds:.0f} s; "
                f"made in {time.perf_counter() - t:.1f} s"
            )
        used = {
            "/force_sensor",
            *(
                f"/dvrk/{ARM}/{t}"
                for t in (
                    "state_joint_current",
                    "state_joint_desired",
                    "state_jaw_current",
                    "state_jaw_desired",
                    "position_cartesian_current",
                    "twist_body_current",
                    "wrench_body_current",
                    "jacobian_body",
                )
            ),
            "/camera/left/image_color/compressed",
            "/camera/right/image_color/compressed",
        }
        raw_s = min(floor(bag, used, False) for _ in range(args.repeat))
        floor_s = min(floor(bag, used, True) for _ in range(args.repeat))
        times, cpu = [], []
        for i in range(args.repeat):
            out = root / f"out{i}"
            t = time.perf_counter()
            main_cpu, all_cpu = time.thread_time(), time.process_time()
            import_bag(bag, out)
            times.append(time.perf_counter() - t)
            cpu.append((time.thread_time() - main_cpu, time.process_time() - all_cpu))
            for p in out.iterdir():
                os.unlink(p)
            out.rmdir()
        import_s = min(times)
        sec = args.seconds
        print(f"load: {os.getloadavg()[0]:.2f} (1 min), {os.cpu_count()} CPUs")
        print(f"read raw (rosbags, no deserialise): {sec / raw_s:7.1f} bag-s/s ({raw_s:.2f} s)")
        print(
            f"floor: read + deserialise (rosbags): {sec / floor_s:7.1f} bag-s/s ({floor_s:.2f} s)"
        )
        print(
            f"import (acq import rosbag):          {sec / import_s:7.1f} bag-s/s ({import_s:.2f} s)"
        )
        print(f"import / floor: {floor_s / import_s:.2f} (goal >= 0.8)")
        best = cpu[times.index(import_s)]
        print(
            f"import CPU (fastest run): main thread {best[0]:.2f} s, all threads {best[1]:.2f} s "
            "(the floor is one thread)"
        )


if __name__ == "__main__":
    main()
