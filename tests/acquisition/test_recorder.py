"""The live recorder on a simulated rig: a session, refusal to start, each fault, disk full."""

from __future__ import annotations

import errno
import itertools
import json
from pathlib import Path
from typing import IO, Any

import pytest
from mcap.reader import make_reader

import sessions.writer as writer_module
from acquisition.errors import DeviceConnectionError
from acquisition.fakes.faults import FaultPlan, FaultWindow
from acquisition.fakes.rig import SimulatedRig, free_udp_port, simulated_rig_config
from acquisition.recorder import RecordingResult, record_session
from acquisition.sim import SimulatedClip, simulate_clip
from schemas import topics
from schemas.conditions import ClipName
from schemas.rig import RigConfig
from sessions.errors import SessionExistsError, SessionWriteError
from sessions.recover import recover_session

CLIP = ClipName.parse("C_M1_T1_01")


@pytest.fixture(scope="module")
def clip() -> SimulatedClip:
    return simulate_clip(CLIP, seed=7, clip_seconds=2.0, image_size=(160, 90))


def tiny_rig() -> RigConfig:
    rig = simulated_rig_config()
    camera = rig.camera.model_copy(update={"width": 160, "height": 90})
    return rig.model_copy(update={"camera": camera})


def record(
    clip: SimulatedClip, out: Path, seconds: float, faults: dict[str, FaultPlan] | None = None
) -> tuple[RecordingResult, SimulatedRig]:
    with SimulatedRig(
        CLIP, 7, tiny_rig(), (160, 90), clip=clip, faults=faults, free_ports=True
    ) as sim:
        result = record_session(
            sim.rig_config,
            clip=CLIP,
            out_dir=out,
            duration_s=seconds,
            operator="tester",
            rig_toml=b"name = 'simulated'\n",
            geometry=clip.geometry,
            simulated=True,
            simulation_truth=sim.truth,
            handle_signals=False,
        )
    return result, sim


def read_counts(path: Path) -> dict[str, int]:
    counts: dict[str, int] = {}
    with path.open("rb") as f:
        for _, channel, _ in make_reader(f).iter_messages():
            counts[channel.topic] = counts.get(channel.topic, 0) + 1
    return counts


def test_session_finishes_with_every_stream(clip: SimulatedClip, tmp_path: Path) -> None:
    result, _ = record(clip, tmp_path, 2.5)  # longer than the 2 s clip: the fakes loop
    assert result.path == tmp_path / "C_M1_T1_01.mcap" and result.path.exists()
    assert not (tmp_path / "C_M1_T1_01.mcap.partial").exists()
    counts = read_counts(result.path)
    assert counts == result.written
    for topic in topics.REQUIRED_TOPICS:
        assert counts.get(topic, 0) > 0, topic
    streams = {s.stream: s for s in result.streams}
    assert counts[topics.FORCE] == streams["force_sensor"].received
    psm_topics = [t.topic for t in topics.TOPICS if t.device == "psm"]
    assert sum(counts[t] for t in psm_topics) == streams["psm"].received
    assert counts[topics.CAMERA_IMAGE] == counts[topics.CAMERA_FRAME_INFO]
    assert counts[topics.CAMERA_IMAGE] == streams["camera"].received - streams["camera"].dropped
    assert counts[topics.DIAGNOSTICS] >= 2
    for s in result.streams:
        assert s.rejected == 0, s
    with result.path.open("rb") as f:
        reader = make_reader(f)
        meta = {m.name: m.metadata for m in reader.iter_metadata()}
        attachments = {a.name: a.data for a in reader.iter_attachments()}
    session = json.loads(meta["session"]["json"])
    assert session["operator"] == "tester" and session["simulated"] is True
    assert set(session["devices"]) == {"force_sensor", "psm", "camera"}
    assert session["devices"]["psm"]["driver"] == "dvrk"
    assert "simulation" in meta
    assert attachments["rig.toml"] == b"name = 'simulated'\n"
    with pytest.raises(SessionExistsError):
        record(clip, tmp_path, 0.5)


def test_refuses_to_start_when_a_device_is_mute(clip: SimulatedClip, tmp_path: Path) -> None:
    with SimulatedRig(CLIP, 7, tiny_rig(), (160, 90), clip=clip, free_ports=True) as sim:
        mute_port = free_udp_port()
        rig = sim.rig_config.model_copy(
            update={"psm": sim.rig_config.psm.model_copy(update={"port": mute_port})}
        )
        with pytest.raises(DeviceConnectionError, match=f"psm .*127.0.0.1:{mute_port}"):
            record_session(rig, clip=CLIP, out_dir=tmp_path, duration_s=1.0, handle_signals=False)
    assert list(tmp_path.iterdir()) == []


def test_silent_device_is_reported_others_go_on_and_it_resumes(
    clip: SimulatedClip, tmp_path: Path
) -> None:
    faults = {"psm": FaultPlan(silences=(FaultWindow(start_s=0.8, duration_s=1.0),))}
    result, _ = record(clip, tmp_path, 3.0, faults)
    events = "\n".join(result.events)
    assert "psm (dvrk)" in events and "silent" in events and "resumed" in events
    log_times: dict[str, list[int]] = {}
    with result.path.open("rb") as f:
        for _, channel, message in make_reader(f).iter_messages(log_time_order=True):
            log_times.setdefault(channel.topic, []).append(message.log_time)
    js = log_times[topics.PSM_MEASURED_JS]
    gap_s, gap_start = max((b - a, a) for a, b in itertools.pairwise(js))
    assert gap_s / 1e9 >= 0.3  # the 1 s silence is in the file as a gap...
    gap_end = gap_start + gap_s
    for topic in (topics.FORCE, topics.CAMERA_IMAGE):  # ...while the other streams went on
        assert any(gap_start < t < gap_end for t in log_times[topic]), topic
    assert js[-1] > gap_end  # and the PSM came back
    psm = next(s for s in result.streams if s.stream == "psm")
    assert psm.dropped > 0  # the silence, inferred from the timestamps
    with result.path.open("rb") as f:
        diagnostics = [
            json.loads(m.data)
            for _, c, m in make_reader(f).iter_messages(topics=[topics.DIAGNOSTICS])
        ]
    assert any(any("silent" in w for w in d["warnings"]) for d in diagnostics)


@pytest.mark.parametrize(
    "plan",
    [
        FaultPlan(garbage_rate_hz=40.0, seed=1),
        FaultPlan(wrong_header_rate_hz=40.0, seed=2),
        FaultPlan(truncate_probability=0.02, seed=3),
        FaultPlan(duplicate_probability=0.02, seed=4),
    ],
    ids=["garbage", "wrong_header", "truncated", "duplicates"],
)
def test_bad_input_is_counted_and_the_session_goes_on(
    clip: SimulatedClip, tmp_path: Path, plan: FaultPlan
) -> None:
    result, sim = record(clip, tmp_path, 1.5, {"psm": plan})
    psm = next(s for s in result.streams if s.stream == "psm")
    assert sim.dvrk is not None
    c = sim.dvrk.injector.counts
    injected = c.garbage + c.wrong_header + c.truncated + c.duplicated
    assert injected > 0 and psm.rejected > 0 and psm.rejected <= injected
    counts = read_counts(result.path)
    assert counts[topics.PSM_MEASURED_JS] > 0 and counts[topics.FORCE] > 0
    with result.path.open("rb") as f:
        stamps = [
            json.loads(m.data)["device_time_s"]
            for _, _, m in make_reader(f).iter_messages(topics=[topics.PSM_MEASURED_JS])
        ]
    assert len(stamps) == len(set(stamps))  # no duplicate written


class FullDisk:
    """A file whose writes fail with ENOSPC, and keep failing, once ``limit`` bytes are written
    (the disk-full simulation: ``sessions.writer``'s ``open`` is patched to return it)."""

    def __init__(self, raw: IO[bytes], limit: int) -> None:
        self._raw = raw
        self._limit = limit
        self._written = 0
        self._full = False

    def write(self, data: Any) -> int:
        if self._full or self._written + len(data) > self._limit:
            self._full = True
            raise OSError(errno.ENOSPC, "No space left on device")
        self._written += len(data)
        return self._raw.write(data)

    def __getattr__(self, name: str) -> Any:
        return getattr(self._raw, name)


def test_disk_full_ends_the_session_with_a_clear_error_and_a_readable_file(
    clip: SimulatedClip, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    real_open = open

    def full_open(path: Any, mode: str = "r", *args: Any, **kwargs: Any) -> Any:
        return FullDisk(real_open(path, mode, *args, **kwargs), limit=1_000_000)

    monkeypatch.setattr(writer_module, "open", full_open, raising=False)
    with pytest.raises(SessionWriteError, match="No space left on device") as info:
        record(clip, tmp_path, 10.0)
    assert "acq recover" in str(info.value)
    monkeypatch.undo()
    partial = tmp_path / "C_M1_T1_01.mcap.partial"
    assert partial.exists() and not (tmp_path / "C_M1_T1_01.mcap").exists()
    report = recover_session(partial)
    assert report.messages > 0 and report.per_topic.get(topics.FORCE, 0) > 0
    assert read_counts(report.output)[topics.FORCE] == report.per_topic[topics.FORCE]
