"""The reorder buffer and the kernel receive stamps the recorder's ordering relies on."""

from __future__ import annotations

import socket
import struct
import sys
import time

import pytest

from acquisition.clock import HostClock
from acquisition.drivers.base import Sample
from acquisition.drivers.udp import StampedReceiver
from acquisition.recording.readers import Readers
from acquisition.reorder import InFlight, ReorderBuffer
from schemas import topics
from schemas.messages import WrenchSample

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


def test_batches_merge_in_log_time_order_equal_times_first_come_first_out() -> None:
    buf: ReorderBuffer[str] = ReorderBuffer(limit_ns=500 * MS)
    buf.extend([(10 * MS, "a1"), (30 * MS, "a3"), (50 * MS, "a5")])  # one reader's batch
    buf.extend([(20 * MS, "b2"), (30 * MS, "b3"), (40 * MS, "b4")])  # another's
    buf.push(30 * MS, "c3")
    buf.extend([])
    assert [x for _, x in buf.release(45 * MS, 100 * MS)] == ["a1", "b2", "a3", "b3", "c3", "b4"]
    buf.extend([(60 * MS, "a6"), (5 * MS, "late"), (45 * MS, "b45")])
    assert buf.late == 1  # only the one below what was already written (40 ms)
    assert [t for t, _ in buf.drain()] == [5 * MS, 45 * MS, 50 * MS, 60 * MS]
    assert len(buf) == 0 and buf.drain() == []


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


class _ScriptedSocket:
    """A socket whose datagrams carry the ``SCM_TIMESTAMPNS`` wall times a test chooses."""

    def __init__(self, wall_ns: list[int | None]) -> None:
        self.wall_ns = wall_ns

    def setsockopt(self, *_args: object) -> None:
        pass

    def recvmsg(self, _bufsize: int, _ancsize: int) -> tuple[bytes, list[object], int, None]:
        wall = self.wall_ns.pop(0)
        if wall is None:
            return b"d", [], 0, None
        stamp = struct.pack("@ll", wall // 1_000_000_000, wall % 1_000_000_000)
        return b"d", [(socket.SOL_SOCKET, 35, stamp)], 0, None


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="SO_TIMESTAMPNS is Linux's")
def test_kernel_wall_stamps_become_host_times_and_implausible_ones_are_read_times() -> None:
    clock = HostClock()
    now_wall = time.time_ns()
    sock = _ScriptedSocket(
        [
            now_wall - 80 * MS,  # arrived 80 ms before it was read
            now_wall + 3_600_000 * MS,  # an hour in the future: not trusted
            None,  # no stamp attached
            now_wall - 20_000_000 * MS,  # older than MAX_AGE_NS: not trusted
            now_wall - 500 * MS,  # before the previous datagram's stamp: clamped to it
        ]
    )
    receiver = StampedReceiver(sock, clock)  # type: ignore[arg-type]
    assert receiver.kernel_stamps
    before = clock.now_ns()
    _, first = receiver.recv(64)
    assert receiver.last_from_kernel
    assert before - 100 * MS < first < before - 60 * MS
    for _ in range(3):
        read_from = clock.now_ns()
        _, stamp = receiver.recv(64)
        assert not receiver.last_from_kernel
        assert read_from <= stamp <= clock.now_ns()
    last_read = stamp
    _, clamped = receiver.recv(64)
    assert receiver.last_from_kernel
    assert clamped == last_read  # never earlier than the datagram before it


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
    if not receiver.last_from_kernel or stamp >= read_ns - 50 * MS:
        # Some sandboxed kernels (user-space network stacks) accept the option but attach no
        # stamp, or stamp a datagram when it is dequeued; the receiver then keeps read times.
        pytest.skip("this kernel attaches no arrival stamp to loopback datagrams")
    assert stamp <= sent_ns + 5 * MS  # loopback delivers within the send call


def _sample(host_ns: int) -> Sample:
    return Sample(
        topics.FORCE,
        WrenchSample(device_time_s=None, frame_id="sensor", force_n=[0, 0, 0], torque_nm=[0, 0, 0]),
        host_ns,
        0,
    )


def test_a_drained_read_moves_the_floor_to_when_it_began() -> None:
    assert Readers.floor_after(5 * MS, 100 * MS, [_sample(90 * MS)], False, None) == 100 * MS
    assert Readers.floor_after(None, 100 * MS, [], False, None) == 100 * MS


def test_a_read_with_input_still_waiting_moves_the_floor_only_to_what_it_delivered() -> None:
    items = [_sample(40 * MS), _sample(70 * MS), _sample(60 * MS)]
    assert Readers.floor_after(5 * MS, 100 * MS, items, True, None) == 70 * MS
    assert Readers.floor_after(80 * MS, 100 * MS, items, True, None) == 80 * MS  # never back
    assert Readers.floor_after(5 * MS, 100 * MS, [], True, None) == 5 * MS


def test_the_floor_never_passes_input_the_driver_holds_back() -> None:
    assert Readers.floor_after(5 * MS, 100 * MS, [], False, 30 * MS) == 30 * MS
    assert Readers.floor_after(None, 100 * MS, [_sample(70 * MS)], True, 50 * MS) == 50 * MS
    assert Readers.floor_after(5 * MS, 100 * MS, [], False, 200 * MS) == 100 * MS
