"""The fake Net F/T spoken to with raw sockets and urllib, as any RDT client would."""

from __future__ import annotations

import socket
import time
import urllib.error
import urllib.request
from collections.abc import Iterator
from dataclasses import dataclass
from typing import Any

import numpy as np
import pytest

from acquisition.drivers.rdt import (
    CalInfoRequest,
    CalInfoResponse,
    NetFTConfig,
    RdtCommand,
    RdtRecord,
    RdtRequest,
    unpack_datagram,
)
from acquisition.errors import AcquisitionError
from acquisition.fakes.faults import FaultPlan, FaultWindow
from acquisition.fakes.netft import FakeNetFT
from acquisition.fakes.wrench_sources import constant_source, sine_source, wrench_source_from_clip

_NO_PROXY = urllib.request.build_opener(urllib.request.ProxyHandler({}))


def http_get(fake: FakeNetFT, path: str) -> tuple[int, bytes]:
    url = f"http://127.0.0.1:{fake.http_port}{path}"
    try:
        with _NO_PROXY.open(url, timeout=2.0) as resp:
            return int(resp.status), bytes(resp.read())
    except urllib.error.HTTPError as exc:
        body = exc.read()
        exc.close()
        return exc.code, body


@pytest.fixture
def client() -> Iterator[socket.socket]:
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", 0))
    sock.settimeout(1.0)
    yield sock
    sock.close()


def send(sock: socket.socket, fake: FakeNetFT, command: int, count: int = 0) -> None:
    sock.sendto(RdtRequest(command, count).pack(), ("127.0.0.1", fake.rdt_port))


def receive(sock: socket.socket, n_records: int) -> list[RdtRecord]:
    out: list[RdtRecord] = []
    while len(out) < n_records:
        out.extend(unpack_datagram(sock.recv(65536)))
    return out


def quiet_for(sock: socket.socket, seconds: float) -> int:
    """Datagrams that still arrive within ``seconds``."""
    sock.settimeout(seconds)
    n = 0
    try:
        while True:
            sock.recv(65536)
            n += 1
    except TimeoutError:
        return n
    finally:
        sock.settimeout(1.0)


# -- HTTP and TCP ----------------------------------------------------------------------------


def test_serves_its_settings_page_and_takes_new_settings() -> None:
    with FakeNetFT(sine_source(), rate_hz=500, buffer_size=2, counts_per_force=123) as fake:
        status, page = http_get(fake, "/netftapi2.xml")
        config = NetFTConfig.unpack(page)
        assert status == 200
        assert (config.rate_hz, config.buffer_size, config.counts_per_force) == (500, 2, 123)
        assert config.serial == "FT-FAKE-0001"
        assert http_get(fake, "/comm.cgi?comrdtrate=7000&comrdtbsiz=40")[0] == 200
        assert (fake.rate_hz, fake.buffer_size) == (7000, 40)
        assert NetFTConfig.unpack(http_get(fake, "/netftapi2.xml")[1]).rate_hz == 7000
        assert http_get(fake, "/comm.cgi?comrdtrate=7001")[0] == 400
        assert http_get(fake, "/comm.cgi?comrdtbsiz=x")[0] == 400
        assert http_get(fake, "/nothing")[0] == 404
        assert fake.rate_hz == 7000


def test_answers_readcalinfo_over_tcp() -> None:
    with (
        FakeNetFT(sine_source(), counts_per_force=111, counts_per_torque=222) as fake,
        socket.create_connection(("127.0.0.1", fake.tcp_port), timeout=2.0) as conn,
    ):
        conn.sendall(CalInfoRequest().pack())
        answer = conn.recv(64)
    assert CalInfoResponse.unpack(answer) == CalInfoResponse(2, 3, 111, 222)


def test_ports_are_known_only_once_started() -> None:
    fake = FakeNetFT(sine_source())
    with pytest.raises(AcquisitionError, match="not started"):
        _ = fake.rdt_port
    with fake:
        assert len({fake.rdt_port, fake.http_port, fake.tcp_port}) == 3
    fake.stop()  # twice is fine


def test_refuses_rates_and_buffers_the_device_cannot_do() -> None:
    with pytest.raises(AcquisitionError, match="rate_hz"):
        FakeNetFT(sine_source(), rate_hz=7001)
    with pytest.raises(AcquisitionError, match="buffer_size"):
        FakeNetFT(sine_source(), buffer_size=41)


# -- RDT -------------------------------------------------------------------------------------


def test_streams_numbered_records_and_restarts_on_a_second_start(client: socket.socket) -> None:
    with FakeNetFT(sine_source(), rate_hz=1000) as fake:
        send(client, fake, RdtCommand.START_REALTIME)
        first = receive(client, 30)
        send(client, fake, RdtCommand.START_REALTIME)
        # Drop what was in flight before the restart, then look at the new stream.
        again: list[RdtRecord] = []
        while not again or again[0].rdt_sequence != 1:
            again = unpack_datagram(client.recv(65536))
        again += receive(client, 10)
        send(client, fake, RdtCommand.STOP)
        time.sleep(0.05)
        quiet_for(client, 0.02)
        assert quiet_for(client, 0.1) == 0
        assert not fake.streaming
    assert [r.rdt_sequence for r in first[:30]] == list(range(1, 31))
    ft = [r.ft_sequence for r in first]
    assert ft == list(range(ft[0], ft[0] + len(ft)))
    assert again[0].rdt_sequence == 1 and again[0].ft_sequence > first[-1].ft_sequence


def test_sample_count_limits_the_stream(client: socket.socket) -> None:
    with FakeNetFT(sine_source(), rate_hz=2000) as fake:
        send(client, fake, RdtCommand.START_REALTIME, 25)
        records = receive(client, 25)
        assert quiet_for(client, 0.1) == 0
    assert [r.rdt_sequence for r in records] == list(range(1, 26))


def test_buffered_mode_packs_comrdtbsiz_records_per_datagram(client: socket.socket) -> None:
    with FakeNetFT(sine_source(), rate_hz=1000, buffer_size=5) as fake:
        send(client, fake, RdtCommand.START_BUFFERED)
        sizes = [len(client.recv(65536)) for _ in range(4)]
        send(client, fake, RdtCommand.START_REALTIME)
        while len(client.recv(65536)) != 36:
            pass
    assert sizes == [5 * 36] * 4


def test_streams_to_whoever_sent_the_start(client: socket.socket) -> None:
    with (
        FakeNetFT(sine_source()) as fake,
        socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as other,
    ):
        other.bind(("127.0.0.1", 0))
        other.settimeout(1.0)
        send(client, fake, RdtCommand.START_REALTIME)
        receive(client, 5)
        send(other, fake, RdtCommand.START_REALTIME)
        assert receive(other, 5)
        quiet_for(client, 0.05)
        assert quiet_for(client, 0.1) == 0


def test_counts_are_the_source_wrench_times_counts_per_unit(client: socket.socket) -> None:
    source = constant_source((1.0, -2.0, 0.5), (0.01, 0.02, -0.03))
    with FakeNetFT(source, counts_per_force=1000, counts_per_torque=100_000) as fake:
        send(client, fake, RdtCommand.START_REALTIME)
        record = receive(client, 1)[0]
        send(client, fake, RdtCommand.SET_SOFTWARE_BIAS)
        later = receive(client, 1)
        deadline = time.monotonic() + 2.0
        while later[-1].counts != (0,) * 6 and time.monotonic() < deadline:
            later += receive(client, 1)
        later += receive(client, 5)
        bias = fake.bias_counts
    assert record.counts == (1000, -2000, 500, 1000, 2000, -3000)
    assert record.status == 0
    assert bias == record.counts
    assert all(r.counts == (0,) * 6 for r in later[-5:])


def test_ignores_requests_that_are_not_rdt(client: socket.socket) -> None:
    with FakeNetFT(sine_source()) as fake:
        client.sendto(b"hello", ("127.0.0.1", fake.rdt_port))
        client.sendto(bytes.fromhex("4321000200000000"), ("127.0.0.1", fake.rdt_port))
        send(client, fake, 0x7777)
        assert quiet_for(client, 0.1) == 0
        deadline = time.monotonic() + 1.0
        while fake.bad_requests < 3 and time.monotonic() < deadline:
            time.sleep(0.005)
        assert fake.bad_requests == 3 and not fake.streaming


def test_a_dropped_stream_stays_down_until_a_new_start(client: socket.socket) -> None:
    plan = FaultPlan(silences=(FaultWindow(start_s=0.0, duration_s=0.15, drop_stream=True),))
    with FakeNetFT(sine_source(), faults=plan) as fake:
        send(client, fake, RdtCommand.START_REALTIME)  # unheard: the device is away
        assert quiet_for(client, 0.2) == 0
        send(client, fake, RdtCommand.START_REALTIME)
        assert receive(client, 3)[0].rdt_sequence == 1


def test_error_windows_set_status_bit_31(client: socket.socket) -> None:
    plan = FaultPlan(error_windows=(FaultWindow(start_s=0.0, duration_s=60.0),))
    with FakeNetFT(sine_source(), faults=plan) as fake:
        send(client, fake, RdtCommand.START_REALTIME)
        record = receive(client, 1)[0]
    assert record.is_error


# -- sources ---------------------------------------------------------------------------------


@dataclass
class _Force:
    t_s: Any
    force_n: Any
    torque_nm: Any


@dataclass
class _Clip:
    clip: str
    force: _Force


def _ramp_clip() -> Any:
    t = np.arange(5) * 0.001  # 1 kHz, 5 samples
    force = np.stack([t * 1000, -t * 1000, np.ones(5)], axis=1)
    return _Clip("C_M1_T1_01", _Force(t, force, force * 0.01))


def test_clip_source_interpolates_and_loops() -> None:
    source = wrench_source_from_clip(_ramp_clip(), loop=True)
    force, torque = source(0.0025)
    assert force == pytest.approx([2.5, -2.5, 1.0])
    assert torque == pytest.approx([0.025, -0.025, 0.01])
    # Period 5 ms: t = 4.5 ms is halfway back from the last sample to the first.
    assert source(0.0045)[0] == pytest.approx([2.0, -2.0, 1.0])
    assert source(0.0100 + 0.001)[0] == pytest.approx([1.0, -1.0, 1.0])


def test_clip_source_holds_the_ends_without_loop() -> None:
    source = wrench_source_from_clip(_ramp_clip(), loop=False)
    assert source(-1.0)[0] == pytest.approx([0.0, 0.0, 1.0])
    assert source(10.0)[0] == pytest.approx([4.0, -4.0, 1.0])


def test_clip_source_refuses_a_short_stream() -> None:
    clip = _Clip("C_M1_T1_01", _Force(np.zeros(1), np.zeros((1, 3)), np.zeros((1, 3))))
    with pytest.raises(AcquisitionError, match="C_M1_T1_01"):
        wrench_source_from_clip(clip)  # type: ignore[arg-type]
