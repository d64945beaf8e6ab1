"""``acq recover``: truncated recordings become finished files; a SIGKILLed recorder loses ≤ 1 s."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest
from mcap.reader import make_reader

from schemas import topics
from schemas.messages import WrenchSample
from sessions.errors import RecoveryError, SessionExistsError
from sessions.recover import default_output, recover_session
from sessions.writer import SessionWriter
from tests.dataset import fixtures_sessions as fx

ROOT = Path(__file__).resolve().parents[2]


def write_session(path: Path, seconds: int = 5) -> Path:
    with SessionWriter(path, fx.session_info("C_M1_T1_05", start_ns=0), chunk_span_s=1.0) as w:
        w.add_attachment("rig.toml", b"x = 1\n", "application/toml")
        for i in range(seconds * 1000):
            msg = WrenchSample(
                frame_id="sensor", device_time_s=i / 1000, force_n=[i, 0, 0], torque_nm=[0, 0, 0]
            )
            w.write(topics.FORCE, msg, 1_000_000_000 + i * 1_000_000, i)
        return w.finish()


def test_default_output_names() -> None:
    assert default_output(Path("a/X.mcap.partial")) == Path("a/X.mcap")
    assert default_output(Path("a/X.mcap")) == Path("a/X.recovered.mcap")


@pytest.mark.parametrize("fraction", [0.3, 0.6, 0.9])
def test_truncated_file_keeps_every_whole_chunk(tmp_path: Path, fraction: float) -> None:
    full = write_session(tmp_path / "full" / "X.mcap")
    data = full.read_bytes()
    partial = tmp_path / "X.mcap.partial"
    partial.write_bytes(data[: int(len(data) * fraction)])
    report = recover_session(partial)
    assert report.output == tmp_path / "X.mcap" and not report.complete and report.stopped_at
    with report.output.open("rb") as f:
        reader = make_reader(f)
        seqs = [m.sequence for _, _, m in reader.iter_messages()]
        names = [m.name for m in reader.iter_metadata()]
        attachments = [a.name for a in reader.iter_attachments()]
    assert seqs == list(range(len(seqs)))  # a prefix, nothing out of order or doubled
    with full.open("rb") as f:
        summary = make_reader(f).get_summary()
    assert summary is not None
    chunk_ends = {c.message_end_time for c in summary.chunk_indexes}
    assert len(seqs) >= 1000 and report.last_log_time_ns in chunk_ends  # whole chunks only
    assert report.messages == len(seqs) and report.per_topic == {topics.FORCE: len(seqs)}
    assert report.kept_s == pytest.approx((len(seqs) - 1) / 1000)
    assert names == ["session"] and attachments == ["rig.toml"]


def test_complete_file_is_copied_whole(tmp_path: Path) -> None:
    full = write_session(tmp_path / "X.mcap", seconds=2)
    report = recover_session(full)
    assert report.complete and report.messages == 2000
    assert report.output == tmp_path / "X.recovered.mcap"


def test_refuses_to_overwrite_and_rejects_non_mcap(tmp_path: Path) -> None:
    full = write_session(tmp_path / "X.mcap", seconds=1)
    (tmp_path / "X.recovered.mcap").write_bytes(b"")
    with pytest.raises(SessionExistsError):
        recover_session(full)
    junk = tmp_path / "junk.mcap.partial"
    junk.write_bytes(b"not an mcap file at all")
    with pytest.raises(RecoveryError, match=r"junk\.mcap\.partial"):
        recover_session(junk)
    assert not (tmp_path / "junk.mcap").exists()


CHILD = textwrap.dedent(
    """
    import sys
    from pathlib import Path
    from acquisition.fakes.rig import SimulatedRig, simulated_rig_config
    from acquisition.recorder import record_session
    from schemas.conditions import ClipName

    clip = ClipName.parse("C_M1_T1_06")
    rig = simulated_rig_config()
    camera = rig.camera.model_copy(update={"width": 160, "height": 90})
    rig = rig.model_copy(update={"camera": camera})
    with SimulatedRig(clip, 1, rig, (160, 90), clip_seconds=2.0, free_ports=True) as sim:
        print("recording", flush=True)
        record_session(sim.rig_config, clip=clip, out_dir=Path(sys.argv[1]), duration_s=60.0,
                       geometry=sim.clip.geometry, simulated=True, simulation_truth=sim.truth)
    """
)


def test_sigkilled_recording_recovers_losing_at_most_a_second(tmp_path: Path) -> None:
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    proc = subprocess.Popen(
        [sys.executable, "-c", CHILD, str(tmp_path)], env=env, stdout=subprocess.PIPE, text=True
    )
    try:
        assert proc.stdout is not None and proc.stdout.readline().strip() == "recording"
        partial = tmp_path / "C_M1_T1_06.mcap.partial"
        deadline = time.monotonic() + 30
        while not partial.exists() and time.monotonic() < deadline:
            time.sleep(0.05)
        time.sleep(2.5)  # record for a while
        killed_ns = time.time_ns()
        proc.send_signal(signal.SIGKILL)
        proc.wait(10)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(10)
        if proc.stdout is not None:
            proc.stdout.close()
    assert proc.returncode == -signal.SIGKILL
    report = recover_session(partial)
    assert report.last_log_time_ns is not None
    lost_s = (killed_ns - report.last_log_time_ns) / 1e9
    assert lost_s <= 1.0, f"lost {lost_s:.2f} s"
    assert report.kept_s >= 1.0
    for topic in (topics.FORCE, topics.PSM_MEASURED_JS, topics.CAMERA_IMAGE):
        assert report.per_topic.get(topic, 0) > 0, topic
