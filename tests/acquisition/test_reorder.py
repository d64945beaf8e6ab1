"""The reorder buffer and the kernel receive stamps the recorder's ordering relies on."""

from __future__ import annotations

import socket
import time

import pytest

from acquisition.clock import HostClock
from acquisition.drivers.udp import StampedReceiver
from acquisition.reorder import InFlight, ReorderBuffer

MS = 1_000_000


def test_release_is_in_log_time_order_and_stops_at_the_floor() -> None:
    buf: ReorderBuffer[str] = ReorderBuffer(limit_ns=500 * MS)
    for t, name in ((30, "c"), (10, "a"), (20, "b"), (50, "e"), (40, "d")):
        buf.push(t * MS, name)
    now = 100 * MS
    assert [x for _, x in buf.release(35 * MS, now)] == ["a", "b", "c"]
    assert len(buf) == 2
    # Nothing older than what is left can be released twice, and equal times wait for the floor.
    assert buf.release(40 * MS, now) == []
    assert [x for _, x in buf.release(None, now)] == ["d", "e"]
    assert buf.late == 0


def test_the_hold_is_capped_and_what_comes_later_is_counted_late() -> None:
    buf: ReorderBuffer[str] = ReorderBuffer(limit_ns=500 * MS)
    buf.push(100 * MS, "old")
    buf.push(900 * MS, "new")
    # A producer stuck at 50 ms holds nothing older than now - limit.
    assert [x for _, x in buf.release(50 * MS, now_ns=1000 * MS)] == ["old"]
    buf.push(80 * MS, "straggler")  # below what was already written
    assert buf.late == 1
    assert [x for _, x in buf.drain()] == ["straggler", "new"]


def test_in_flight_is_a_multiset_of_log_times() -> None:
    frames = InFlight()
    assert frames.oldest() is None
    for t in (30, 10, 10, 20):
        frames.add(t)
    frames.remove(10)
    assert frames.oldest() == 10
    frames.remove(10)
    assert frames.oldest() == 20
    frames.remove(20)
    frames.remove(30)
    assert frames.oldest() is None


def test_a_datagram_keeps_its_arrival_time_when_read_late() -> None:
    clock = HostClock()
    rx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        rx.bind(("127.0.0.1", 0))
        receiver = StampedReceiver(rx, clock)
        if not receiver.kernel_stamps:
            pytest.skip("no SO_TIMESTAMPNS on this platform: datagrams are stamped when read")
        tx.sendto(b"x", rx.getsockname())
        sent_ns = clock.now_ns()
        time.sleep(0.1)
        read_ns = clock.now_ns()
        rx.settimeout(1.0)
        data, stamp = receiver.recv(64)
    finally:
        rx.close()
        tx.close()
    assert data == b"x"
    assert stamp <= sent_ns + 5 * MS  # loopback delivers within the send call
    assert stamp < read_ns - 50 * MS  # not the time it was read
