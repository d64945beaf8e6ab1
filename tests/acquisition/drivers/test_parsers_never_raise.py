"""Every parser turns every input into a sample or a counted rejection, never an exception:
random bytes and mutations of genuine input (flipped, inserted, deleted, overwritten bytes)
for the RDT record and datagram, the ``netftapi2.xml`` page, the READCALINFO answer, the Net
CANbus answers and the dVRK streamer's JSON."""

from __future__ import annotations

import contextlib
import json
import math
import socket
import threading
import time
from collections.abc import Callable
from http.server import BaseHTTPRequestHandler, HTTPServer
from typing import Any

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from acquisition.clock import HostClock
from acquisition.drivers.base import Sample
from acquisition.drivers.dvrk import DvrkDriver
from acquisition.drivers.dvrk_codec import (
    COMMAND_TOPICS,
    PayloadError,
    StreamerParser,
    parse_payload,
)
from acquisition.drivers.netcan import (
    CanDecodeError,
    CountsAnswer,
    FirmwareAnswer,
    GaugeAnswer,
    MatrixRowAnswer,
    SerialAnswer,
    UnitsAnswer,
)
from acquisition.drivers.netft import NetFTDriver
from acquisition.drivers.rdt import (
    CalInfoResponse,
    NetFTConfig,
    RdtDecodeError,
    RdtRecord,
    force_scale_to_n,
    pack_datagram,
    torque_scale_to_nm,
    unpack_datagram,
)
from acquisition.errors import DeviceError
from acquisition.fakes.rig import free_udp_port
from schemas import topics
from schemas.rig import DvrkSettings, NetFTSettings

EXAMPLES = settings(max_examples=200, deadline=None, suppress_health_check=[HealthCheck.too_slow])


@st.composite
def mutated(draw: st.DrawFn, genuine: bytes) -> bytes:
    """``genuine`` with 1-8 random edits: flip a bit, overwrite, insert or delete a byte."""
    data = bytearray(genuine)
    for _ in range(draw(st.integers(1, 8))):
        kind = draw(st.sampled_from(["flip", "set", "insert", "delete"]))
        at = draw(st.integers(0, max(len(data) - 1, 0)))
        if kind == "insert" or not data:
            data.insert(at, draw(st.integers(0, 255)))
        elif kind == "delete":
            del data[at]
        elif kind == "flip":
            data[at] ^= 1 << draw(st.integers(0, 7))
        else:
            data[at] = draw(st.integers(0, 255))
    return bytes(data)


def inputs(genuine: bytes, max_size: int = 600) -> st.SearchStrategy[bytes]:
    return st.binary(max_size=max_size) | mutated(genuine)


def decodes_or_refuses(parse: Callable[[bytes], Any], error: type[Exception], data: bytes) -> None:
    with contextlib.suppress(error):
        parse(data)


# -- Net F/T --------------------------------------------------------------------------------------
RECORD = RdtRecord(41, 1041, 0, (100, -200, 300, -4, 5, -6))
DATAGRAM = pack_datagram([RdtRecord(41 + i, 1041 + i, 0, (i, 0, 0, 0, 0, 0)) for i in range(4)])
CONFIG = NetFTConfig(1_000_000, 1_000_000, 1000, 4, product="Net F/T", serial="FT1").pack()
CALINFO = CalInfoResponse(2, 3, 1_000_000, 1_000_000).pack()


@EXAMPLES
@given(inputs(RECORD.pack(), 80))
def test_rdt_record(data: bytes) -> None:
    decodes_or_refuses(RdtRecord.unpack, RdtDecodeError, data)


@EXAMPLES
@given(inputs(DATAGRAM, 1500))
def test_rdt_datagram_codec(data: bytes) -> None:
    decodes_or_refuses(unpack_datagram, RdtDecodeError, data)


@EXAMPLES
@given(st.lists(inputs(DATAGRAM, 400), min_size=1, max_size=6))
def test_rdt_datagrams_through_the_driver_are_samples_or_rejections(batch: list[bytes]) -> None:
    driver = NetFTDriver(NetFTSettings(driver="netft", host="127.0.0.1"), HostClock())
    records = 0
    for data in [DATAGRAM, *batch]:
        ok = bool(data) and len(data) % 36 == 0 and len(data) // 36 <= 40
        records += len(data) // 36 if ok else 1
        driver.parse_datagram(data, 0)
    received, rejected, dropped = driver.counters.snapshot()
    held = driver._ft_track.pending + driver._rdt_track.pending
    assert received + rejected + held == records
    assert 0 <= dropped < 2**32


@EXAMPLES
@given(inputs(CONFIG, 800))
def test_netftapi2_xml(data: bytes) -> None:
    try:
        config = NetFTConfig.unpack(data)
    except RdtDecodeError:
        return
    decodes_or_refuses(lambda _: force_scale_to_n(config.force_unit), RdtDecodeError, b"")
    decodes_or_refuses(lambda _: torque_scale_to_nm(config.torque_unit), RdtDecodeError, b"")


@pytest.mark.parametrize("encoding", ["utf-9", "no-such-codec", "utf-16"])
def test_netftapi2_xml_with_a_bad_encoding_is_a_decode_error(encoding: str) -> None:
    page = CONFIG.replace(b'encoding="utf-8"', f'encoding="{encoding}"'.encode())
    with pytest.raises(RdtDecodeError, match=r"netftapi2\.xml"):
        NetFTConfig.unpack(page)


@EXAMPLES
@given(inputs(CALINFO, 60))
def test_readcalinfo_answer(data: bytes) -> None:
    try:
        answer = CalInfoResponse.unpack(data)
    except RdtDecodeError:
        return
    assert force_scale_to_n(answer.force_unit) > 0 and torque_scale_to_nm(answer.torque_unit) > 0


class _BadEncodingPage(BaseHTTPRequestHandler):
    def do_GET(self) -> None:
        body = CONFIG.replace(b'encoding="utf-8"', b'encoding="utf-9"')
        self.send_response(200)
        self.send_header("Content-Length", str(len(body)))
        self.end_headers()
        self.wfile.write(body)

    def log_message(self, format: str, *args: Any) -> None:
        pass


def test_a_device_serving_a_bad_encoding_is_a_device_error_naming_it() -> None:
    server = HTTPServer(("127.0.0.1", 0), _BadEncodingPage)
    threading.Thread(target=server.serve_forever, daemon=True).start()
    try:
        port = server.server_address[1]
        s = NetFTSettings(driver="netft", host="127.0.0.1", http_port=port)
        with pytest.raises(DeviceError, match=f"127.0.0.1:{port}/netftapi2.xml: .*encoding"):
            NetFTDriver(s, HostClock()).open()
    finally:
        server.shutdown()
        server.server_close()


# -- Net CANbus -----------------------------------------------------------------------------------
GAUGES = GaugeAnswer(0, (1, -2, 3, -4, 5, -6)).pack()
ROW = MatrixRowAnswer((0.5, -1.0, 2.0, 0.0, 1e-3, 7.0)).pack()


@EXAMPLES
@given(inputs(GAUGES[0], 16), inputs(GAUGES[1], 16))
def test_netcan_gauge_answer(first: bytes, second: bytes) -> None:
    decodes_or_refuses(lambda _: GaugeAnswer.unpack(first, second), CanDecodeError, b"")


@EXAMPLES
@given(inputs(ROW[0], 16), inputs(ROW[1], 16), inputs(ROW[2], 16))
def test_netcan_matrix_row_answer(a: bytes, b: bytes, c: bytes) -> None:
    try:
        row = MatrixRowAnswer.unpack((a, b, c))
    except CanDecodeError:
        return
    assert all(math.isfinite(v) for v in row.values)


@EXAMPLES
@given(
    st.sampled_from(
        [
            (SerialAnswer.unpack, SerialAnswer("FT12345").pack()),
            (CountsAnswer.unpack, CountsAnswer(1_000_000, 1_000_000).pack()),
            (UnitsAnswer.unpack, UnitsAnswer().pack()),
            (FirmwareAnswer.unpack, FirmwareAnswer(1, 2, 3).pack()),
        ]
    ).flatmap(lambda pair: st.tuples(st.just(pair[0]), inputs(pair[1], 16)))
)
def test_netcan_identity_answers(case: tuple[Callable[[bytes], Any], bytes]) -> None:
    parse, data = case
    decodes_or_refuses(parse, CanDecodeError, data)


# -- dVRK -----------------------------------------------------------------------------------------
JS = {"Position": [0.1] * 6, "Velocity": [0.0] * 6, "Effort": [0.2] * 6, "Timestamp": 12.5}
STREAMER = [
    json.dumps({"measured_js": JS}).encode(),
    json.dumps({"body/measured_cf": {"Force": [1, 2, 3, 4, 5, 6], "Timestamp": 1.0}}).encode(),
    json.dumps({"body/jacobian": [[1.5] * 6] * 6}).encode(),
    json.dumps(
        {
            "measured_cp": {
                "Position": {"Rotation": [[1, 0, 0], [0, 1, 0], [0, 0, 1]], "Translation": [0] * 3},
                "Timestamp": 3.0,
            }
        }
    ).encode(),
]


@EXAMPLES
@given(st.lists(st.sampled_from(STREAMER).flatmap(inputs) | st.binary(max_size=300), max_size=8))
def test_streamer_json_is_messages_or_rejections(batch: list[bytes]) -> None:
    parser = StreamerParser()
    for data in batch:
        result = parser.parse(data)
        assert result.failed == 0  # the parser's own safety net never had to catch anything
        assert {topic for topic, _ in result.messages} <= set(COMMAND_TOPICS.values())


@EXAMPLES
@given(
    st.sampled_from(["measured_js", "measured_cp", "body/measured_cf", "body/jacobian"]),
    st.sampled_from([10**400, -(10**400), 1e308, -1e308, 2**64]),
)
def test_payloads_with_absurd_numbers_are_payload_errors(command: str, number: int) -> None:
    payloads = [
        {**JS, "Position": [number] * 6},
        {**JS, "Timestamp": number},
        {"Force": [number] * 6, "Timestamp": 1.0},
        [[number] * 6] * 6,
    ]
    for payload in payloads:
        with contextlib.suppress(PayloadError):
            parse_payload(command, payload)


def test_a_live_stream_loses_no_batch_to_one_poison_datagram() -> None:
    """Genuine datagrams around poison ones, all queued before one read: none is lost."""
    port = free_udp_port()
    driver = DvrkDriver(DvrkSettings(driver="dvrk", bind_host="127.0.0.1", port=port), HostClock())
    sender = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    stop = threading.Event()

    def announce() -> None:  # the driver's open() waits for a first datagram
        while not stop.is_set():
            sender.sendto(json.dumps({"setpoint_js": JS}).encode(), ("127.0.0.1", port))
            time.sleep(0.01)

    announcer = threading.Thread(target=announce, daemon=True)
    announcer.start()
    try:
        with driver:
            stop.set()
            announcer.join()
            while driver.read(0.05):
                pass  # what the announcer sent
            before = driver.counters.snapshot()
            poisons = [
                b'{"measured_js": {"Position": [0,0,0,0,0,0], "Timestamp": 1e308}}',
                b'{"measured_js": {"Position": [1e999999], "Timestamp": 3}}',
                b'{"measured_js": {"Position": [' + b"9" * 4000 + b'], "Timestamp": 3}}',
            ]
            for i in range(60):
                stamp = 100.0 + i / 200
                sender.sendto(
                    json.dumps({"measured_js": {**JS, "Timestamp": stamp}}).encode(),
                    ("127.0.0.1", port),
                )
                if i % 20 == 10:
                    sender.sendto(poisons[i // 20], ("127.0.0.1", port))
            time.sleep(0.2)  # all queued in the socket: one read drains them together
            batches = [driver.read(0.5)]
            while batches[-1]:
                batches.append(driver.read(0.1))
            after = driver.counters.snapshot()
    finally:
        stop.set()
        sender.close()
    got = [
        getattr(s.message, "device_time_s", None)
        for batch in batches
        for s in batch
        if isinstance(s, Sample) and s.topic == topics.PSM_MEASURED_JS
    ]
    assert got == [100.0 + i / 200 for i in range(60)]
    assert after[1] - before[1] == 3  # the three poisons, each counted once
