"""A full disk ends writing with one ``SessionWriteError`` line naming the file and the free
space; the ``.partial`` stays readable and ``acq record``/``acq recover`` exit 3 (acquisition).

Two ways to fill a disk: an injected ``ENOSPC`` from the writer's file (always runs), and a real
2 MiB tmpfs (runs as root only, where ``mount`` is allowed).
"""

from __future__ import annotations

import errno
import io
import os
import shutil
import subprocess
import sys
import warnings
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
from typer.testing import CliRunner

from cli.app import app
from sessions.errors import SessionWriteError
from sessions.reader import SessionReader
from sessions.recover import recover_session
from tests.sessions.test_recover import write_session

ROOT = Path(__file__).resolve().parents[2]


class _SmallDisk(io.FileIO):
    """A file on a disk with ``room`` bytes left: a write past it fails with ENOSPC."""

    room = 0

    def write(self, data: Any) -> int:
        if self.tell() + len(data) > self.room:
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
        return super().write(data)


def _small_disk_open(room: int) -> Any:
    def fake_open(path: Any, mode: str = "r", *args: Any, **kwargs: Any) -> Any:
        if "x" in mode and "b" in mode:
            raw = _SmallDisk(path, "x")
            raw.room = room
            return io.BufferedWriter(raw)
        return open(path, mode, *args, **kwargs)

    return fake_open


def _read_salvaged(path: Path) -> int:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        with SessionReader(path) as r:
            return sum(t.count for t in r.topics.values())


def test_injected_full_disk_is_one_write_error_and_the_partial_reads(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setattr("sessions.writer.open", _small_disk_open(60_000), raising=False)
    with pytest.raises(SessionWriteError) as caught:
        write_session(tmp_path / "X.mcap", seconds=20)
    message = str(caught.value)
    assert str(tmp_path / "X.mcap.partial") in message and "\n" not in message
    assert "No space left on device" in message and "MiB free on" in message
    partial = tmp_path / "X.mcap.partial"
    assert not (tmp_path / "X.mcap").exists()
    assert _read_salvaged(partial) > 0  # the flushed chunks are still there


def test_injected_full_disk_while_recovering_keeps_the_source(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    whole = write_session(tmp_path / "full" / "X.mcap", seconds=5)
    cut = tmp_path / "X.mcap.partial"
    cut.write_bytes(whole.read_bytes()[: whole.stat().st_size // 2])
    before = cut.read_bytes()
    monkeypatch.setattr("sessions.recover.open", _small_disk_open(5_000), raising=False)
    with pytest.raises(SessionWriteError) as caught:
        recover_session(cut)
    assert "X.mcap.recovering" in str(caught.value) and "MiB free on" in str(caught.value)
    assert cut.read_bytes() == before
    assert not (tmp_path / "X.mcap").exists() and not (tmp_path / "X.mcap.recovering").exists()


@pytest.fixture
def tiny_disk(tmp_path: Path) -> Iterator[Path]:
    """A 2 MiB tmpfs (root only)."""
    if os.geteuid() != 0 or shutil.which("mount") is None:
        pytest.skip("mounting a tmpfs needs root")
    mnt = tmp_path / "disk"
    mnt.mkdir()
    done = subprocess.run(
        ["mount", "-t", "tmpfs", "-o", "size=2m", "tmpfs", str(mnt)],
        capture_output=True,
        check=False,
    )
    if done.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs: {done.stderr.decode(errors='replace').strip()}")
    try:
        yield mnt
    finally:
        subprocess.run(["umount", "-l", str(mnt)], check=False)


@pytest.mark.slow
def test_record_and_recover_onto_a_full_tmpfs(tiny_disk: Path, tmp_path: Path) -> None:
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    cmd = [
        sys.executable,
        "-c",
        "from cli.app import main; main()",
        "record",
        "--simulated",
        "--clip",
        "C_M1_T1_01",
    ]
    cmd += ["--duration", "30", "--out", str(tiny_disk), "--quiet", "--size", "160x90"]
    done = subprocess.run(cmd, capture_output=True, text=True, env=env, timeout=180, check=False)
    partial = tiny_disk / "C_M1_T1_01.mcap.partial"
    errors = [line for line in done.stderr.splitlines() if line.strip()]
    assert done.returncode == 3, done.stderr
    assert len(errors) == 1 and errors[0].startswith("error: "), done.stderr
    assert str(partial) in errors[0] and "MiB free on" in errors[0]
    assert "Traceback" not in done.stderr
    assert _read_salvaged(partial) > 0
    runner = CliRunner()
    result = runner.invoke(app, ["recover", str(partial), "--out", str(tiny_disk / "R.mcap")])
    assert result.exit_code == 3, result.output
    assert "MiB free on" in result.output and "Traceback" not in result.output
    assert partial.exists() and _read_salvaged(partial) > 0
    ok = runner.invoke(app, ["recover", str(partial), "--out", str(tmp_path / "R.mcap")])
    assert ok.exit_code == 0, ok.output
