"""Killing a curation run leaves no process of it behind: the pool's workers end with the run,
and with them the fork server and the resource tracker (whose pipes the workers held)."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import psutil

from schemas.manifest import Split
from tests.dataset import fixtures_curation as fx

ROOT = Path(__file__).resolve().parents[2]
ASSIGNMENT = {Split.TRAIN: ["C_M1_T1_01", "C_M1_T1_02"], Split.VAL: ["L2_M1_T1_01"]}
#: Long enough that a clip reports frames (every 64) well before the run ends.
SECONDS = 4.0
#: A run that prints one line per frame report, so the test knows the workers are busy.
RUN = """
import sys
from pathlib import Path
from dataset.curate import curate_dataset
from schemas.dataset import CurationParameters

def on_event(e):
    if e.kind == "frames":
        print(e.clip, flush=True)

curate_dataset(Path(sys.argv[1]), Path(sys.argv[2]), CurationParameters(size=32), workers=2,
               on_event=on_event)
"""


def _alive(procs: list[psutil.Process]) -> list[psutil.Process]:
    out = []
    for p in procs:
        try:
            if p.is_running() and p.status() != psutil.STATUS_ZOMBIE:
                out.append(p)
        except psutil.NoSuchProcess:
            pass
    return out


def test_a_killed_run_leaves_no_worker_fork_server_or_tracker(tmp_path: Path) -> None:
    sessions = tmp_path / "sessions"
    for clips in ASSIGNMENT.values():
        for clip in clips:
            fx.write_clip(sessions, clip, seconds=SECONDS)
    manifest = fx.write_manifest(sessions, ASSIGNMENT, tmp_path / "manifest.json")
    env = {
        **os.environ,
        "PYTHONPATH": os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")]),
    }
    run = subprocess.Popen(
        [sys.executable, "-c", RUN, str(manifest), str(tmp_path / "out")],
        stdout=subprocess.PIPE,
        text=True,
        env=env,
    )
    descendants: list[psutil.Process] = []
    try:
        assert run.stdout is not None
        first = run.stdout.readline()
        assert first.strip() in {c for clips in ASSIGNMENT.values() for c in clips}
        descendants = psutil.Process(run.pid).children(recursive=True)
        commands = " ".join(" ".join(p.cmdline()) for p in descendants)
        assert "forkserver" in commands and "resource_tracker" in commands
        assert len(descendants) >= 3  # the tracker, the fork server, a worker at least
        run.send_signal(signal.SIGKILL)
        run.wait(timeout=10)
        deadline = time.monotonic() + 10.0
        while _alive(descendants) and time.monotonic() < deadline:
            time.sleep(0.1)
        survivors = _alive(descendants)
        assert not survivors, [" ".join(p.cmdline())[:80] for p in survivors]
    finally:
        run.kill()
        run.wait()
        if run.stdout is not None:
            run.stdout.close()
        for p in _alive(descendants):
            p.kill()
