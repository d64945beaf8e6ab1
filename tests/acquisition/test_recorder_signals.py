"""SIGTERM ends a recording cleanly: a finished, renamed session file and exit status 0."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

from mcap.reader import make_reader

from schemas import topics

ROOT = Path(__file__).resolve().parents[2]

CHILD = textwrap.dedent(
    """
    import sys
    from pathlib import Path
    from acquisition.fakes.rig import SimulatedRig, simulated_rig_config
    from acquisition.recorder import record_session
    from schemas.conditions import ClipName

    clip = ClipName.parse("C_M1_T1_07")
    rig = simulated_rig_config()
    camera = rig.camera.model_copy(update={"width": 160, "height": 90})
    rig = rig.model_copy(update={"camera": camera})
    with SimulatedRig(clip, 1, rig, (160, 90), clip_seconds=2.0, free_ports=True) as sim:
        print("recording", flush=True)
        result = record_session(sim.rig_config, clip=clip, out_dir=Path(sys.argv[1]),
                                duration_s=60.0, geometry=sim.clip.geometry)
    print("finished", result.path, flush=True)
    """
)


def test_sigterm_finishes_the_session(tmp_path: Path) -> None:
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    proc = subprocess.Popen(
        [sys.executable, "-c", CHILD, str(tmp_path)], env=env, stdout=subprocess.PIPE, text=True
    )
    try:
        assert proc.stdout is not None and proc.stdout.readline().strip() == "recording"
        partial = tmp_path / "C_M1_T1_07.mcap.partial"
        deadline = time.monotonic() + 30
        while not partial.exists() and time.monotonic() < deadline:
            time.sleep(0.05)
        time.sleep(1.0)
        proc.send_signal(signal.SIGTERM)
        out, _ = proc.communicate(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(10)
    assert proc.returncode == 0
    final = tmp_path / "C_M1_T1_07.mcap"
    assert "finished" in out and final.exists() and not partial.exists()
    with final.open("rb") as f:
        summary = make_reader(f).get_summary()
    assert summary is not None and summary.statistics is not None
    names = {c.topic for c in summary.channels.values()}
    assert {topics.FORCE, topics.PSM_MEASURED_JS, topics.CAMERA_IMAGE} <= names
