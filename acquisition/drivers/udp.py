"""Receiving UDP datagrams with the time the kernel received them (``SO_TIMESTAMPNS``).

A reader that drains its socket in batches (``Driver.batch_wait_s``) would otherwise stamp
every datagram of a batch with the moment it was drained: up to the batch wait late, and the
batch's datagrams bunched together. The kernel stamps each datagram as it arrives; the
receiver turns that stamp into the recording's host clock (``HostClock``, UNIX ns, monotonic)
through its age: host time = ``clock.now_ns()`` less (wall clock now − kernel stamp), so a
wall-clock step between two datagrams does not move the stamps. Where the option is missing
(not Linux) or a stamp is absent or implausible, the datagram is stamped when read, as before.
"""

from __future__ import annotations

import socket
import struct
import sys
import time

from acquisition.clock import HostClock

_SO_TIMESTAMPNS: int | None = 35 if sys.platform.startswith("linux") else None
"""Linux's ``SO_TIMESTAMPNS`` (also the control-message type, ``SCM_TIMESTAMPNS``); the
``socket`` module does not export it."""
_TIMESPEC = struct.Struct("@ll")
"""``struct timespec``: seconds and nanoseconds, native longs."""
MAX_AGE_NS = 10_000_000_000
"""A kernel stamp older than this (10 s), or in the future, is not trusted."""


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
        self._ancillary = socket.CMSG_SPACE(_TIMESPEC.size)

    def recv(self, bufsize: int) -> tuple[bytes, int]:
        """One datagram and its arrival time on the host clock (UNIX ns). Raises what
        ``socket.recv`` raises (``BlockingIOError``, ``TimeoutError``, ``OSError``)."""
        if not self.kernel_stamps:
            return self.sock.recv(bufsize), self.clock.now_ns()
        data, ancillary, _flags, _addr = self.sock.recvmsg(bufsize, self._ancillary)
        now_ns = self.clock.now_ns()
        for level, kind, payload in ancillary:
            if level == socket.SOL_SOCKET and kind == _SO_TIMESTAMPNS:
                if len(payload) < _TIMESPEC.size:
                    break
                seconds, nanoseconds = _TIMESPEC.unpack_from(payload)
                age = time.time_ns() - (seconds * 1_000_000_000 + nanoseconds)
                if 0 <= age <= MAX_AGE_NS:
                    return data, now_ns - age
                break
        return data, now_ns
