"""``acq record --simulated`` writes in log-time order: a streaming reader sees time move
forward across the whole file and no chunk overlaps another in time."""

from __future__ import annotations

import itertools
from pathlib import Path

import pytest
import typer
from mcap.reader import make_reader
from mcap.records import Message
from mcap.stream_reader import StreamReader
from typer.testing import CliRunner

import acquisition.recorder as recorder_module
from cli.commands import record
from schemas import topics

runner = CliRunner()


def app() -> typer.Typer:
    a = typer.Typer()
    record.register(a)
    a.command("noop")(lambda: None)  # two commands: typer keeps the subcommand name
    return a


def test_a_simulated_session_is_in_log_time_order(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    # The hold cap only matters when a thread is starved for longer than it (then the recorder
    # writes the straggler out of order and says so); lifted here, so that what is tested is
    # the ordering itself, not this shared machine's load.
    monkeypatch.setattr(recorder_module, "REORDER_LIMIT_S", 10.0)
    args = ["record", "--simulated", "--clip", "C_M1_T1_02", "--duration", "2"]
    args += ["--out", str(tmp_path), "--size", "160x90", "--quiet"]
    result = runner.invoke(app(), args)
    assert result.exit_code == 0, result.output
    session = tmp_path / "C_M1_T1_02.mcap"
    times: list[int] = []
    seen: set[int] = set()
    with session.open("rb") as f:
        for rec in StreamReader(f, emit_chunks=False).records:
            if isinstance(rec, Message):
                times.append(rec.log_time)
                seen.add(rec.channel_id)
    assert len(times) > 1000
    backwards = [i for i in range(1, len(times)) if times[i] < times[i - 1]]
    assert backwards == [], f"{len(backwards)} messages earlier than the one before them"
    with session.open("rb") as f:
        summary = make_reader(f).get_summary()
    assert summary is not None
    names = {summary.channels[c].topic for c in seen}
    assert {topics.FORCE, topics.PSM_MEASURED_JS, topics.CAMERA_IMAGE} <= names
    chunks = sorted(summary.chunk_indexes, key=lambda c: c.chunk_start_offset)
    assert len(chunks) >= 3
    for prev, nxt in itertools.pairwise(chunks):
        assert nxt.message_start_time >= prev.message_end_time
