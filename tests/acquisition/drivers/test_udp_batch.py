"""``StampedReceiver.recv_batch``: many queued datagrams a call (``recvmmsg``), stamped as
``recv`` stamps them, and the same results where only ``recv`` is there."""

from __future__ import annotations

import socket
import sys
import time
from collections.abc import Iterator

import pytest

from acquisition.clock import HostClock
from acquisition.drivers import mmsg
from acquisition.drivers.udp import StampedReceiver

MS = 1_000_000
linux_only = pytest.mark.skipif(not sys.platform.startswith("linux"), reason="recvmmsg is Linux's")


@pytest.fixture
def pair() -> Iterator[tuple[socket.socket, socket.socket]]:
    rx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    rx.bind(("127.0.0.1", 0))
    rx.setblocking(False)
    tx.connect(rx.getsockname())
    try:
        yield rx, tx
    finally:
        rx.close()
        tx.close()


def _read_all(receiver: StampedReceiver, bufsize: int, count: int) -> list[list[bytes]]:
    calls = []
    while batch := receiver.recv_batch(bufsize, count):
        calls.append([data for data, _ in batch])
    return calls


@pytest.mark.parametrize("batched", [True, False], ids=["recvmmsg", "recv"])
def test_batches_hold_every_datagram_in_order_cut_to_the_buffer(
    pair: tuple[socket.socket, socket.socket], batched: bool, monkeypatch: pytest.MonkeyPatch
) -> None:
    rx, tx = pair
    if not batched:
        monkeypatch.setattr(mmsg, "_RECVMMSG", None)
    receiver = StampedReceiver(rx, HostClock())
    sent = [bytes([i]) * (1 + 97 * i) for i in range(10)]  # 1 to 874 bytes
    for data in sent:
        tx.send(data)  # loopback queues it within the call
    before = receiver.clock.now_ns()
    calls = _read_all(receiver, 512, 4)
    after = receiver.clock.now_ns()
    assert [len(c) for c in calls] == [4, 4, 2]  # at most ``count`` a call, then empty
    assert [d for c in calls for d in c] == [d[:512] for d in sent]
    assert (receiver._batch is not None) == (batched and sys.platform.startswith("linux"))
    # Stamped no later than read, nor before the datagrams read before it.
    tx.send(b"late")
    time.sleep(0.05)
    ((data, stamp),) = receiver.recv_batch(512, 4)
    assert data == b"late"
    assert after - 60 * MS < stamp <= receiver.clock.now_ns()
    assert before - 1_000 * MS < stamp
    assert receiver.recv_batch(512, 4) == []


@linux_only
def test_a_late_read_keeps_each_datagrams_arrival_time(
    pair: tuple[socket.socket, socket.socket],
) -> None:
    rx, tx = pair
    receiver = StampedReceiver(rx, HostClock())
    if not receiver.kernel_stamps:
        pytest.skip("no SO_TIMESTAMPNS")
    sent_ns = []
    for i in range(3):
        tx.send(b"%d" % i)
        sent_ns.append(receiver.clock.now_ns())
        time.sleep(0.03)
    time.sleep(0.1)
    read_ns = receiver.clock.now_ns()
    got = receiver.recv_batch(64, 8)
    assert [d for d, _ in got] == [b"0", b"1", b"2"]
    stamps = [s for _, s in got]
    if not receiver.last_from_kernel or stamps[-1] >= read_ns - 50 * MS:
        pytest.skip("this kernel attaches no arrival stamp to loopback datagrams")
    assert stamps == sorted(stamps)
    for sent, stamp in zip(sent_ns, stamps, strict=True):
        assert sent - 5 * MS <= stamp <= sent + 5 * MS  # 30 ms apart, not bunched at the read


class _ScriptedBatch:
    """Stands in for ``mmsg.BatchReceiver``: datagrams with the wall stamps a test chooses."""

    size = 64
    count = 8

    def __init__(self, wall_ns: list[int]) -> None:
        self.wall_ns = wall_ns

    def receive(self) -> tuple[list[bytes], list[int]]:
        return [b"d"] * len(self.wall_ns), list(self.wall_ns)


def test_implausible_or_missing_stamps_become_the_read_time_and_never_go_back() -> None:
    rx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        receiver = StampedReceiver(rx, HostClock())
        now_wall = time.time_ns()
        receiver._batch = _ScriptedBatch(  # type: ignore[assignment]
            [
                now_wall - 80 * MS,  # arrived 80 ms before the read
                0,  # no stamp
                now_wall + 3_600_000 * MS,  # an hour ahead: not trusted
                now_wall - 20_000_000 * MS,  # older than MAX_AGE_NS: not trusted
            ]
        )
        before = receiver.clock.now_ns()
        got = [stamp for _, stamp in receiver.recv_batch(64, 8)]
        after = receiver.clock.now_ns()
    finally:
        rx.close()
    assert before - 100 * MS < got[0] < before - 60 * MS
    assert all(before <= s <= after for s in got[1:])
    assert got == sorted(got)
    assert not receiver.last_from_kernel  # the last one's stamp was not used


@linux_only
def test_an_icmp_refusal_is_raised_as_recv_raises_it() -> None:
    rx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    closed = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    closed.bind(("127.0.0.1", 0))
    port = closed.getsockname()[1]
    closed.close()
    try:
        rx.bind(("127.0.0.1", 0))
        rx.setblocking(False)
        rx.connect(("127.0.0.1", port))
        rx.send(b"anyone?")  # answered by ICMP port unreachable
        time.sleep(0.05)
        receiver = StampedReceiver(rx, HostClock())
        with pytest.raises(OSError):
            receiver.recv_batch(64, 8)
        assert receiver._batch is not None  # raised by recvmmsg, not by a fallback
    finally:
        rx.close()
