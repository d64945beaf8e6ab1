"""A rig of separate processes: ``acq fake rig`` serves every fake of one clip on its own
endpoint and writes the rig TOML; recording from that TOML in this process gets every stream
at its nominal rate with nothing lost. Net CANbus across processes needs SocketCAN ``vcan``."""

from __future__ import annotations

import os
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import pytest
from mcap.reader import make_reader

from acquisition.fakes.network_rig import rig_toml, vcan_available
from acquisition.fakes.rig import simulated_rig_config
from acquisition.recorder import record_session
from schemas import topics
from schemas.conditions import ClipName
from schemas.rig import load_rig_config, parse_rig_config

CLIP = ClipName.parse("C_M1_T1_07")
ROOT = Path(__file__).resolve().parents[2]
SECONDS = 4.0


def _start_fake_rig(rig_file: Path, *extra: str) -> subprocess.Popen[str]:
    env = {
        **os.environ,
        "PYTHONPATH": os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")]),
    }
    command = [sys.executable, "-c", "from cli.app import main; main()", "fake", "rig"]
    args = ["--clip", CLIP.name, "--clip-seconds", "3", "--size", "160x90"]
    return subprocess.Popen(
        [*command, *args, "--write-rig", str(rig_file), *extra],
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )


def _fake_rig(tmp_path: Path, *extra: str) -> Iterator[Path]:
    rig_file = tmp_path / "rig.toml"
    proc = _start_fake_rig(rig_file, *extra)
    try:
        deadline = time.monotonic() + 180
        while not rig_file.exists():
            if proc.poll() is not None:
                out = proc.stdout.read() if proc.stdout else ""
                pytest.fail(f"acq fake rig exited ({proc.returncode}): {out}")
            assert time.monotonic() < deadline, "acq fake rig wrote no rig file"
            time.sleep(0.1)
        yield rig_file
    finally:
        proc.terminate()
        proc.wait(30)
        if proc.stdout is not None:
            proc.stdout.close()


def _record_and_check(rig_file: Path, out: Path) -> None:
    rig = load_rig_config(rig_file)
    assert rig.camera.driver == "opencv" and str(rig.camera.source).startswith("http://127.0.0.1:")
    result = record_session(
        rig,
        clip=CLIP,
        out_dir=out,
        duration_s=SECONDS,
        rig_toml=rig_file.read_bytes(),
        handle_signals=False,
    )
    counts: dict[str, int] = {}
    with result.path.open("rb") as f:
        for _, channel, _ in make_reader(f).iter_messages():
            counts[channel.topic] = counts.get(channel.topic, 0) + 1
    streams = {s.stream: s for s in result.streams}
    for role in ("force_sensor", "psm", "camera"):
        assert (streams[role].rejected, streams[role].dropped) == (0, 0), streams[role]
    nominal = {
        topics.FORCE: 1000.0,
        topics.PSM_MEASURED_JS: 200.0,
        topics.PSM_JACOBIAN: 200.0,
        topics.PSM_MEASURED_CF: 200.0,
        topics.CAMERA_IMAGE: 30.0,
    }
    for topic, rate in nominal.items():
        # Every sample sent while recording arrives (dropped == 0 above), so the count is the
        # nominal rate over the session (more: what queued while the devices opened).
        assert counts.get(topic, 0) >= 0.7 * rate * result.elapsed_s, (topic, counts)
    assert counts[topics.PSM_JACOBIAN] == counts[topics.PSM_MEASURED_JS]
    # One wrench per period; the session may start or end between a period's measured_js and
    # its measured_cs, so each end can cost one of the pair.
    assert abs(counts[topics.PSM_MEASURED_JS] - counts[topics.PSM_MEASURED_CF]) <= 1
    for topic in topics.REQUIRED_TOPICS:
        assert counts.get(topic, 0) > 0, topic


def test_fake_rig_and_record_from_its_toml(tmp_path: Path) -> None:
    for rig_file in _fake_rig(tmp_path):
        _record_and_check(rig_file, tmp_path / "sessions")


@pytest.mark.skipif(
    not vcan_available("vcan0"),
    reason="no SocketCAN vcan0 in this kernel/container (ip link add dev vcan0 type vcan)",
)
def test_fake_rig_with_net_canbus_over_vcan(tmp_path: Path) -> None:
    for rig_file in _fake_rig(tmp_path, "--force-sensor", "netcan", "--channel", "vcan0"):
        _record_and_check(rig_file, tmp_path / "sessions")


def test_rig_toml_round_trips() -> None:
    rig = simulated_rig_config()
    again = parse_rig_config(__import__("tomllib").loads(rig_toml(rig, "a comment")))
    assert again == rig
