"""``acq fake`` refuses a bad rate before simulating, reports rate changes and stops cleanly on
SIGTERM; ``acq record --simulated`` takes the same fault options."""

from __future__ import annotations

import os
import re
import selectors
import signal
import subprocess
import sys
import time
import urllib.request
from pathlib import Path

import typer
from typer.testing import CliRunner

from cli.commands import fake, record

runner = CliRunner()


def app() -> typer.Typer:
    a = typer.Typer()
    record.register(a)
    fake.register(a)
    return a


def test_fake_netft_refuses_a_rate_above_7000_before_simulating() -> None:
    result = runner.invoke(app(), ["fake", "netft", "--rate", "8000", "--clip-seconds", "1"])
    assert result.exit_code == 2
    assert "simulating C_M1" not in result.output and "7000" in result.output


def _line(proc: subprocess.Popen[str], pattern: str, timeout_s: float) -> re.Match[str]:
    """The first stdout line matching ``pattern`` within ``timeout_s``."""
    assert proc.stdout is not None
    sel = selectors.DefaultSelector()
    sel.register(proc.stdout, selectors.EVENT_READ)
    deadline = time.monotonic() + timeout_s
    seen = []
    while time.monotonic() < deadline:
        if sel.select(timeout=0.2):
            line = proc.stdout.readline()
            seen.append(line)
            if match := re.search(pattern, line):
                return match
            if not line:
                break
    raise AssertionError(f"no line matching {pattern!r} in {seen!r}")


def test_fake_netft_shows_a_changed_rate_and_stops_on_sigterm_without_a_traceback() -> None:
    root = Path(__file__).resolve().parents[3]
    env = {**os.environ, "PYTHONPATH": str(root)}
    argv = [sys.executable, "-c", "from cli.app import main; main()", "fake", "netft"]
    argv += ["--port", "0", "--http-port", "0", "--tcp-port", "0", "--clip-seconds", "1"]
    proc = subprocess.Popen(
        argv, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env, cwd=root
    )
    try:
        started = _line(proc, r"HTTP (\d+), .* (\d+) Hz", 60.0)
        assert started.group(2) == "1000"
        url = f"http://127.0.0.1:{started.group(1)}/comm.cgi?comrdtrate=500&comrdtbsiz=1"
        opener = urllib.request.build_opener(urllib.request.ProxyHandler({}))
        with opener.open(url, timeout=5.0) as resp:
            resp.read()
        _line(proc, r"now at 500 Hz", 5.0)
        proc.send_signal(signal.SIGTERM)
        out, err = proc.communicate(timeout=10.0)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == 0, err
    assert "stopped" in out and "Traceback" not in err


def test_record_simulated_takes_the_fault_options(tmp_path: Path) -> None:
    args = ["record", "--simulated", "--clip", "C_M1_T1_02", "--duration", "1.5"]
    args += ["--out", str(tmp_path), "--size", "64x36", "--quiet", "--garbage-hz", "40"]
    args += ["--fault-device", "force_sensor"]
    result = runner.invoke(app(), args)
    assert result.exit_code == 0, result.output
    # The summary line, not an event that names the device (a resynchronised sequence, say).
    summary = re.search(r"force_sensor: received \d+, rejected (\d+)", result.output)
    assert summary is not None, result.output
    assert int(summary.group(1)) > 0


def test_fault_options_without_simulated_are_refused(tmp_path: Path) -> None:
    rig = tmp_path / "rig.toml"
    rig.write_text("")
    args = ["record", "--rig", str(rig), "--clip", "C_M1_T1_02", "--out", str(tmp_path)]
    result = runner.invoke(app(), [*args, "--garbage-hz", "5"])
    assert result.exit_code == 2 and "--simulated" in result.output
