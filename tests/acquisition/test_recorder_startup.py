"""What a device sends while the session starts is stamped when it arrives, not later.

Opening the rig, creating the file and writing its header take a while; a Net F/T device
streams from the moment it is opened. Those records must carry their arrival times (and not
arrive as one late burst once the recorder gets round to reading)."""

from __future__ import annotations

import json
import time
from pathlib import Path

from mcap.reader import make_reader

from acquisition.clock import HostClock
from acquisition.drivers.netft import NetFTDriver
from acquisition.fakes.netft import FakeNetFT
from acquisition.fakes.rig import simulated_rig_config
from acquisition.fakes.wrench_sources import sine_source
from acquisition.recorder import record_session
from schemas import topics
from schemas.conditions import ClipName
from schemas.session import SessionInfo
from sessions.writer import SessionWriter

CLIP = ClipName.parse("C_M1_T1_01")


def test_records_sent_during_a_slow_start_keep_their_arrival_times(tmp_path: Path) -> None:
    clock = HostClock()
    marks: list[tuple[int, int]] = []
    with FakeNetFT(sine_source(), rate_hz=1000) as fake:
        settings = fake.settings(rate_hz=1000)

        def slow_writer(path: Path, info: SessionInfo, span_s: float) -> SessionWriter:
            time.sleep(0.2)  # the device is open and streaming meanwhile
            marks.append((fake.records_sent, clock.now_ns()))
            time.sleep(0.6)  # a slow disk, a slow header: records keep coming
            return SessionWriter(path, info, chunk_span_s=span_s)

        result = record_session(
            simulated_rig_config().model_copy(update={"force_sensor": settings}),
            clip=CLIP,
            out_dir=tmp_path,
            duration_s=0.5,
            drivers={"force_sensor": NetFTDriver(settings, clock)},
            clock=clock,
            handle_signals=False,
            writer_factory=slow_writer,
        )
    ((sent_before, mark_ns),) = marks
    assert sent_before > 0
    early: list[int] = []  # log times of records the fake had sent by the mark
    with result.path.open("rb") as f:
        for _, _channel, message in make_reader(f).iter_messages(topics=[topics.FORCE]):
            if json.loads(message.data)["rdt_sequence"] <= sent_before:
                early.append(message.log_time)
    # All of them were recorded, none stamped after the writer came (0.6 s after the mark).
    assert len(early) == sent_before
    assert max(early) < mark_ns + 300_000_000
