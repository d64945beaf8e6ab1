"""Many queued datagrams of a socket in one system call (Linux ``recvmmsg``), GIL held.

A reader that drains its socket every ``Driver.batch_wait_s`` finds some 20-40 datagrams
waiting. ``socket.recvmsg`` reads one a call: a Python call, a control-message list, a release
and re-take of the GIL (a hand-off to whichever thread waits for it), and a ``BlockingIOError``
raised to learn that the socket is empty. ``recvmmsg`` with ``MSG_DONTWAIT`` reads all of them
into preallocated buffers at once and never blocks, so it is called through ``ctypes.PyDLL``,
which keeps the GIL for the few microseconds it takes. The kernel's ``SO_TIMESTAMPNS`` stamps
are read out of the control buffers with ``struct.iter_unpack`` (numpy's per-call overhead is
more than the work for the few dozen datagrams of a read).

Where the call is missing (not Linux, no libc symbol) ``BatchReceiver`` refuses to be made
(``OSError``, ``ENOSYS``) and ``udp.StampedReceiver`` reads one datagram at a time, as before.
A datagram longer than its buffer is cut to it, as ``recv`` cuts it.
"""

from __future__ import annotations

import ctypes
import errno
import socket
import struct
import sys
from collections.abc import Callable
from typing import Final

MSG_DONTWAIT: Final = 0x40
"""Linux's ``MSG_DONTWAIT``: return what is queued, never wait."""


class _IoVec(ctypes.Structure):
    _fields_ = (("base", ctypes.c_void_p), ("len", ctypes.c_size_t))


class _MsgHdr(ctypes.Structure):
    _fields_ = (
        ("name", ctypes.c_void_p),
        ("namelen", ctypes.c_uint32),
        ("iov", ctypes.c_void_p),
        ("iovlen", ctypes.c_size_t),
        ("control", ctypes.c_void_p),
        ("controllen", ctypes.c_size_t),
        ("flags", ctypes.c_int),
    )


class _MMsgHdr(ctypes.Structure):
    _fields_ = (("hdr", _MsgHdr), ("len", ctypes.c_uint))


_CMSG_FORMAT = "Niill"
"""``struct cmsghdr`` (length size_t, level and type int) and the ``struct timespec`` after it
(seconds and nanoseconds, long), native layout."""
_CMSG_SIZE = struct.calcsize("@" + _CMSG_FORMAT)
_TIMESPEC = 2 * ctypes.sizeof(ctypes.c_long)
CONTROL_BYTES: Final = socket.CMSG_SPACE(_TIMESPEC) if hasattr(socket, "CMSG_SPACE") else 32
"""Control buffer per datagram: room for one ``SCM_TIMESTAMPNS`` message."""


def _recvmmsg() -> Callable[..., int] | None:
    if not sys.platform.startswith("linux"):
        return None
    try:
        libc = ctypes.PyDLL(None, use_errno=True)  # PyDLL: the GIL stays held during the call
        fn = libc.recvmmsg
    except (OSError, AttributeError):
        return None
    fn.argtypes = (ctypes.c_int, ctypes.c_void_p, ctypes.c_uint, ctypes.c_int, ctypes.c_void_p)
    fn.restype = ctypes.c_int
    call: Callable[..., int] = fn
    return call


_RECVMMSG = _recvmmsg()


class BatchReceiver:
    """Reads up to ``count`` queued datagrams of ``sock`` (each up to ``size`` bytes) a call,
    with the kernel arrival stamps (wall clock, ns) where the socket has ``SO_TIMESTAMPNS``.

    Buffers are allocated once (``count × size`` bytes). The ``bytes`` returned are copies:
    the buffers are reused by the next call.
    """

    def __init__(self, sock: socket.socket, count: int, size: int, stamp_type: int | None) -> None:
        if _RECVMMSG is None:
            raise OSError(errno.ENOSYS, "recvmmsg is not available here")
        self._call = _RECVMMSG
        self._fd = sock.fileno()
        self._sock = sock  # keeps the descriptor's owner alive
        self.count = count
        self.size = size
        self._stamp_type = stamp_type
        self._data = ctypes.create_string_buffer(count * size)
        self._control = ctypes.create_string_buffer(count * CONTROL_BYTES)
        self._iov = (_IoVec * count)()
        self._msgs = (_MMsgHdr * count)()
        data_at = ctypes.addressof(self._data)
        control_at = ctypes.addressof(self._control)
        for i in range(count):
            self._iov[i].base = data_at + i * size
            self._iov[i].len = size
            hdr = self._msgs[i].hdr
            hdr.iov = ctypes.addressof(self._iov[i])
            hdr.iovlen = 1
            hdr.control = control_at + i * CONTROL_BYTES
            hdr.controllen = CONTROL_BYTES
        self._view = memoryview(self._data).cast("B")
        self._headers = memoryview(self._msgs).cast("B")
        self._controls = memoryview(self._control).cast("B")
        self._fresh = bytes(self._headers)
        """The headers as set up: the kernel writes each message's length, control length and
        flags into them, so they are restored before every call (one copy)."""
        stride = ctypes.sizeof(_MMsgHdr)
        self._stride = stride
        control_len_at = _MsgHdr.controllen.offset
        len_at = _MMsgHdr.len.offset
        self._head_of = struct.Struct(
            f"@{control_len_at}xN{len_at - control_len_at - 8}xI{stride - len_at - 4}x"
        )
        """One header's control length and ``msg_len``, for ``iter_unpack`` over those read."""
        self._cmsg_of = struct.Struct(f"@{_CMSG_FORMAT}{CONTROL_BYTES - _CMSG_SIZE}x")
        """One control buffer's first message: length, level, type, seconds, nanoseconds."""

    def receive(self) -> tuple[list[bytes], list[int] | None]:
        """The datagrams queued now (at most ``count``; none if the socket is empty), and per
        datagram its kernel stamp in wall-clock ns (0 where it carries none), or ``None`` when
        this socket is not stamped. Raises ``OSError`` as ``recv`` would (e.g. ``ECONNREFUSED``
        after an ICMP port-unreachable)."""
        ctypes.memmove(self._msgs, self._fresh, len(self._fresh))
        n = self._call(self._fd, ctypes.addressof(self._msgs), self.count, MSG_DONTWAIT, None)
        if n <= 0:
            if n == 0:
                return [], None
            err = ctypes.get_errno()
            if err in (errno.EAGAIN, errno.EWOULDBLOCK, errno.EINTR):
                return [], None
            raise OSError(err, errno.errorcode.get(err, "recvmmsg failed"))
        view, size = self._view, self.size
        heads = self._head_of.iter_unpack(self._headers[: n * self._stride])
        datagrams: list[bytes] = []
        stamped: list[bool] = []
        need = _CMSG_SIZE
        for i, (control_len, length) in enumerate(heads):
            datagrams.append(bytes(view[i * size : i * size + length]))
            stamped.append(control_len >= need)
        if self._stamp_type is None:
            return datagrams, None
        level, kind = socket.SOL_SOCKET, self._stamp_type
        cmsgs = self._cmsg_of.iter_unpack(self._controls[: n * CONTROL_BYTES])
        stamps = [
            seconds * 1_000_000_000 + nanoseconds
            if ok and cmsg_len >= need and cmsg_level == level and cmsg_type == kind
            else 0
            for ok, (cmsg_len, cmsg_level, cmsg_type, seconds, nanoseconds) in zip(
                stamped, cmsgs, strict=True
            )
        ]
        return datagrams, stamps
