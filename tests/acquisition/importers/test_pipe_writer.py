"""The session writer in a child process writes what the in-process one writes, and fails the
same way: errors raised in the importer, nothing left behind."""

from __future__ import annotations

import multiprocessing
from pathlib import Path

import cv2
import numpy as np
import pytest

from acquisition.importers import pipe_writer
from acquisition.importers.pipe_writer import PipeWriter
from acquisition.importers.session_io import (
    SessionSink,
    SessionWriter,
    session_out,
    session_out_pipelined,
)
from schemas import topics as tp
from schemas.messages import WrenchSample
from schemas.session import CropBox, Pose, RigGeometry, SessionInfo
from sessions.errors import SessionExistsError, SessionWriteError
from sessions.files import partial_path
from sessions.reader import SessionReader

T0 = 1_700_000_000_000_000_000


def _info() -> SessionInfo:
    return SessionInfo(
        clip="C_M1_T1_04",  # type: ignore[arg-type]
        operator="tester",
        start_time_ns=T0,
        rig=RigGeometry(
            camera_pose=Pose(position_m=[0, -0.1, 0.2], orientation_xyzw=[0, 0, 0, 1]),
            image_width=32,
            image_height=24,
            robot_base_offset_m=[0, 0, 0],
            stage_drop_m=0,
            tissue_crop_box=CropBox(x=4, y=4, width=16, height=16),
        ),
        software_version="test",
    )


def _feed(w: SessionSink, frames: int = 40) -> None:
    ok, jpeg = cv2.imencode(".jpg", np.full((24, 32, 3), 90, dtype=np.uint8))
    assert ok
    for i in range(frames * 30):
        t = T0 + i * 1_000_000
        sample = WrenchSample(
            frame_id="sensor", device_time_s=i / 1000, force_n=[i, 0, 0], torque_nm=[0, 0, 0]
        )
        w.write_json(tp.FORCE, sample.model_dump_json().encode(), t, sequence=i)
        if i % 30 == 0:
            w.write_image(
                tp.CAMERA_IMAGE, bytes(jpeg), "jpeg", t, frame_id="camera_left", sequence=i
            )
    w.add_metadata("note", {"k": "v"})


def _messages(path: Path) -> list[tuple[str, int, int, bytes]]:
    with SessionReader(path) as r:
        return [(m.topic, m.log_time_ns, m.sequence, m.data) for m in r.iter_raw()]


@pytest.mark.parametrize("compression", ["none", "zstd"])
def test_the_child_writes_the_same_messages(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, compression: str
) -> None:
    monkeypatch.setattr(pipe_writer, "BATCH_CALLS", 7)  # many batches, one message in several
    with session_out(tmp_path / "a" / "C.mcap", _info(), compression=compression) as w:
        _feed(w)
    with session_out_pipelined(tmp_path / "b" / "C.mcap", _info(), compression=compression) as p:
        assert isinstance(p, PipeWriter)
        _feed(p)
    a, b = tmp_path / "a" / "C.mcap", tmp_path / "b" / "C.mcap"
    assert _messages(a) == _messages(b) and len(_messages(b)) == 40 * 30 + 40
    with SessionReader(b) as r:
        assert r.metadata["note"] == {"k": "v"} and r.info == _info()
    assert not partial_path(b).exists()


def test_an_importer_error_leaves_nothing(tmp_path: Path) -> None:
    out = tmp_path / "C.mcap"
    with pytest.raises(RuntimeError, match="bad bag"), session_out_pipelined(out, _info()) as w:
        _feed(w, frames=3)
        raise RuntimeError("bad bag")
    assert list(tmp_path.iterdir()) == []


def test_an_error_in_the_child_is_raised_and_leaves_nothing(tmp_path: Path) -> None:
    # A topic outside contract 1 without a schema name cannot get a channel: the child fails.
    out = tmp_path / "C.mcap"
    with (
        pytest.raises(SessionWriteError, match="writing failed"),
        session_out_pipelined(out, _info()) as w,
    ):
        _feed(w, frames=2)
        w.write_json("/not/a/contract/topic", b"{}", T0)
        _feed(w, frames=2)
    assert list(tmp_path.iterdir()) == []


def test_an_existing_partial_is_refused_at_once(tmp_path: Path) -> None:
    out = tmp_path / "C.mcap"
    partial_path(out).write_bytes(b"someone else's")
    with pytest.raises(SessionExistsError):
        PipeWriter(out, _info())
    assert partial_path(out).read_bytes() == b"someone else's"
    assert not out.exists()


def test_unknown_compression_is_refused(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="chunk compression 'lz5'"):
        PipeWriter(tmp_path / "C.mcap", _info(), compression="lz5")


def test_a_daemonic_worker_writes_in_process(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    # A daemonic process may not have children: the writer stays in it, same file.
    monkeypatch.setitem(multiprocessing.current_process()._config, "daemon", True)  # type: ignore[attr-defined]
    with session_out_pipelined(tmp_path / "C.mcap", _info()) as w:
        assert isinstance(w, SessionWriter)
        _feed(w, frames=2)
    assert len(_messages(tmp_path / "C.mcap")) == 2 * 30 + 2
