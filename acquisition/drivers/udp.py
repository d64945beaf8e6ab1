"""Receiving UDP datagrams with the time the kernel received them (``SO_TIMESTAMPNS``).

A reader that drains its socket in batches (``Driver.batch_wait_s``) would otherwise stamp
every datagram of a batch with the moment it was drained: up to the batch wait late, and the
batch's datagrams bunched together. The kernel stamps each datagram as it arrives (on the wall
clock); the receiver turns that into the recording's host clock (``HostClock``, UNIX ns,
monotonic) with the offset between the two clocks, measured in a tight pair of readings and
renewed every ``OFFSET_RENEW_S``. A stamp is never later than the moment the datagram is read,
nor earlier than the previous datagram's (the socket delivers in arrival order), so a
wall-clock step cannot send the stream's times back. Where the option is missing (not Linux)
or a stamp is absent or implausible, the datagram is stamped when read, as before.
"""

from __future__ import annotations

import select
import socket
import struct
import sys
import time

from acquisition.clock import HostClock
from acquisition.drivers.mmsg import BatchReceiver

_SO_TIMESTAMPNS: int | None = 35 if sys.platform.startswith("linux") else None
"""Linux's ``SO_TIMESTAMPNS`` (also the control-message type, ``SCM_TIMESTAMPNS``); the
``socket`` module does not export it."""
_TIMESPEC = struct.Struct("@ll")
"""``struct timespec``: seconds and nanoseconds, native longs."""
_TIMESPEC_SIZE = _TIMESPEC.size
_unpack_timespec = _TIMESPEC.unpack_from
MAX_AGE_NS = 10_000_000_000
"""A kernel stamp older than this (10 s) is not trusted."""
OFFSET_RENEW_S = 1.0
"""How often the wall-clock-to-host-clock offset is measured again (s)."""


class StampedReceiver:
    """``recv`` of one socket that also returns each datagram's arrival time (UNIX ns)."""

    def __init__(self, sock: socket.socket, clock: HostClock) -> None:
        self.sock = sock
        self.clock = clock
        self.kernel_stamps = False
        """Whether the kernel stamps this socket's datagrams."""
        if _SO_TIMESTAMPNS is not None:
            try:
                sock.setsockopt(socket.SOL_SOCKET, _SO_TIMESTAMPNS, 1)
                self.kernel_stamps = True
            except OSError:
                pass
        self.last_from_kernel = False
        """Whether the last datagram read kept the kernel's stamp (not its read time)."""
        self._ancillary = socket.CMSG_SPACE(_TIMESPEC.size)
        self._offset_ns = 0
        self._offset_due_ns = 0
        self._last_ns = 0
        self._batch: BatchReceiver | None = None
        self._batch_unavailable = False

    def _wall_to_host_ns(self, now_ns: int) -> int:
        """Wall clock minus host clock (ns), from the tightest of three paired readings, measured
        again once ``OFFSET_RENEW_S`` has passed since the last time (``now_ns``: host clock)."""
        if now_ns >= self._offset_due_ns:
            spread = -1
            for _ in range(3):
                w1 = time.time_ns()
                h = self.clock.now_ns()
                w2 = time.time_ns()
                if spread < 0 or w2 - w1 < spread:
                    spread, self._offset_ns = w2 - w1, (w1 + w2) // 2 - h
            self._offset_due_ns = self.clock.now_ns() + int(OFFSET_RENEW_S * 1e9)
        return self._offset_ns

    def recv(self, bufsize: int) -> tuple[bytes, int]:
        """One datagram and its arrival time on the host clock (UNIX ns). Raises what
        ``socket.recv`` raises (``BlockingIOError``, ``TimeoutError``, ``OSError``)."""
        if not self.kernel_stamps:
            return self.sock.recv(bufsize), self.clock.now_ns()
        data, ancillary, _flags, _addr = self.sock.recvmsg(bufsize, self._ancillary)
        now_ns = self.clock.now_ns()
        stamp = now_ns
        self.last_from_kernel = False
        for level, kind, payload in ancillary:
            if level == socket.SOL_SOCKET and kind == _SO_TIMESTAMPNS:
                if len(payload) >= _TIMESPEC_SIZE:
                    seconds, nanoseconds = _unpack_timespec(payload)
                    arrived = seconds * 1_000_000_000 + nanoseconds - self._wall_to_host_ns(now_ns)
                    if now_ns - MAX_AGE_NS <= arrived <= now_ns:
                        stamp = arrived
                        self.last_from_kernel = True
                break
        stamp = max(stamp, self._last_ns)  # read after the previous datagram: not before it
        self._last_ns = stamp
        return data, stamp

    def recv_batch(self, bufsize: int, count: int) -> list[tuple[bytes, int]]:
        """Every datagram queued now, up to ``count`` (each cut to ``bufsize`` bytes, as
        ``recv`` cuts it), with its arrival time as ``recv`` gives it; ``[]`` when the socket
        is empty. Never waits. Raises ``OSError`` as ``recv`` does.

        One ``recvmmsg`` call reads them all where the system has it (``mmsg``); elsewhere one
        ``recv`` a datagram. Datagrams without a kernel stamp take the time the batch was
        read."""
        batch = self._batch_of(bufsize, count)
        if batch is None:
            return self._recv_each(bufsize, count)
        datagrams, stamps = batch.receive()
        if not datagrams:
            return []
        now_ns = self.clock.now_ns()
        last = self._last_ns
        out: list[tuple[bytes, int]] = []
        from_kernel = False
        if stamps is None:
            last = max(now_ns, last)
            out = [(datagram, last) for datagram in datagrams]
        else:
            offset = self._wall_to_host_ns(now_ns)
            oldest = now_ns - MAX_AGE_NS
            for datagram, wall_ns in zip(datagrams, stamps, strict=True):
                arrived = wall_ns - offset
                from_kernel = wall_ns != 0 and oldest <= arrived <= now_ns
                # Read after the previous datagram: not stamped before it.
                last = max(arrived if from_kernel else now_ns, last)
                out.append((datagram, last))
        self._last_ns = last
        self.last_from_kernel = from_kernel
        return out

    def _batch_of(self, bufsize: int, count: int) -> BatchReceiver | None:
        """The batch reader for these sizes (made on first use), or ``None`` where batches
        cannot be read (no ``recvmmsg``, or not a real socket)."""
        batch = self._batch
        if batch is not None and batch.size == bufsize and batch.count == count:
            return batch
        if self._batch_unavailable:
            return None
        try:
            stamp_type = _SO_TIMESTAMPNS if self.kernel_stamps else None
            self._batch = BatchReceiver(self.sock, count, bufsize, stamp_type)
        except (OSError, AttributeError, TypeError, ValueError):
            self._batch_unavailable = True
            return None
        return self._batch

    def _recv_each(self, bufsize: int, count: int) -> list[tuple[bytes, int]]:
        out: list[tuple[bytes, int]] = []
        while len(out) < count:
            ready, _, _ = select.select([self.sock], [], [], 0.0)
            if not ready:
                break
            try:
                out.append(self.recv(bufsize))
            except (BlockingIOError, InterruptedError, TimeoutError):
                break
        return out
