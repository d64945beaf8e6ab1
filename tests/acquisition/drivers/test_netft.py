"""The Net F/T driver against the fake device: calibration, modes, bias, sequence checks, faults."""

from __future__ import annotations

import socket
import socketserver
import struct
import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager
from typing import Any

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from acquisition.clock import HostClock
from acquisition.drivers.base import Sample
from acquisition.drivers.netft import CALINFO_ATTACHMENT, XML_ATTACHMENT, NetFTDriver
from acquisition.drivers.rdt import STATUS_ERROR_BIT, RdtRecord, pack_datagram
from acquisition.errors import DeviceConnectionError, DeviceError
from acquisition.fakes.faults import FaultPlan, FaultWindow
from acquisition.fakes.netft import FakeNetFT
from acquisition.fakes.wrench_sources import constant_source, sine_source
from schemas.messages import WrenchSample
from schemas.rig import NetFTSettings
from schemas.topics import FORCE
from tests.acquisition.drivers.contract import DriverCase, DriverContract


def free_port() -> int:
    """A loopback port nothing listens on (bound, then released)."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


@contextmanager
def netft_device(buffer_size: int = 1, source: str = "http") -> Iterator[NetFTSettings]:
    with FakeNetFT(sine_source(), rate_hz=1000, buffer_size=buffer_size) as fake:
        yield fake.settings(calibration_source=source)


def absent_http() -> tuple[NetFTSettings, str]:
    port = free_port()
    s = NetFTSettings(driver="netft", host="127.0.0.1", http_port=port, rdt_port=free_port())
    return s, f"127.0.0.1:{port}"


def absent_tcp() -> tuple[NetFTSettings, str]:
    port = free_port()
    s = NetFTSettings(
        driver="netft", host="127.0.0.1", calibration_port=port, calibration_source="tcp"
    )
    return s, f"tcp://127.0.0.1:{port}"


NETFT_CASE = DriverCase("netft", netft_device, absent_http, rate_hz=1000.0)
NETFT_BUFFERED_CASE = DriverCase(
    "netft-buffered", lambda: netft_device(buffer_size=8), absent_http, rate_hz=1000.0
)
NETFT_TCP_CASE = DriverCase("netft-tcp", lambda: netft_device(source="tcp"), absent_tcp, 1000.0)


class TestNetFTContract(DriverContract, case=NETFT_CASE): ...


class TestNetFTBufferedContract(DriverContract, case=NETFT_BUFFERED_CASE): ...


class TestNetFTTcpContract(DriverContract, case=NETFT_TCP_CASE): ...


# -- helpers ---------------------------------------------------------------------------------


def read_for(driver: NetFTDriver, seconds: float) -> list[Sample]:
    out: list[Sample] = []
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        out.extend(s for s in driver.read(0.05) if isinstance(s, Sample))
    return out


def read_until(driver: NetFTDriver, n: int, limit_s: float = 5.0) -> list[Sample]:
    out: list[Sample] = []
    end = time.monotonic() + limit_s
    while len(out) < n and time.monotonic() < end:
        out.extend(s for s in driver.read(0.05) if isinstance(s, Sample))
    return out


def drain(driver: NetFTDriver) -> list[Sample]:
    """Read until the driver has nothing left (the fake has been stopped)."""
    out: list[Sample] = []
    while batch := driver.read(0.15):
        out.extend(s for s in batch if isinstance(s, Sample))
    return out


def wrench(sample: Sample) -> WrenchSample:
    message = sample.message
    assert isinstance(message, WrenchSample)
    return message


def open_driver(fake: FakeNetFT, **overrides: Any) -> NetFTDriver:
    settings = fake.settings().model_copy(update=overrides)
    return NetFTDriver(NetFTSettings.model_validate(settings.model_dump()), HostClock())


# -- calibration and settings ----------------------------------------------------------------


def test_scales_counts_with_the_calibration_read_over_http() -> None:
    source = constant_source((1.5, -2.25, 3.0), (0.125, -0.0625, 0.01))
    with (
        FakeNetFT(source, counts_per_force=2_000_000, counts_per_torque=500_000) as fake,
        open_driver(fake) as driver,
    ):
        samples = read_until(driver, 5)
        attachments = driver.attachments()
        info = driver.device_info()
    m = wrench(samples[-1])
    assert m.force_n == pytest.approx([1.5, -2.25, 3.0], abs=1e-6)
    assert m.torque_nm == pytest.approx([0.125, -0.0625, 0.01], abs=4e-6)
    assert m.frame_id == "sensor"
    assert samples[-1].topic == FORCE
    assert b"<cfgcpf>2000000</cfgcpf>" in attachments[XML_ATTACHMENT]
    assert info.serial == "FT-FAKE-0001" and "Nano17" in info.model


def test_reads_the_calibration_over_tcp_when_configured() -> None:
    source = constant_source((0.5, 0.25, -1.0), (0.01, 0.02, 0.03))
    with (
        FakeNetFT(source, counts_per_force=4_000_000, counts_per_torque=250_000) as fake,
        open_driver(fake, calibration_source="tcp", http_port=free_port()) as driver,
    ):
        samples = read_until(driver, 5)
        raw = driver.attachments()[CALINFO_ATTACHMENT]
    assert len(raw) == 24 and raw[:2] == b"\x12\x34"
    m = wrench(samples[-1])
    assert m.force_n == pytest.approx([0.5, 0.25, -1.0], abs=1e-6)
    assert m.torque_nm == pytest.approx([0.01, 0.02, 0.03], abs=1e-5)


def test_writes_rate_and_buffer_size_that_differ_from_the_rig_settings() -> None:
    with (
        FakeNetFT(sine_source(), rate_hz=250, buffer_size=1) as fake,
        open_driver(fake, rate_hz=2000, buffer_size=5) as driver,
    ):
        samples = read_until(driver, 50)
        assert (fake.rate_hz, fake.buffer_size) == (2000, 5)
        assert (driver.rate_hz, driver.buffer_size) == (2000.0, 5)
    last = wrench(samples[-1])
    assert last.ft_sequence is not None
    assert last.device_time_s == pytest.approx(last.ft_sequence / 2000.0)


@contextmanager
def one_answer_server(answer: bytes, *, http: bool) -> Iterator[int]:
    """A loopback server giving ``answer`` to every request (as an HTTP 200 body, or raw over
    TCP after reading the 20-byte calibration command); yields its port."""

    class Handler(socketserver.BaseRequestHandler):
        def handle(self) -> None:
            conn: socket.socket = self.request
            conn.settimeout(1.0)
            if http:
                conn.recv(4096)
                head = f"HTTP/1.0 200 OK\r\nContent-Length: {len(answer)}\r\n\r\n"
                conn.sendall(head.encode() + answer)
            else:
                conn.recv(20)
                conn.sendall(answer)

    server = socketserver.TCPServer(("127.0.0.1", 0), Handler)
    thread = threading.Thread(target=server.serve_forever, args=(0.05,))
    thread.start()
    try:
        yield int(server.server_address[1])
    finally:
        server.shutdown()
        thread.join()
        server.server_close()


@pytest.mark.parametrize(
    ("answer", "http", "match"),
    [
        (b"<html>not the device</html>", True, "<html>"),
        (b"<netft><cfgcpf>0</cfgcpf></netft>", True, "cfgcpf"),
        (struct.pack(">HBBII6H", 0x4321, 2, 3, 1, 1, 1, 1, 1, 1, 1, 1), False, "header"),
        (b"\x12\x34\x02", False, "24"),
    ],
    ids=["html-page", "bad-counts", "wrong-header", "short-answer"],
)
def test_refuses_a_calibration_that_is_not_the_devices(
    answer: bytes, http: bool, match: str
) -> None:
    with one_answer_server(answer, http=http) as port:
        source = "http" if http else "tcp"
        settings = NetFTSettings(
            driver="netft",
            host="127.0.0.1",
            http_port=port,
            calibration_port=port,
            calibration_source=source,
        )
        driver = NetFTDriver(settings, HostClock())
        with pytest.raises(DeviceError, match=match) as info:
            driver.open()
    assert f"127.0.0.1:{port}" in str(info.value)
    assert not driver.is_open


def test_refuses_a_device_whose_settings_page_is_not_netft_xml() -> None:
    with FakeNetFT(sine_source()) as fake:
        # Point HTTP at the calibration TCP port: it answers, but not with HTTP/XML.
        driver = open_driver(fake, http_port=fake.tcp_port)
        with pytest.raises((DeviceError, DeviceConnectionError)):
            driver.open()


# -- streaming modes -------------------------------------------------------------------------


def test_buffered_mode_gives_one_sample_per_record_in_order() -> None:
    with (
        FakeNetFT(sine_source(), rate_hz=1000, buffer_size=10) as fake,
        open_driver(fake) as driver,
    ):
        samples = read_until(driver, 200)
        fake.stop()  # the sender has finished: its counters are settled
        datagrams, records = fake.datagrams_sent, fake.records_sent
    seq = [s.sequence for s in samples]
    assert seq[:200] == list(range(1, 201))
    assert records >= 200 and records == 10 * datagrams


def test_a_7khz_burst_arrives_whole() -> None:
    with FakeNetFT(sine_source(), rate_hz=7000) as fake, open_driver(fake) as driver:
        samples = read_until(driver, 2100)
        _, rejected, dropped = driver.counters.snapshot()
    assert [s.sequence for s in samples[:2100]] == list(range(1, 2101))
    assert (rejected, dropped) == (0, 0)


def test_software_bias_zeroes_the_current_reading() -> None:
    source = constant_source((2.0, -1.0, 4.0), (0.1, 0.2, 0.3))
    with FakeNetFT(source) as fake, open_driver(fake, bias_on_start=False) as driver:
        before = read_until(driver, 3)
        driver.set_bias()
        deadline = time.monotonic() + 2.0
        while time.monotonic() < deadline and fake.bias_counts == (0,) * 6:
            read_for(driver, 0.01)
        after = read_for(driver, 0.05)
    assert wrench(before[-1]).force_n == pytest.approx([2.0, -1.0, 4.0], abs=1e-6)
    assert wrench(after[-1]).force_n == pytest.approx([0.0, 0.0, 0.0], abs=1e-6)
    assert wrench(after[-1]).torque_nm == pytest.approx([0.0, 0.0, 0.0], abs=1e-6)


def test_bias_on_start_is_sent_when_configured() -> None:
    with (
        FakeNetFT(constant_source((1.0, 1.0, 1.0))) as fake,
        open_driver(fake, bias_on_start=True) as driver,
    ):
        read_until(driver, 20)
        assert fake.bias_counts[:3] == (1_000_000,) * 3


# -- sequence checks, status, silence --------------------------------------------------------


def test_counts_a_gap_in_rdt_sequence_as_dropped() -> None:
    plan = FaultPlan(silences=(FaultWindow(start_s=0.15, duration_s=0.1),))
    with (
        FakeNetFT(sine_source(), faults=plan) as fake,
        open_driver(fake, silence_timeout_s=1.0) as driver,
    ):
        samples = read_for(driver, 0.45)
        fake.stop()
        samples += drain(driver)
        _, _, dropped = driver.counters.snapshot()
        restarts = driver.restarts
    silenced = fake.faults.counts.silenced
    assert silenced > 50
    assert dropped == silenced
    assert restarts == 0
    seq = [s.sequence for s in samples]
    assert seq == sorted(seq) and seq[-1] - seq[0] + 1 == len(seq) + dropped


def test_keeps_and_counts_records_with_the_error_status_bit() -> None:
    plan = FaultPlan(error_windows=(FaultWindow(start_s=0.1, duration_s=0.1),))
    with FakeNetFT(sine_source(), faults=plan) as fake, open_driver(fake) as driver:
        samples = read_for(driver, 0.35)
        fake.stop()
        samples += drain(driver)
        errors = driver.error_records
        received, _, dropped = driver.counters.snapshot()
    flagged = [s for s in samples if (wrench(s).status or 0) & STATUS_ERROR_BIT]
    assert 50 <= len(flagged) == errors == fake.faults.counts.error_flagged
    assert received == len(samples) and dropped == 0


def test_restarts_the_stream_after_the_device_falls_silent() -> None:
    plan = FaultPlan(silences=(FaultWindow(start_s=0.2, duration_s=0.35, drop_stream=True),))
    with (
        FakeNetFT(sine_source(), faults=plan) as fake,
        open_driver(fake, silence_timeout_s=0.1) as driver,
    ):
        first = read_for(driver, 0.4)
        assert driver.silent or driver.restarts >= 1
        later = read_for(driver, 0.5)
        restarts, silent = driver.restarts, driver.silent
        starts = fake.starts
    assert first and later
    assert restarts >= 2  # it kept asking while the device was away
    assert not silent and starts >= 2
    # The new stream counts from 1 again; the sensor's counter ran on.
    ft_before, ft_after = wrench(first[-1]).ft_sequence, wrench(later[-1]).ft_sequence
    assert ft_before is not None and ft_after is not None
    assert ft_after > ft_before
    assert later[-1].sequence < ft_after


# -- faults ----------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("plan", "kind"),
    [
        (FaultPlan(garbage_rate_hz=200.0, seed=1), "garbage"),
        (FaultPlan(wrong_header_rate_hz=200.0, seed=2), "wrong_header"),
    ],
    ids=["garbage", "wrong-header"],
)
def test_rejects_bad_datagrams_and_keeps_streaming(plan: FaultPlan, kind: str) -> None:
    with FakeNetFT(sine_source(), faults=plan) as fake, open_driver(fake) as driver:
        samples = read_for(driver, 0.3)
        fake.stop()
        samples += drain(driver)
        received, rejected, dropped = driver.counters.snapshot()
    injected = getattr(fake.faults.counts, kind)
    assert injected >= 30
    assert rejected == injected
    assert dropped == 0 and received == len(samples) >= 250


def test_truncated_records_are_rejected_and_their_records_dropped() -> None:
    plan = FaultPlan(truncate_probability=0.2, seed=3)
    with FakeNetFT(sine_source(), buffer_size=4, faults=plan) as fake, open_driver(fake) as driver:
        read_for(driver, 0.3)
        fake.stop()
        drain(driver)
        received, rejected, dropped = driver.counters.snapshot()
    truncated = fake.faults.counts.truncated
    assert truncated >= 5
    assert rejected == truncated
    # A cut datagram's records show up as a gap once the next whole one arrives.
    assert 4 * (truncated - 1) <= dropped <= 4 * truncated
    assert received + dropped in range(fake.records_sent - 4, fake.records_sent + 1)


def test_duplicated_datagrams_are_rejected_record_by_record() -> None:
    plan = FaultPlan(duplicate_probability=0.2, seed=4)
    with FakeNetFT(sine_source(), buffer_size=3, faults=plan) as fake, open_driver(fake) as driver:
        samples = read_for(driver, 0.3)
        fake.stop()
        samples += drain(driver)
        received, rejected, dropped = driver.counters.snapshot()
    assert fake.faults.counts.duplicated >= 5
    assert rejected == 3 * fake.faults.counts.duplicated
    assert dropped == 0 and received == fake.records_sent == len(samples)
    assert len({s.sequence for s in samples}) == len(samples)


# -- parsing untrusted bytes -----------------------------------------------------------------


def _parser() -> NetFTDriver:
    s = NetFTSettings(driver="netft", host="127.0.0.1")
    return NetFTDriver(s, HostClock())


@settings(max_examples=300, deadline=None)
@given(st.binary(max_size=1500))
def test_any_bytes_are_parsed_or_counted_as_rejected(data: bytes) -> None:
    driver = _parser()
    samples = driver.parse_datagram(data, 0)
    received, rejected, dropped = driver.counters.snapshot()
    assert received == len(samples)
    if len(data) % 36 or not data or len(data) > 40 * 36:
        assert (received, rejected) == (0, 1)
    else:
        # Records whose counters jumped are held until later records decide.
        held = driver._ft_track.pending + driver._rdt_track.pending
        assert received + rejected + held == len(data) // 36
    assert dropped >= 0


def _record(rdt: int, ft: int, status: int = 0) -> RdtRecord:
    return RdtRecord(rdt, ft, status, (1, 2, 3, 4, 5, 6))


def test_sequence_rules_on_hand_made_datagrams() -> None:
    driver = _parser()
    parse = driver.parse_datagram
    assert len(parse(pack_datagram([_record(1, 10), _record(2, 11)]), 0)) == 2
    assert parse(pack_datagram([_record(2, 11)]), 0) == []  # duplicate
    assert parse(pack_datagram([_record(1, 10)]), 0) == []  # out of order
    assert len(parse(pack_datagram([_record(6, 15)]), 0)) == 1  # gap of 3
    # A new stream (rdt_sequence back to 3, 2 missed): held until 3 records confirm it.
    assert parse(pack_datagram([_record(3, 40)]), 0) == []
    assert parse(pack_datagram([_record(4, 41, STATUS_ERROR_BIT | 5)]), 0) == []
    released = parse(pack_datagram([_record(5, 42)]), 0)
    assert [s.sequence for s in released] == [3, 4, 5]
    assert wrench(released[1]).status == STATUS_ERROR_BIT | 5
    assert driver.counters.snapshot() == (6, 2, 3 + 2)
    assert driver.error_records == 1
    assert driver.sequence_restarts == 1 and driver.outliers == 0
