from __future__ import annotations

import json
import random
import struct
import warnings
from pathlib import Path

import cv2
import numpy as np
import pytest
from mcap.reader import make_reader
from mcap.records import Channel, Chunk
from mcap.records import Message as McapMessage
from mcap.stream_reader import StreamReader, breakup_chunk
from mcap.writer import CompressionType, Writer

from schemas import topics as tp
from schemas.messages import PoseSample, WrenchSample
from sessions.decode import decode_image
from sessions.errors import (
    MissingTopicError,
    NotMcapError,
    SessionDamagedError,
    SessionError,
    SessionFormatError,
    SessionMetadataError,
    SessionReadError,
    UnknownSchemaError,
)
from sessions.reader import SessionReader
from sessions.writer import SessionWriter, session_metadata
from tests.dataset import fixtures_sessions as fx


@pytest.fixture(scope="module")
def session(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return fx.write_session(tmp_path_factory.mktemp("s"), seconds=2.0)


def _chunk_ends(path: Path) -> list[tuple[int, int]]:
    """(end byte offset, message_end_time) of each chunk, from the MCAP library's summary."""
    with path.open("rb") as f:
        summary = make_reader(f).get_summary()
    assert summary is not None
    return [
        (ci.chunk_start_offset + ci.chunk_length, ci.message_end_time)
        for ci in summary.chunk_indexes
    ]


def _messages_of_first_chunks(path: Path, n: int) -> list[tuple[str, int, bytes]]:
    """(topic, log time, data) of the messages in the file's first ``n`` chunks, log-time
    order, read with the MCAP library alone."""
    topics: dict[int, str] = {}
    out: list[tuple[str, int, bytes]] = []
    chunks = 0
    with path.open("rb") as f:
        for record in StreamReader(f, emit_chunks=True).records:
            if isinstance(record, Channel):
                topics[record.id] = record.topic
            if isinstance(record, Chunk):
                if chunks == n:
                    break
                chunks += 1
                for inner in breakup_chunk(record):
                    if isinstance(inner, Channel):
                        topics[inner.id] = inner.topic
                    elif isinstance(inner, McapMessage):
                        out.append((topics[inner.channel_id], inner.log_time, inner.data))
    out.sort(key=lambda m: m[1])
    return out


def test_intact_file_metadata_topics_and_attachments(session: Path) -> None:
    with SessionReader(session) as r:
        assert r.salvage is None
        assert r.info.clip.name == "C_M1_T1_01"
        assert r.info.rig.image_width == fx.WIDTH
        assert r.simulation is not None and r.simulation.seed == 7
        assert r.attachments["rig.toml"].startswith(b"[rig]")
        assert r.metadata["session"]["clip"] == "C_M1_T1_01"
        force = r.topics[tp.FORCE]
        assert force.schema_name == "forcekit.WrenchSample"
        assert force.count == 2000
        assert force.first_log_time_ns == fx.START_NS + 300_000
        assert force.last_log_time_ns == fx.START_NS + 1_999_000_000 + 300_000
        assert r.topics[tp.CAMERA_IMAGE].count == 60
        assert r.topics[tp.CAMERA_IMAGE].schema_name == "foxglove.CompressedImage"
        assert r.duration_s == pytest.approx(1.999, abs=1e-3)
        r.require()


def test_read_arrays_values(session: Path) -> None:
    with SessionReader(session) as r:
        a = r.read_arrays()
    t = np.arange(2000) / 1000.0
    np.testing.assert_allclose(a.force.force_n, np.stack([np.sin(t), np.cos(t), 0.5 * t], 1))
    np.testing.assert_allclose(a.force.device_time_s, 5.0 + t)
    assert a.force.log_time_ns.dtype == np.int64
    assert np.all(np.diff(a.force.log_time_ns) > 0)
    np.testing.assert_array_equal(a.force.rdt_sequence, np.arange(2000))
    np.testing.assert_array_equal(a.force.ft_sequence, 10 * np.arange(2000))
    assert a.contact is not None
    assert np.isnan(a.contact.device_time_s).all()
    np.testing.assert_array_equal(a.contact.status, -1)
    assert a.psm_wrench.frame_id == "body"
    assert a.measured_js.position.shape == (400, 6)
    assert a.measured_js.names == tp.PSM_JOINT_NAMES
    np.testing.assert_allclose(a.measured_js.position[10], [0.01 + k for k in range(6)])
    assert np.isnan(a.setpoint_js.velocity).all()  # empty lists become NaN
    assert a.jaw_measured_js.position.shape == (400, 1)
    assert np.isnan(a.jaw_measured_js.velocity).all()
    np.testing.assert_allclose(a.pose.orientation_xyzw[0], [0, 0, 0, 1])
    np.testing.assert_allclose(a.twist.angular_radps[:, 2], 0.1)
    assert a.jacobian.data.shape == (400, 6, 6)
    assert a.jacobian.data[0, 1, 0] == 6.0  # row-major
    cam = a.camera
    np.testing.assert_array_equal(cam.frame_index, np.arange(60))
    np.testing.assert_allclose(cam.device_time_s, 50.0 + np.arange(60) / 30.0)
    assert cam.dropped_before[3] == 1 and cam.dropped_before.sum() == 1
    assert set(cam.formats) == {"png"}
    assert (cam.width == fx.WIDTH).all() and (cam.height == fx.HEIGHT).all()
    img = cv2.imdecode(np.frombuffer(cam.images[5], np.uint8), cv2.IMREAD_UNCHANGED)
    assert img is not None
    assert img.shape == (fx.HEIGHT, fx.WIDTH, 3) and (img == 5).all()
    assert cam.images[5] == fx.frame_png(5)  # bytes as recorded, not re-encoded


def test_read_arrays_without_images_keeps_timing(session: Path) -> None:
    with SessionReader(session) as r:
        full = r.read_arrays()
        lean = r.read_arrays(images=False)
    assert lean.camera.images == []
    np.testing.assert_array_equal(lean.camera.log_time_ns, full.camera.log_time_ns)
    assert lean.camera.formats == full.camera.formats


def test_iter_raw_orders_by_log_time_and_filters(session: Path) -> None:
    with SessionReader(session) as r:
        msgs = list(r.iter_raw())
        only = list(r.iter_raw([tp.PSM_MEASURED_CP, tp.CAMERA_IMAGE]))
        decoded = list(r.iter_decoded(tp.PSM_MEASURED_CP))
    times = [m.log_time_ns for m in msgs]
    assert times == sorted(times)
    assert len(msgs) == sum(t.count for t in SessionReader(session).topics.values())
    assert {m.topic for m in only} == {tp.PSM_MEASURED_CP, tp.CAMERA_IMAGE}
    image = next(m for m in only if m.topic == tp.CAMERA_IMAGE)
    fmt, data, stamp = decode_image(image.data)
    assert (fmt, data, stamp) == ("png", fx.frame_png(0), image.log_time_ns)
    assert len(decoded) == 400
    assert isinstance(decoded[0][1], PoseSample)
    assert decoded[0][1].position_m == [0.01, 0.02, -0.1]


def test_iter_decoded_refuses_the_image_topic(session: Path) -> None:
    with SessionReader(session) as r, pytest.raises(UnknownSchemaError, match="decode_image"):
        next(r.iter_decoded(tp.CAMERA_IMAGE))


def test_overlapping_chunks_still_come_in_log_time_order(tmp_path: Path) -> None:
    rng = random.Random(3)
    times = [fx.START_NS + 1_000_000 * i for i in range(600)]
    shuffled = times[:]
    for i in range(0, 600, 50):  # local disorder, as threads receiving at once produce
        block = shuffled[i : i + 80]
        rng.shuffle(block)
        shuffled[i : i + 80] = block
    path = tmp_path / "C_M1_T1_02.mcap"
    with SessionWriter(path, fx.session_info("C_M1_T1_02"), chunk_span_s=0.02) as w:
        for k, t in enumerate(shuffled):
            msg = WrenchSample(
                frame_id="sensor", device_time_s=None, force_n=[k, 0, 0], torque_nm=[0, 0, 0]
            )
            w.write(tp.FORCE, msg, t, k)
        w.finish()
    with SessionReader(path) as r:
        got = [m.log_time_ns for m in r.iter_raw()]
    assert got == times


def test_truncated_file_is_salvaged_with_a_warning(tmp_path: Path, session: Path) -> None:
    data = session.read_bytes()
    cut = int(len(data) * 0.6)
    bad = tmp_path / "C_M1_T1_01.mcap"
    bad.write_bytes(data[:cut])
    whole = [(end, t) for end, t in _chunk_ends(session) if end <= cut]
    expected = _messages_of_first_chunks(session, len(whole))
    with pytest.warns(UserWarning, match=r"kept \d+ messages in \d+ whole chunks") as rec:
        reader = SessionReader(bad)
    with reader:
        assert str(bad) in str(rec[0].message)
        assert reader.salvage is not None
        assert reader.salvage.kept_chunks == len(whole)
        assert reader.salvage.kept_messages == len(expected)
        assert reader.salvage.file_bytes == cut
        assert whole[-1][0] <= reader.salvage.kept_bytes <= cut  # + the chunk's indexes
        assert reader.salvage.kept_seconds == pytest.approx(
            (expected[-1][1] - expected[0][1]) / 1e9
        )
        assert reader.info.clip.name == "C_M1_T1_01"  # metadata precedes the data
        kept = [(m.topic, m.log_time_ns, m.data) for m in reader.iter_raw()]
        assert sorted(kept) == sorted(expected)
        assert [m[1] for m in kept] == [m[1] for m in expected]
        assert reader.topics[tp.FORCE].count == sum(m[0] == tp.FORCE for m in expected)
        arrays = reader.read_arrays()
        assert len(arrays.force.log_time_ns) == reader.topics[tp.FORCE].count


def test_truncated_file_strict_is_an_error(tmp_path: Path, session: Path) -> None:
    bad = tmp_path / "x.mcap"
    data = session.read_bytes()
    bad.write_bytes(data[: len(data) * 7 // 10])
    with pytest.raises(SessionDamagedError, match=r"x\.mcap.*truncated.*kept"):
        SessionReader(bad, strict=True)


def _corrupt_chunk(src: Path, dst: Path, index: int) -> int:
    """Copy ``src`` to ``dst`` with garbage inside chunk ``index``'s data; return its offset."""
    with src.open("rb") as f:
        summary = make_reader(f).get_summary()
    assert summary is not None
    ci = summary.chunk_indexes[index]
    data = bytearray(src.read_bytes())
    mid = ci.chunk_start_offset + ci.chunk_length // 2
    data[mid : mid + 64] = bytes(64)
    dst.write_bytes(bytes(data))
    return int(ci.chunk_start_offset)


def test_lost_summary_with_whole_data_is_not_damage(tmp_path: Path, session: Path) -> None:
    data = session.read_bytes()
    (summary_start,) = struct.unpack_from("<Q", data, len(data) - 8 - 29 + 9)  # the footer's
    cut = tmp_path / "s.mcap"
    cut.write_bytes(data[:summary_start])  # every chunk and the data end, no summary or footer
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        with SessionReader(cut, strict=True) as r, SessionReader(session) as whole:
            assert r.salvage is None
            assert r.topics == whole.topics


def test_damaged_chunk_found_while_reading(tmp_path: Path, session: Path) -> None:
    bad = tmp_path / "d.mcap"
    offset = _corrupt_chunk(session, bad, 3)
    chunks = len(_chunk_ends(session))
    with SessionReader(bad) as r:
        assert r.salvage is None  # the summary is intact: damage shows on reading
        total = sum(t.count for t in r.topics.values())
        with pytest.warns(UserWarning, match=r"d\.mcap: damaged.*skipped bytes"):
            msgs = list(r.iter_raw())
        assert r.salvage is not None
        assert r.salvage.kept_chunks == chunks - 1  # the chunks after it are read too
        (skipped,) = r.salvage.skipped
        assert skipped.start == offset and skipped.messages == r.salvage.lost_messages
        assert len(msgs) == r.salvage.kept_messages == total - (skipped.messages or 0)
    with SessionReader(bad, strict=True) as r, pytest.raises(SessionDamagedError, match=r"d\.mcap"):
        r.read_arrays()


def test_damaged_chunk_without_summary_is_skipped(tmp_path: Path, session: Path) -> None:
    bad = tmp_path / "e.mcap"
    offset = _corrupt_chunk(session, bad, 2)
    bad.write_bytes(bad.read_bytes()[:-100])  # and no footer
    with pytest.warns(UserWarning, match=r"e\.mcap"):
        r = SessionReader(bad)
    with r:
        assert r.salvage is not None
        assert r.salvage.kept_chunks == len(_chunk_ends(session)) - 1
        assert r.salvage.skipped[0].start == offset


@pytest.mark.parametrize(
    ("content", "error"),
    [
        (b"", NotMcapError),
        (b"PK\x03\x04 a zip file", NotMcapError),
        (fx.frame_png(1), NotMcapError),
    ],
)
def test_foreign_file_is_refused(tmp_path: Path, content: bytes, error: type[Exception]) -> None:
    path = tmp_path / "foreign.mcap"
    path.write_bytes(content)
    with pytest.raises(error, match=r"foreign\.mcap: not an MCAP file"):
        SessionReader(path)


def test_missing_file_is_a_read_error(tmp_path: Path) -> None:
    with pytest.raises(SessionReadError, match=r"nope\.mcap") as exc:
        SessionReader(tmp_path / "nope.mcap")
    assert isinstance(exc.value, OSError) and isinstance(exc.value, SessionError)


def _raw_mcap(
    path: Path,
    metadata: dict[str, dict[str, str]],
    channels: list[tuple[str, str, str, str]],
) -> None:
    """An MCAP file by hand: (topic, schema name, schema encoding, message encoding)."""
    with path.open("wb") as f:
        w = Writer(f, compression=CompressionType.ZSTD)
        w.start(profile="forcekit", library="test")
        for name, values in metadata.items():
            w.add_metadata(name, values)
        for k, (topic, schema, schema_enc, msg_enc) in enumerate(channels):
            sid = w.register_schema(schema, schema_enc, b"{}")
            cid = w.register_channel(topic, msg_enc, sid)
            w.add_message(cid, log_time=fx.START_NS + k, data=b"{}", publish_time=0)
        w.finish()  # type: ignore[no-untyped-call]


def test_missing_session_metadata(tmp_path: Path) -> None:
    path = tmp_path / "m.mcap"
    _raw_mcap(path, {}, [])
    with pytest.raises(SessionMetadataError, match=r"m\.mcap: no 'session' metadata"):
        SessionReader(path)


def test_invalid_session_metadata_names_the_field(tmp_path: Path) -> None:
    path = tmp_path / "m.mcap"
    bad = json.loads(session_metadata(fx.session_info("C_M1_T1_01"))["json"])
    del bad["rig"]
    _raw_mcap(path, {"session": {"json": json.dumps(bad)}}, [])
    with pytest.raises(SessionMetadataError, match=r"m\.mcap: invalid 'session'.*rig"):
        SessionReader(path)


def test_invalid_simulation_metadata(tmp_path: Path) -> None:
    path = tmp_path / "m.mcap"
    meta = {
        "session": session_metadata(fx.session_info("C_M1_T1_01")),
        "simulation": {"json": "{}"},
    }
    _raw_mcap(path, meta, [])
    with pytest.raises(SessionMetadataError, match=r"m\.mcap: invalid 'simulation'"):
        SessionReader(path)


def test_unknown_schema_names_file_and_topic(tmp_path: Path) -> None:
    path = tmp_path / "u.mcap"
    meta = {"session": session_metadata(fx.session_info("C_M1_T1_01"))}
    _raw_mcap(path, meta, [("/acme/thing", "acme.Thing", "jsonschema", "json")])
    with pytest.raises(UnknownSchemaError, match=r"u\.mcap: topic /acme/thing: unknown schema"):
        SessionReader(path)


def test_wrong_message_encoding_is_refused(tmp_path: Path) -> None:
    path = tmp_path / "u.mcap"
    meta = {"session": session_metadata(fx.session_info("C_M1_T1_01"))}
    _raw_mcap(path, meta, [(tp.FORCE, "forcekit.WrenchSample", "jsonschema", "cbor")])
    with pytest.raises(UnknownSchemaError, match=r"/force_sensor/wrench.*'cbor'"):
        SessionReader(path)


def test_wrong_schema_on_a_known_topic(tmp_path: Path) -> None:
    path = tmp_path / "w.mcap"
    meta = {"session": session_metadata(fx.session_info("C_M1_T1_01"))}
    _raw_mcap(path, meta, [(tp.FORCE, "forcekit.JointState", "jsonschema", "json")])
    with SessionReader(path) as r, pytest.raises(UnknownSchemaError, match="JointState"):
        r.require([tp.FORCE])


def test_missing_required_topic(tmp_path: Path) -> None:
    path = fx.write_session(
        tmp_path, seconds=0.5, skip_topics=frozenset({tp.PSM_JACOBIAN}), simulation=False
    )
    with SessionReader(path) as r:
        assert r.simulation is None
        r.require([tp.FORCE])
        with pytest.raises(MissingTopicError, match=r"C_M1_T1_01\.mcap.*/PSM/body/jacobian"):
            r.require()
        with pytest.raises(MissingTopicError, match="/PSM/body/jacobian"):
            r.read_arrays()


def test_bad_json_message_names_topic_and_time(tmp_path: Path) -> None:
    path = tmp_path / "C_M1_T1_01.mcap"
    with SessionWriter(path, fx.session_info("C_M1_T1_01")) as w:
        w.write_json(tp.FORCE, b"{not json", fx.START_NS + 42)
        w.finish()
    with SessionReader(path) as r:  # the file opens: only decoding the message fails
        assert r.topics[tp.FORCE].count == 1
        with pytest.raises(SessionFormatError, match=f"/force_sensor/wrench.*{fx.START_NS + 42}"):
            list(r.iter_decoded(tp.FORCE))


def test_close_is_idempotent_and_reading_after_close_fails(session: Path) -> None:
    r = SessionReader(session)
    r.close()
    r.close()
    with pytest.raises(SessionReadError, match="closed"):
        list(r.iter_raw())


def test_no_warning_for_an_intact_file(session: Path) -> None:
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        with SessionReader(session, strict=True) as r:
            r.read_arrays(images=False)


def test_unchunked_file_is_read_in_log_time_order(tmp_path: Path) -> None:
    """Any conformant MCAP writer's output: here messages outside chunks, out of order."""
    path = tmp_path / "u.mcap"
    with path.open("wb") as f:
        w = Writer(f, use_chunking=False)
        w.start(profile="", library="other")
        w.add_metadata("session", session_metadata(fx.session_info("C_M1_T1_01")))
        sid = w.register_schema("forcekit.WrenchSample", "jsonschema", b"{}")
        cid = w.register_channel(tp.FORCE, "json", sid)
        for t in (3, 1, 2):
            msg = WrenchSample(frame_id="sensor", device_time_s=t, force_n=[t, 0, 0],
                               torque_nm=[0, 0, 0])  # fmt: skip
            w.add_message(cid, log_time=t, publish_time=t, data=msg.model_dump_json().encode())
        w.finish()  # type: ignore[no-untyped-call]
    with SessionReader(path) as r:
        assert r.salvage is None
        assert r.topics[tp.FORCE].count == 3
        assert [m.log_time_ns for m in r.iter_raw()] == [1, 2, 3]
        assert [m.force_n[0] for _t, m in r.iter_decoded(tp.FORCE)] == [1, 2, 3]  # type: ignore[attr-defined]
