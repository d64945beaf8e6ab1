"""The dVRK sawSocketStreamer driver: payload parsers, the stateful parser, the driver."""

from __future__ import annotations

import contextlib
import itertools
import json
import math
import socket
import threading
import time

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from acquisition.clock import HostClock
from acquisition.drivers.base import Sample
from acquisition.drivers.dvrk import DvrkDriver
from acquisition.drivers.dvrk_codec import (
    COMMAND_TOPICS,
    ParseResult,
    PayloadError,
    StreamerParser,
    parse_payload,
)
from acquisition.errors import AcquisitionError, DeviceConnectionError
from acquisition.fakes.dvrk import DvrkFake
from acquisition.fakes.rig import free_udp_port
from acquisition.sim import SimulatedClip, simulate_clip
from schemas import topics
from schemas.conditions import ClipName
from schemas.messages import JointState, PoseSample, TwistSample, WrenchSample, message_json
from schemas.rig import DvrkSettings

JS = {
    "Name": ["a", "b"],
    "Position": [0.1, 0.2],
    "Velocity": [0.0, 1.0],
    "Effort": [0.5, -0.5],
    "Timestamp": 12.5,
    "AutomaticTimestamp": True,
    "Valid": True,
}
CP = {
    "Position": {"Rotation": [[1, 0, 0], [0, 0, -1], [0, 1, 0]], "Translation": [0.1, 0.2, -0.1]},
    "MovingFrame": "PSM2",
    "ReferenceFrame": "PSM2_base",
    "Timestamp": 3.0,
    "Valid": True,
}


def datagram(command: str, payload: object) -> bytes:
    return json.dumps({command: payload}).encode() + b"\n"


@pytest.fixture(scope="module")
def clip() -> SimulatedClip:
    return simulate_clip(
        ClipName.parse("C_M1_T1_01"), seed=3, clip_seconds=2.0, image_size=(32, 18)
    )


# -- payload layouts ------------------------------------------------------------------------------
@pytest.mark.parametrize(
    "command", ["measured_js", "setpoint_js", "jaw/measured_js", "jaw/setpoint_js"]
)
def test_joint_state_layout(command: str) -> None:
    msg = parse_payload(command, JS)
    assert isinstance(msg, JointState)
    assert msg.name == ["a", "b"] and msg.position == [0.1, 0.2] and msg.effort == [0.5, -0.5]
    assert msg.device_time_s == 12.5 and msg.valid


def test_joint_state_nulls_and_unknown_keys() -> None:
    payload = {
        "Position": [1.0] * 6,
        "Velocity": None,
        "Effort": None,
        "Timestamp": None,
        "Extra": 1,
    }
    msg = parse_payload("measured_js", payload)
    assert isinstance(msg, JointState)
    assert msg.velocity == [] and msg.effort == [] and msg.device_time_s is None
    assert msg.name == list(topics.PSM_JOINT_NAMES)


def test_pose_layout_row_major() -> None:
    msg = parse_payload("measured_cp", CP)
    assert isinstance(msg, PoseSample)
    assert msg.position_m == [0.1, 0.2, -0.1]
    # a +90° turn about x: (sin 45°, 0, 0, cos 45°); a transposed read would give the opposite sign
    assert np.allclose(msg.orientation_xyzw, [math.sqrt(0.5), 0, 0, math.sqrt(0.5)])
    assert msg.reference_frame == "PSM2_base"


def test_twist_layout() -> None:
    msg = parse_payload(
        "local/measured_cv",
        {"VelocityLinear": [1, 2, 3], "VelocityAngular": [4, 5, 6], "Timestamp": 1},
    )
    assert isinstance(msg, TwistSample)
    assert msg.linear_mps == [1, 2, 3] and msg.angular_radps == [4, 5, 6]


def test_integers_on_the_wire_become_the_floats_validation_gives() -> None:
    """JSON writes whole numbers without a point; the parser builds its messages without
    pydantic's validation, so it must turn them into floats itself."""
    identity = [[1, 0, 0], [0, 1, 0], [0, 0, 1]]
    payloads = {
        "measured_js": {"Position": [0, 1, 2, 3, 4, 5], "Velocity": [0] * 6, "Timestamp": 3},
        "jaw/setpoint_js": {"Position": [1], "Effort": [2], "Timestamp": 3},
        "measured_cp": {"Position": {"Rotation": identity, "Translation": [1, 2, 3]}},
        "local/measured_cv": {"VelocityLinear": [1, 2, 3], "VelocityAngular": [0, 0, 1]},
        "measured_cs": {"Position": {"Rotation": identity}, "Force": [1, 2, 3, 4, 5, 6]},
    }
    for command, payload in payloads.items():
        msg = parse_payload(command, payload)
        assert msg is not None, command
        validated = type(msg).model_validate(dict(vars(msg)))
        assert message_json(msg) == validated.model_dump_json().encode(), command
        assert b".0" in message_json(msg), command


def _cs(force: list[float], rotation: list[list[float]], **flags: object) -> dict[str, object]:
    return {
        "Position": {"Rotation": rotation, "Translation": [0.0, 0.0, -0.1]},
        "PositionIsValid": True,
        "Velocity": [0.0] * 6,
        "VelocityIsValid": True,
        "Force": force,
        "ForceIsValid": True,
        "Timestamp": 2.0,
        "Valid": True,
        **flags,
    }


def test_measured_cs_force_is_rotated_from_base_into_body_frame() -> None:
    # R: the tip's rotation in the base frame (body x along base y, body y along base -x).
    rotation = [[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]]
    body = np.array([1.0, 2.0, 3.0, 0.1, 0.2, 0.3])
    r = np.array(rotation)
    base = np.concatenate([r @ body[:3], r @ body[3:]]).tolist()
    msg = parse_payload("measured_cs", _cs(base, rotation))
    assert isinstance(msg, WrenchSample) and msg.frame_id == "body"
    assert np.allclose(msg.force_n, body[:3], atol=1e-12)
    assert np.allclose(msg.torque_nm, body[3:], atol=1e-12)
    assert msg.device_time_s == 2.0


def test_measured_cs_invalid_force_or_null_provides_nothing() -> None:
    eye = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]
    assert parse_payload("measured_cs", _cs([1.0] * 6, eye, ForceIsValid=False)) is None
    assert parse_payload("measured_cs", _cs([1.0] * 6, eye, PositionIsValid=False)) is None
    assert parse_payload("measured_cs", _cs(None, eye)) is None  # type: ignore[arg-type]
    assert parse_payload("measured_cs", None) is None


@pytest.mark.parametrize("command", ["body/jacobian", "body/measured_cf"])
def test_null_commands_are_not_provided_not_rejected(command: str) -> None:
    parser = StreamerParser()
    results = [parser.parse(datagram(command, None)) for _ in range(3)]
    assert all(r.not_provided == 1 and r.rejected == 0 and not r.messages for r in results)
    assert parser.not_provided == {command: 3}
    # Whatever a streamer might put there, the driver derives these topics itself.
    assert parse_payload(command, [[1.0] * 6] * 6) is None


@pytest.mark.parametrize(
    ("command", "payload"),
    [
        ("measured_js", {"Position": "x"}),
        ("measured_js", {"Position": [1, 2], "Effort": [1]}),
        ("measured_js", {"Position": []}),
        ("measured_cp", {"Position": {"Rotation": [[1, 0], [0, 1]], "Translation": [0, 0, 0]}}),
        ("measured_cp", {"Position": {"Rotation": [[0] * 3] * 3, "Translation": [0, 0, 0]}}),
        ("local/measured_cv", {"VelocityLinear": [1, 2]}),
        ("measured_cs", {"Force": [1, 2, 3], "Position": CP["Position"]}),
        ("measured_cs", {"Force": [0] * 6, "Position": {"Rotation": [[0] * 3] * 3}}),
        ("measured_cs", {"Force": [0] * 6}),
        ("measured_js", {"Position": [1.0], "Timestamp": "now"}),
        ("measured_js", {"Position": [1.0, True]}),
        ("measured_js", {"Position": [1.0, "2"]}),
        ("measured_js", {"Position": [1.0, None]}),
        ("measured_js", {"Position": [1.0, [2.0]]}),
        ("measured_js", {"Position": [1.0, 10**400]}),
        ("measured_js", {"Position": [1.0, math.nan]}),
        ("measured_js", {"Position": [1.0], "Velocity": [math.inf]}),
        ("local/measured_cv", {"VelocityLinear": [1, 2, -math.inf], "VelocityAngular": [0] * 3}),
    ],
)
def test_malformed_payloads_are_rejected(command: str, payload: object) -> None:
    parser = StreamerParser()
    result = parser.parse(datagram(command, payload))
    assert result.rejected == 1 and not result.messages


@pytest.mark.parametrize("command", sorted(COMMAND_TOPICS))
def test_every_known_command_has_a_payload_parser(command: str) -> None:
    with contextlib.suppress(PayloadError):  # a KeyError would mean no parser
        parse_payload(command, None)
    with pytest.raises(KeyError):
        parse_payload("measured_jp", None)


def test_integer_numbers_become_floats() -> None:
    message = parse_payload("measured_js", {"Position": [1, 2.5], "Velocity": [0, 1]})
    assert isinstance(message, JointState)
    assert message.position == [1.0, 2.5] and message.velocity == [0.0, 1.0]
    assert all(type(v) is float for v in (*message.position, *message.velocity))


@pytest.mark.parametrize(
    "raw",
    [
        b'{"measured_js": {"Position": [1.0]}} {"x": 1}',  # two values
        b'{"measured_js": {"Position": [1.0]}}x',  # trailing garbage
        b'\xc2\xa0{"measured_js": {"Position": [1.0]}}',  # a non-JSON space before
        b'\xff{"measured_js": {"Position": [1.0]}}',  # not UTF-8
        b"",
        b" \n",
    ],
)
def test_datagrams_that_are_not_one_json_value_are_rejected(raw: bytes) -> None:
    result = StreamerParser().parse(raw)
    assert result.rejected == 1 and not result.messages


def test_what_strict_json_refuses_is_decided_per_command_as_before() -> None:
    """``NaN``, ``Infinity``, integers past 64 bits, a lone surrogate: not RFC 8259, yet a
    packed datagram keeps its other commands; only the command whose values they are goes."""
    good = json.dumps({"measured_js": {**JS, "Timestamp": 1.0}})[1:-1]
    for bad in (
        '"setpoint_js": {"Position": [NaN]}',
        '"setpoint_js": {"Position": [-Infinity]}',
        '"setpoint_js": {"Position": [1' + "0" * 400 + "]}",
        '"setpoint_js": {"Position": [1.0], "Name": ["\\ud800"], "Timestamp": "x"}',
    ):
        result = StreamerParser().parse(("{" + good + ", " + bad + "}").encode())
        assert result.rejected == 1, bad
        assert [topic for topic, _ in result.messages] == [topics.PSM_MEASURED_JS], bad
    # An integer past 64 bits that a float holds is a number like any other.
    result = StreamerParser().parse(b'{"measured_js": {"Position": [1' + b"0" * 30 + b"]}}")
    assert result.rejected == 0
    ((_, message),) = result.messages
    assert isinstance(message, JointState) and message.position == [1e30]


@pytest.mark.parametrize(
    "raw",
    [
        b' \t{"measured_js": {"Position": [1.0]}}\r\n',
        b'\xef\xbb\xbf{"measured_js": {"Position": [1.0]}}',  # a UTF-8 byte-order mark
    ],
)
def test_json_whitespace_around_the_value_is_allowed(raw: bytes) -> None:
    result = StreamerParser().parse(raw)
    assert result.rejected == 0 and len(result.messages) == 1


def test_parse_into_gathers_a_read_and_drops_what_a_failed_datagram_gave(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    parser = StreamerParser()
    result = ParseResult()
    parser.parse_into(datagram("measured_js", {**JS, "Timestamp": 1.0}), result)
    parser.parse_into(b"not json", result)

    def broken(command: str, message: object, into: ParseResult) -> None:
        into.messages.append(("/x", JointState(device_time_s=None, name=[], position=[])))
        raise RuntimeError("a bug")

    monkeypatch.setattr(parser, "_accept", broken)
    parser.parse_into(datagram("measured_js", {**JS, "Timestamp": 1.005}), result)
    assert [topic for topic, _ in result.messages] == [topics.PSM_MEASURED_JS]
    assert result.rejected == 2 and result.failed == 1


# -- the stateful parser --------------------------------------------------------------------------
def test_duplicate_and_out_of_order_rejected_gap_counted_dropped() -> None:
    parser = StreamerParser(rate_hz=200.0)
    stamps = [1.000, 1.005, 1.005, 1.0025, 1.020]
    results = [parser.parse(datagram("measured_js", {**JS, "Timestamp": t})) for t in stamps]
    assert [len(r.messages) for r in results] == [1, 1, 0, 0, 1]
    assert sum(r.rejected for r in results) == 2
    assert results[-1].dropped == 2  # 1.010 and 1.015 never came


def test_timestamps_are_tracked_per_command() -> None:
    parser = StreamerParser()
    assert parser.parse(datagram("measured_js", JS)).messages
    assert parser.parse(datagram("setpoint_js", JS)).messages  # same stamp, other command


def test_a_still_arm_keeps_its_jacobian_duplicates_go_by_device_time_only() -> None:
    """Equal values are no proof of a duplicate: a still arm's identical joint states, each at a
    new device time, each give a Jacobian; only a repeated device time is rejected."""
    port = free_udp_port()
    still = {
        **JS,
        "Name": [f"j{i}" for i in range(6)],
        "Position": [0.1, 0.2, 0.12, 0.0, 0.0, 0.0],
        "Velocity": [0.0] * 6,
        "Effort": [0.0] * 6,
    }
    stop = threading.Event()

    def send() -> None:
        t = 20.0
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as tx:
            while not stop.is_set():
                t += 0.005
                payload = datagram("measured_js", {**still, "Timestamp": round(t, 6)})
                tx.sendto(payload, ("127.0.0.1", port))
                tx.sendto(payload, ("127.0.0.1", port))  # the same device time again
                time.sleep(0.005)

    sender = threading.Thread(target=send)
    sender.start()
    samples: list[Sample] = []
    try:
        with DvrkDriver(settings_for(port), HostClock(), open_timeout_s=2.0) as driver:
            while sum(s.topic == topics.PSM_JACOBIAN for s in samples) < 20:
                samples.extend(s for s in driver.read(0.05) if isinstance(s, Sample))
            _, rejected, _ = driver.counters.snapshot()
    finally:
        stop.set()
        sender.join()
    states = [s.message for s in samples if s.topic == topics.PSM_MEASURED_JS]
    jacobians = [s.message for s in samples if s.topic == topics.PSM_JACOBIAN]
    assert len(jacobians) == len(states) >= 20
    assert [j.device_time_s for j in jacobians] == [s.device_time_s for s in states]
    assert all(j.data == jacobians[0].data for j in jacobians)  # identical, all kept
    assert rejected >= len(states) - 1  # each repeated device time was rejected


def test_unknown_commands_ignored_not_rejected() -> None:
    result = StreamerParser().parse(datagram("measured_cs_other", {"x": 1}))
    assert result.ignored == 1 and result.rejected == 0


@given(st.binary(max_size=300))
def test_arbitrary_bytes_never_raise(data: bytes) -> None:
    result = StreamerParser().parse(data)
    assert result.rejected + result.ignored + len(result.messages) >= 0


json_values = st.recursive(
    st.none() | st.booleans() | st.floats(allow_nan=True) | st.integers() | st.text(max_size=5),
    lambda children: (
        st.lists(children, max_size=7) | st.dictionaries(st.text(max_size=9), children, max_size=5)
    ),
    max_leaves=40,
)


@settings(max_examples=100)
@given(
    st.sampled_from(
        sorted(
            [
                "measured_js",
                "jaw/setpoint_js",
                "measured_cp",
                "local/measured_cv",
                "body/measured_cf",
                "measured_cs",
                "body/jacobian",
            ]
        )
    ),
    json_values,
)
def test_arbitrary_payloads_never_raise(command: str, payload: object) -> None:
    try:
        data = json.dumps({command: payload}).encode()
    except ValueError:
        return
    result = StreamerParser().parse(data)
    assert result.rejected + len(result.messages) <= 1


@given(
    st.sampled_from(
        list(map(str.encode, [json.dumps({"measured_js": JS}), json.dumps({"measured_cp": CP})]))
    ),
    st.integers(1, 400),
)
def test_truncated_datagrams_are_rejected(full: bytes, cut: int) -> None:
    cut = min(cut, len(full) - 1)
    result = StreamerParser().parse(full[:cut])
    assert result.rejected == 1 and not result.messages


# -- the driver (contract: lifecycle, mute device, data from the fake) ---------------------
def settings_for(port: int) -> DvrkSettings:
    return DvrkSettings(driver="dvrk", bind_host="127.0.0.1", port=port, tool="T1")


def test_driver_refuses_to_open_when_nothing_arrives() -> None:
    port = free_udp_port()
    driver = DvrkDriver(settings_for(port), HostClock(), open_timeout_s=0.3)
    with pytest.raises(DeviceConnectionError, match=f"udp://127.0.0.1:{port}"):
        driver.open()
    assert not driver.is_open
    driver.close()  # idempotent after a failed open


def test_driver_lifecycle_and_every_topic(clip: SimulatedClip) -> None:
    port = free_udp_port()
    driver = DvrkDriver(settings_for(port), HostClock())
    with pytest.raises(AcquisitionError):
        driver.read(0.01)
    with DvrkFake(clip, port=port) as fake, driver:
        assert driver.is_open and "psm (dvrk)" in driver.describe()
        samples: list[Sample] = []
        deadline = time.monotonic() + 0.6
        while time.monotonic() < deadline:
            samples.extend(s for s in driver.read(0.05) if isinstance(s, Sample))
    driver.close()
    assert not driver.is_open
    with pytest.raises(AcquisitionError):
        driver.read(0.01)
    by_topic: dict[str, list[Sample]] = {}
    for s in samples:
        by_topic.setdefault(s.topic, []).append(s)
    expected = {
        topics.PSM_MEASURED_JS,
        topics.PSM_SETPOINT_JS,
        topics.JAW_MEASURED_JS,
        topics.JAW_SETPOINT_JS,
        topics.PSM_MEASURED_CP,
        topics.PSM_MEASURED_CV,
        topics.PSM_MEASURED_CF,
        topics.PSM_JACOBIAN,
    }
    assert set(by_topic) == expected
    for topic, items in by_topic.items():
        assert [s.sequence for s in items] == list(range(len(items))), topic
        assert all(b.host_time_ns >= a.host_time_ns for a, b in itertools.pairwise(items))
    js = by_topic[topics.PSM_MEASURED_JS]
    assert len(js) > 10
    first = js[0].message
    assert isinstance(first, JointState)
    i = int(np.argmin(np.abs(clip.psm.device_time_s - first.device_time_s)))
    assert np.allclose(first.position, clip.psm.measured_position[i])
    pose = by_topic[topics.PSM_MEASURED_CP][0].message
    assert isinstance(pose, PoseSample)
    q = clip.psm.tip_orientation_xyzw[i]
    assert np.allclose(np.abs(np.dot(pose.orientation_xyzw, q)), 1.0, atol=1e-9)
    c = driver.counters.snapshot()
    assert c[0] == len(samples) and c[1] == 0 and fake.datagrams_sent > 0
    assert set(driver.parser.not_provided) == {"body/jacobian", "body/measured_cf"}
    notices = driver.notices()
    assert len(notices) == 2 and all("null" in n for n in notices)
    assert driver.notices() == []  # shown once
    info = driver.device_info()
    assert "computed" in info.streams[topics.PSM_JACOBIAN]
    assert "measured_cs" in info.streams[topics.PSM_MEASURED_CF]


def test_driver_listening_port_taken_is_a_connection_error() -> None:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as other:
        other.bind(("127.0.0.1", 0))
        port = other.getsockname()[1]
        driver = DvrkDriver(settings_for(port), HostClock(), open_timeout_s=0.2)
        with pytest.raises(DeviceConnectionError, match="cannot listen"):
            driver.open()


def test_a_read_stopped_by_a_flood_says_input_is_still_waiting() -> None:
    """A read drains at most its bound; the driver then says input still waits (the recorder's
    floor must not move past what it has not read), and the next read that empties the socket
    says it does not."""
    port = free_udp_port()
    stop = threading.Event()
    t = [30.0]

    def js() -> bytes:
        t[0] += 0.005
        return datagram("measured_js", {**JS, "Timestamp": round(t[0], 6)})

    def send() -> None:
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as tx:
            while not stop.is_set():
                tx.sendto(js(), ("127.0.0.1", port))
                time.sleep(0.005)

    sender = threading.Thread(target=send)
    sender.start()
    try:
        with DvrkDriver(settings_for(port), HostClock(), open_timeout_s=2.0) as driver:
            stop.set()
            sender.join()
            while driver.read(0.05):  # empty the socket of what the sender left
                pass
            assert not driver.backlog
            with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as tx:
                for _ in range(1500):
                    tx.sendto(js(), ("127.0.0.1", port))
            first = [s for s in driver.read(0.5) if s.topic == topics.PSM_MEASURED_JS]
            assert driver.backlog and len(first) == 1024
            rest = [s for s in driver.read(0.5) if s.topic == topics.PSM_MEASURED_JS]
            assert not driver.backlog and rest
            assert min(s.host_time_ns for s in rest) >= max(s.host_time_ns for s in first)
    finally:
        stop.set()
        sender.join()
