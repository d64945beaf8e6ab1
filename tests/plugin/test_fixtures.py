"""The pytest plugin's fixtures, used as a lab's tests would use them (the plugin is registered
by ``tests/conftest.py`` when the entry point's metadata is absent)."""

from __future__ import annotations

import hashlib
import json
import stat
from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader

from acquisition.fakes.rig import SimulatedRig
from acquisition.recorder import RecordingResult, record_session
from dataset.verify import verify_dataset
from forcekit_pytest import files, params
from forcekit_pytest.rosbag import JOINT_NAMES, TOPICS
from schemas import topics
from schemas.dataset import INFO_FILE, load_dataset_info
from schemas.manifest import Split
from sessions.recover import recover_session


def _session_meta(path: Path) -> dict[str, object]:
    with path.open("rb") as f:
        meta = {m.name: m.metadata for m in make_reader(f).iter_metadata()}
    session = json.loads(meta["session"]["json"])
    assert isinstance(session, dict)
    return session


def _counts(path: Path) -> dict[str, int]:
    counts: dict[str, int] = {}
    with path.open("rb") as f:
        for _, channel, _ in make_reader(f).iter_messages():
            counts[channel.topic] = counts.get(channel.topic, 0) + 1
    return counts


def test_the_default_session_is_a_whole_read_only_recording(forcekit_session: Path) -> None:
    assert forcekit_session.name == f"{params.DEFAULT_CLIP}.mcap"
    assert not forcekit_session.stat().st_mode & (stat.S_IWUSR | stat.S_IWGRP | stat.S_IWOTH)
    session = _session_meta(forcekit_session)
    assert session["simulated"] is True
    counts = _counts(forcekit_session)
    for topic in topics.REQUIRED_TOPICS:
        assert counts.get(topic, 0) > 0, topic


@pytest.mark.parametrize("forcekit_session", ["L2_M1_T1_01", "C_M2_T1_04"], indirect=True)
def test_a_session_per_condition_by_indirect_parametrisation(forcekit_session: Path) -> None:
    clip = forcekit_session.stem
    assert clip in {"L2_M1_T1_01", "C_M2_T1_04"}
    clip_field = _session_meta(forcekit_session)["clip"]
    assert clip in json.dumps(clip_field)


def test_sessions_are_deterministic_and_shared(
    forcekit_session_factory: object, tmp_path: Path
) -> None:
    assert callable(forcekit_session_factory)
    a = forcekit_session_factory("R1_M1_T1_02")
    assert forcekit_session_factory("R1_M1_T1_02") == a  # built once per test session
    again = files.write_clip(tmp_path, "R1_M1_T1_02")  # a fresh write, same bytes
    assert hashlib.sha256(again.read_bytes()).digest() == hashlib.sha256(a.read_bytes()).digest()


def test_the_damaged_session_is_cut_and_flipped(
    forcekit_damaged_session: Path, tmp_path: Path
) -> None:
    whole_path = files.write_clip(tmp_path, params.DEFAULT_CLIP, params.DAMAGED_SECONDS)
    whole, damaged = whole_path.read_bytes(), forcekit_damaged_session.read_bytes()
    spans = files.chunk_spans(whole)
    assert len(spans) == 4
    assert spans[2][0] < len(damaged) < spans[2][1]  # cut inside the third chunk
    diff = [i for i, (a, b) in enumerate(zip(whole, damaged, strict=False)) if a != b]
    assert len(diff) == 1 and spans[1][0] < diff[0] < spans[1][1]
    assert whole[diff[0]] ^ damaged[diff[0]] == files.DAMAGE_FLIP_BIT
    report = recover_session(forcekit_damaged_session, tmp_path / "recovered.mcap")
    assert not report.complete and "crc" in report.stopped_at.lower()
    assert report.first_log_time_ns is not None and report.last_log_time_ns is not None
    kept_s = (report.last_log_time_ns - report.first_log_time_ns) / 1e9
    assert 0.5 < kept_s < 1.5  # the first chunk, about 1 s, and nothing after the flip


def test_the_dataset_has_all_four_splits_and_verifies(forcekit_dataset: Path) -> None:
    info = load_dataset_info(forcekit_dataset / INFO_FILE)
    assert set(info.splits) == set(Split)
    assert all(s.rows > 0 for s in info.splits.values())
    assert (forcekit_dataset.parent / "manifest.json").is_file()
    report = verify_dataset(forcekit_dataset)
    assert report.ok, report.problems


def test_the_rosbag_has_the_study_topics_and_conventions(forcekit_rosbag: Path) -> None:
    from rosbags.highlevel import AnyReader

    assert forcekit_rosbag.name == "C_M1_T1_1.bag"
    force_stamps: set[int] = set()
    joint_times: list[int] = []
    with AnyReader([forcekit_rosbag]) as reader:
        assert {c.topic: c.msgtype for c in reader.connections} == TOPICS
        for con, t_ns, raw in reader.messages():
            if con.topic == "/force_sensor":
                msg = reader.deserialize(raw, con.msgtype)
                force_stamps.add(msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec)
            elif con.topic.endswith("state_joint_current"):
                msg = reader.deserialize(raw, con.msgtype)
                assert tuple(msg.name) == JOINT_NAMES
                joint_times.append(t_ns)
            elif con.topic.endswith("jacobian_body"):
                msg = reader.deserialize(raw, con.msgtype)
                assert [d.size for d in msg.layout.dim] == [6, 6] and len(msg.data) == 36
    assert force_stamps == {0}  # the NI-DAQ node leaves the stamp at 0
    rate = (len(joint_times) - 1) / ((joint_times[-1] - joint_times[0]) / 1e9)
    assert rate == pytest.approx(100.0, rel=0.05)


def _record(rig: SimulatedRig, out: Path, seconds: float) -> RecordingResult:
    return record_session(
        rig.rig_config,
        clip=rig.clip.clip,
        out_dir=out,
        duration_s=seconds,
        geometry=rig.clip.geometry,
        simulated=True,
        simulation_truth=rig.truth,
        handle_signals=False,
    )


def test_the_rig_records_a_session_from_its_fakes(forcekit_rig: object, tmp_path: Path) -> None:
    assert callable(forcekit_rig)
    rig = forcekit_rig()
    result = _record(rig, tmp_path, 1.0)
    counts = _counts(result.path)
    for topic in topics.REQUIRED_TOPICS:
        assert counts.get(topic, 0) > 0, topic
    assert all(s.rejected == 0 for s in result.streams)


def test_rig_faults_reach_the_recorder(forcekit_rig: object, tmp_path: Path) -> None:
    assert callable(forcekit_rig)
    rig = forcekit_rig("C_M1_T1_02", device="psm", silence=[(1.0, 1.0)])
    result = _record(rig, tmp_path / "silent", 2.6)
    events = "\n".join(result.events)
    assert "psm" in events and "silent" in events
    noisy = forcekit_rig("C_M1_T1_02", garbage_hz=50.0)
    result = _record(noisy, tmp_path / "garbage", 1.0)
    force = next(s for s in result.streams if s.stream == "force_sensor")
    assert force.rejected > 0


def test_an_unknown_fault_device_is_refused(forcekit_rig: object) -> None:
    assert callable(forcekit_rig)
    with pytest.raises(ValueError, match="device 'arm'"):
        forcekit_rig(device="arm")


def test_shared_files_are_deterministic_arrays(forcekit_session: Path) -> None:
    sim = files.simulated(params.DEFAULT_CLIP)
    assert np.all(np.diff(sim.force.t_s) > 0)
    assert forcekit_session.stat().st_size > 0


def test_loading_the_plugin_imports_nothing_heavy() -> None:
    """Every pytest run of a project with forcekit installed loads the plugin: it must stay
    cheap and build nothing until a test asks for a fixture."""
    import subprocess
    import sys

    code = (
        "import sys, forcekit_pytest.plugin\n"
        "heavy = [m for m in ('acquisition.fakes.rig', 'dataset.curate', 'torch', 'cv2',"
        " 'rosbags', 'pyarrow') if m in sys.modules]\n"
        "assert not heavy, heavy\n"
    )
    root = Path(__file__).resolve().parents[2]
    proc = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, cwd=root, check=False
    )
    assert proc.returncode == 0, proc.stderr
