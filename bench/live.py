"""Benchmark of live estimation (``acq live --simulated``) against plain recording.

In one run, on the simulated rig at nominal rates (Net F/T 1 kHz, dVRK 200 Hz, camera 30 Hz
at 960×540, PNG level 1):

1. ``acq record`` as is for ``--seconds``: per stream recorded vs nominal, losses counted.
2. Floor: the run's online predictor alone on a 960×540 frame (``--model-threads`` threads),
   per-call latency p50/p99 over ``--calls`` calls.
3. ``acq live`` with the run for ``--seconds``: the same, plus the share of frames estimated,
   skipped, and frame-arrival → estimate latency p50/p99.

The machine's load average is printed before and after: on a shared machine every figure
depends on it. Run: ``.venv/bin/python -P bench/live.py --run runs/vs --seconds 30`` (``-P``:
so that ``bench/estimators.py`` does not shadow the ``estimators`` package).
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np
import psutil

from acquisition.clock import HostClock
from acquisition.fakes.rig import SimulatedRig, simulated_rig_config
from acquisition.recorder import RecordingResult, record_session
from cli.live.engine import LiveEstimator
from cli.live.predictor import load_live_predictor
from schemas import topics
from schemas.conditions import ClipName
from sessions.reader import SessionReader

CLIP = ClipName.parse("C_M1_T1_01")
SIZE = (960, 540)


def _load() -> str:
    return " ".join(f"{v:.1f}" for v in psutil.getloadavg())


def _record(out: Path, seconds: float, estimator: LiveEstimator | None) -> RecordingResult:
    rig = simulated_rig_config()
    with SimulatedRig.for_recording(CLIP, 0, rig, SIZE, duration_s=seconds, free_ports=True) as sim:
        clock = HostClock()
        return record_session(
            sim.rig_config,
            clip=CLIP,
            out_dir=out,
            duration_s=seconds,
            geometry=sim.clip.geometry,
            simulated=True,
            simulation_truth=sim.truth,
            clock=clock,
            extra_streams=sim.recording_streams(clock),
            handle_signals=False,
            attach=[estimator.attach] if estimator is not None else [],
        )


def _report(name: str, result: RecordingResult, seconds: float) -> None:
    print(f"{name}: {result.elapsed_s:.1f} s")
    for spec in topics.TOPICS:
        if not spec.required:
            continue
        got = result.written.get(spec.topic, 0)
        nominal = spec.rate_hz * result.elapsed_s
        print(f"  {spec.topic:28s} {got:7d} of ~{nominal:7.0f} ({got / nominal:6.1%})")
    for s in result.streams:
        print(f"  {s.stream}: received {s.received}, dropped {s.dropped}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--run", type=Path, required=True)
    parser.add_argument("--seconds", type=float, default=30.0)
    parser.add_argument("--calls", type=int, default=30)
    parser.add_argument("--runtime", default="onnx")
    parser.add_argument("--model-threads", type=int, default=1)
    args = parser.parse_args()
    print(f"load average at start: {_load()} ({psutil.cpu_count()} cores)")
    with tempfile.TemporaryDirectory() as tmp:
        plain = _record(Path(tmp) / "record", args.seconds, None)
        _report("acq record", plain, args.seconds)
        print(f"load average: {_load()}")
        with SessionReader(plain.path) as reader:
            info = reader.info
        loaded = load_live_predictor(args.run, info, args.runtime, args.model_threads)
        frame = np.random.default_rng(0).integers(0, 255, (SIZE[1], SIZE[0], 3), np.uint8)
        state = np.zeros(54, np.float32)
        lat = []
        for _ in range(args.calls):
            t0 = time.perf_counter()
            loaded.predict(frame, state)
            lat.append(time.perf_counter() - t0)
        p50, p99 = np.percentile(lat, [50, 99]) * 1e3
        print(
            f"floor: {loaded.label} ({loaded.runtime}, {args.model_threads} thread(s)) "
            f"alone: p50 {p50:.1f} ms, p99 {p99:.1f} ms per frame"
        )
        est = LiveEstimator(
            loaded.predict,
            model=loaded.label,
            runtime=loaded.runtime,
            prepare_state=loaded.prepare_state,
        )
        result = _record(Path(tmp) / "live", args.seconds, est)
        _report("acq live", result, args.seconds)
        lp50, lp99 = est.latency_percentiles_s()
        share = est.estimated / est.frames if est.frames else 0.0
        print(
            f"  /estimate/wrench: {est.estimated} of {est.frames} frames ({share:.1%}), "
            f"{est.skipped} skipped; latency p50 "
            f"{(lp50 or 0) * 1e3:.1f} ms, p99 {(lp99 or 0) * 1e3:.1f} ms"
        )
    print(f"load average at end: {_load()}")


if __name__ == "__main__":
    main()
