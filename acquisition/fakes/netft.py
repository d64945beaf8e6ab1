"""A fake ATI Net F/T: RDT over UDP, the HTTP settings pages and TCP READCALINFO, on loopback.

A driver cannot tell it from the device: it answers the same requests with the same bytes.
It streams to whoever sent the last start request, at the configured rate (up to 7 kHz; it
paces by absolute deadlines and sends every record that fell due since the last wake-up, so
the long-run rate is exact), with ``rdt_sequence`` restarting at 1 on every start and
``ft_sequence`` counting the sensor's samples continuously since the fake started.

The wrench comes from ``source(t_s)`` (``acquisition.fakes.wrench_sources``): seconds since
``start()`` (or since the shared ``time_origin_s``, so several fakes of one simulated session
agree) → force N and torque N·m, sensor frame.

This module is the device and its RDT stream; the HTTP and TCP servers that answer its
configuration requests are in ``acquisition.fakes.netft_endpoints``, which read and write the
settings through ``config``, ``calinfo`` and ``write_settings`` here.
"""

from __future__ import annotations

import http.server
import select
import socket
import socketserver
import threading
import time
from typing import Self

from acquisition.drivers.rdt import (
    MAX_BUFFER_SIZE,
    MAX_RATE_HZ,
    STATUS_ERROR_BIT,
    CalInfoResponse,
    NetFTConfig,
    RdtCommand,
    RdtDecodeError,
    RdtRecord,
    RdtRequest,
)
from acquisition.errors import AcquisitionError
from acquisition.fakes.base import DeviceFake
from acquisition.fakes.faults import FaultInjector, FaultKind, FaultPlan
from acquisition.fakes.netft_endpoints import calibration_server, http_server
from acquisition.fakes.wrench_sources import WrenchSource
from schemas.rig import NetFTSettings

_INT32_MIN, _INT32_MAX = -(2**31), 2**31 - 1
_MIN_WAKE_S = 0.001
"""Shortest sleep of the streaming loop; records due meanwhile go out together."""
_MAX_CATCH_UP_S = 0.5
"""After a stall longer than this, records are skipped (as lost on the wire), not burst."""
STATUS_MONITOR_BIT = 1 << 0
"""Set with bit 31 while an error window is active (a latched monitor condition)."""


class FakeNetFT(DeviceFake):
    """The device on loopback: UDP RDT, HTTP ``/netftapi2.xml`` + ``/comm.cgi``, TCP 49151.

    Ports 0 pick free ephemeral ports; read the bound ones from ``rdt_port``, ``http_port``,
    ``tcp_port`` after ``start()``. Settings written through ``/comm.cgi`` apply from the next
    start request.

    Faults (``faults``, counted in ``self.faults.counts``): a silence sends nothing and hears
    no request (with ``drop_stream`` the stream stops until a new start); an error window sets
    status bits 31 and 0; garbage is random bytes, never a multiple of 36 long; a wrong header
    is an 8-byte RDT request sent back; truncation cuts a data datagram to a length that is not
    a multiple of 36; a duplicate sends a data datagram twice.
    """

    def __init__(
        self,
        source: WrenchSource,
        *,
        host: str = "127.0.0.1",
        rdt_port: int = 0,
        http_port: int = 0,
        tcp_port: int = 0,
        rate_hz: int = 1000,
        buffer_size: int = 1,
        counts_per_force: int = 1_000_000,
        counts_per_torque: int = 1_000_000,
        serial: str = "FT-FAKE-0001",
        product: str = "Net F/T (fake) Nano17",
        firmware: str = "fake-1.0",
        faults: FaultPlan | None = None,
        time_origin_s: float | None = None,
    ) -> None:
        if not 1 <= rate_hz <= MAX_RATE_HZ:
            raise AcquisitionError(f"fake Net F/T: rate_hz {rate_hz} outside [1, {MAX_RATE_HZ}]")
        if not 1 <= buffer_size <= MAX_BUFFER_SIZE:
            raise AcquisitionError(f"fake Net F/T: buffer_size {buffer_size} outside [1, 40]")
        self._source = source
        self._host = host
        self._want_ports = (rdt_port, http_port, tcp_port)
        self._rate_hz = rate_hz
        self._buffer_size = buffer_size
        self._cpf = counts_per_force
        self._cpt = counts_per_torque
        self._serial, self._product, self._firmware = serial, product, firmware
        self.faults = FaultInjector(faults or FaultPlan())
        self._time_origin_s = time_origin_s
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._threads: list[threading.Thread] = []
        self._udp: socket.socket | None = None
        self._http: http.server.HTTPServer | None = None
        self._tcp: socketserver.TCPServer | None = None
        self._t0 = 0.0
        # Stream state (UDP thread, under _lock where others read it).
        self._client: tuple[str, int] | None = None
        self._streaming = False
        self._buffered = False
        self._stream_bsize = 1
        self._stream_rate = float(rate_hz)
        self._stream_start_s = 0.0
        self._k = 0  # records of this stream generated so far
        self._limit = 0  # sample_count of the start request, 0 = no limit
        self._rdt = 0
        self._ft = 0
        self._ft_base = 0
        self._last_due_s = 0.0
        self._bias = [0, 0, 0, 0, 0, 0]
        self._pending: list[RdtRecord] = []
        self.records_sent = 0
        self.datagrams_sent = 0
        self.starts = 0
        self.bad_requests = 0
        self.error: BaseException | None = None

    # -- lifecycle ---------------------------------------------------------------------------
    def start(self) -> Self:
        """Bind the three ports and start serving; returns ``self``."""
        if self._threads:
            return self
        self._stop.clear()
        rdt_port, http_port, tcp_port = self._want_ports
        try:
            udp = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            self._udp = udp
            udp.bind((self._host, rdt_port))
            udp.setblocking(False)
            self._http = http_server((self._host, http_port), self)
            self._tcp = calibration_server((self._host, tcp_port), self)
        except OSError as exc:
            self._close_sockets()
            raise AcquisitionError(f"fake Net F/T: cannot bind on {self._host}: {exc}") from exc
        self._t0 = time.monotonic() if self._time_origin_s is None else self._time_origin_s
        self._last_due_s = self._t0
        self._threads = [
            threading.Thread(target=self._rdt_loop, name="fake-netft-rdt", daemon=True),
            threading.Thread(
                target=self._http.serve_forever, args=(0.05,), name="fake-netft-http", daemon=True
            ),
            threading.Thread(
                target=self._tcp.serve_forever, args=(0.05,), name="fake-netft-tcp", daemon=True
            ),
        ]
        for thread in self._threads:
            thread.start()
        return self

    def stop(self) -> None:
        """Stop serving, join the threads and close every socket; safe to call twice."""
        self._stop.set()
        if self._http is not None:
            self._http.shutdown()
        if self._tcp is not None:
            self._tcp.shutdown()
        for thread in self._threads:
            thread.join()
        self._threads = []
        self._close_sockets()

    def _close_sockets(self) -> None:
        if self._udp is not None:
            self._udp.close()
            self._udp = None
        if self._http is not None:
            self._http.server_close()
            self._http = None
        if self._tcp is not None:
            self._tcp.server_close()
            self._tcp = None

    # -- what a test reads -------------------------------------------------------------------
    @property
    def host(self) -> str:
        """The loopback address it serves on."""
        return self._host

    @property
    def rdt_port(self) -> int:
        """Bound UDP RDT port."""
        return self._bound(self._udp.getsockname() if self._udp else None)

    @property
    def http_port(self) -> int:
        """Bound HTTP port."""
        return self._bound(self._http.server_address if self._http else None)

    @property
    def tcp_port(self) -> int:
        """Bound TCP calibration port."""
        return self._bound(self._tcp.server_address if self._tcp else None)

    def _bound(self, address: tuple[object, ...] | str | None) -> int:
        if not isinstance(address, tuple):
            raise AcquisitionError("fake Net F/T: not started")
        return int(str(address[1]))

    @property
    def rate_hz(self) -> int:
        """``comrdtrate`` as currently configured."""
        with self._lock:
            return self._rate_hz

    @property
    def buffer_size(self) -> int:
        """``comrdtbsiz`` as currently configured."""
        with self._lock:
            return self._buffer_size

    @property
    def streaming(self) -> bool:
        """Whether a stream is running."""
        with self._lock:
            return self._streaming

    @property
    def bias_counts(self) -> tuple[int, ...]:
        """The software bias in counts (subtracted from every record)."""
        with self._lock:
            return tuple(self._bias)

    def elapsed_s(self) -> float:
        """Seconds since the time origin (the ``t_s`` given to the source)."""
        return time.monotonic() - self._t0

    def settings(
        self,
        *,
        calibration_source: str = "http",
        rate_hz: int | None = None,
        buffer_size: int | None = None,
        silence_timeout_s: float = 0.5,
        bias_on_start: bool = False,
    ) -> NetFTSettings:
        """Rig settings that point a ``NetFTDriver`` at this fake."""
        return NetFTSettings.model_validate(
            {
                "driver": "netft",
                "host": self._host,
                "rdt_port": self.rdt_port,
                "http_port": self.http_port,
                "calibration_port": self.tcp_port,
                "calibration_source": calibration_source,
                "rate_hz": self.rate_hz if rate_hz is None else rate_hz,
                "buffer_size": self.buffer_size if buffer_size is None else buffer_size,
                "silence_timeout_s": silence_timeout_s,
                "bias_on_start": bias_on_start,
            }
        )

    # -- the device's answers ----------------------------------------------------------------
    def config(self) -> NetFTConfig:
        """What ``/netftapi2.xml`` reports now."""
        with self._lock:
            return NetFTConfig(
                counts_per_force=self._cpf,
                counts_per_torque=self._cpt,
                rate_hz=self._rate_hz,
                buffer_size=self._buffer_size,
                force_unit="N",
                torque_unit="Nm",
                product=self._product,
                serial=self._serial,
                firmware=self._firmware,
                bias=tuple(self._bias),
            )

    def calinfo(self) -> CalInfoResponse:
        """The READCALINFO answer (force in N, torque in N-m)."""
        return CalInfoResponse(2, 3, self._cpf, self._cpt)

    def write_settings(self, query: dict[str, list[str]]) -> str | None:
        """Apply a ``/comm.cgi`` query; return an error text for a value out of range."""
        updates: dict[str, int] = {}
        for key, lo, hi in (("comrdtrate", 1, MAX_RATE_HZ), ("comrdtbsiz", 1, MAX_BUFFER_SIZE)):
            if key in query:
                try:
                    value = int(query[key][-1])
                except ValueError:
                    return f"{key}: not an integer"
                if not lo <= value <= hi:
                    return f"{key}: {value} outside [{lo}, {hi}]"
                updates[key] = value
        with self._lock:
            self._rate_hz = updates.get("comrdtrate", self._rate_hz)
            self._buffer_size = updates.get("comrdtbsiz", self._buffer_size)
        return None

    def _counts(self, t_s: float) -> list[int]:
        """The source's wrench in counts, before bias (plain floats: per record, numpy's
        per-call overhead would cost more than the arithmetic)."""
        force, torque = self._source(t_s)
        cpf, cpt = self._cpf, self._cpt
        f = [float(v) for v in force]
        t = [float(v) for v in torque]
        return [round(v * cpf) for v in f] + [round(v * cpt) for v in t]

    # -- RDT ---------------------------------------------------------------------------------
    def _rdt_loop(self) -> None:
        try:
            while not self._stop.is_set():
                now = time.monotonic()
                self._emit_due(now)
                wait = self._next_wake(now)
                sock = self._udp
                if sock is None:
                    return
                ready, _, _ = select.select([sock], [], [], wait)
                if ready:
                    self._read_requests(sock)
        except Exception as exc:  # surfaced to tests through .error; the device just goes mute
            self.error = exc

    def _next_wake(self, now: float) -> float:
        with self._lock:
            if not self._streaming:
                return 0.05
            due = self._stream_start_s + (self._k + 1) / self._stream_rate
        return min(0.05, max(_MIN_WAKE_S, due - time.monotonic()))

    def _read_requests(self, sock: socket.socket) -> None:
        while True:
            try:
                data, addr = sock.recvfrom(2048)
            except (BlockingIOError, InterruptedError):
                return
            except OSError:
                continue  # ICMP errors of an earlier send to a client that went away
            t_s = time.monotonic() - self._t0
            if self.faults.silence_at(t_s) is not None:
                continue  # the device cannot be reached
            try:
                request = RdtRequest.unpack(data)
            except RdtDecodeError:
                self.bad_requests += 1
                continue
            self._handle_request(request, (str(addr[0]), int(addr[1])))

    def _handle_request(self, request: RdtRequest, addr: tuple[str, int]) -> None:
        now = time.monotonic()
        cmd = request.command
        if cmd in (RdtCommand.START_REALTIME, RdtCommand.START_BUFFERED):
            with self._lock:
                # The sensor's counter ran on while no stream was going.
                idle = max(1, round((now - self._last_due_s) * self._stream_rate))
                self._ft_base = self._ft + idle - 1
                self._client = addr
                self._streaming = True
                self._buffered = cmd == RdtCommand.START_BUFFERED
                self._stream_bsize = self._buffer_size if self._buffered else 1
                self._stream_rate = float(self._rate_hz)
                self._stream_start_s = now
                self._k = 0
                self._limit = request.sample_count
                self._rdt = 0
                self._pending = []
                self.starts += 1
        elif cmd == RdtCommand.STOP:
            with self._lock:
                self._streaming = False
                self._pending = []
        elif cmd == RdtCommand.SET_SOFTWARE_BIAS:
            counts = self._counts(now - self._t0)
            with self._lock:
                self._bias = counts
        elif cmd == RdtCommand.RESET_THRESHOLD_LATCH:
            pass
        else:
            self.bad_requests += 1

    def _emit_due(self, now: float) -> None:
        sock = self._udp
        if sock is None:
            return
        with self._lock:
            if not self._streaming or self._client is None:
                return
            client = self._client
            rate, start = self._stream_rate, self._stream_start_s
            # Records due by now: k-th record (from 1) at start + k / rate.
            due_k = int((now - start) * rate)
            if due_k - self._k > _MAX_CATCH_UP_S * rate:
                skipped = due_k - self._k - int(_MAX_CATCH_UP_S * rate)
                self._k += skipped
                self._rdt += skipped
            if self._limit:
                due_k = min(due_k, self._limit)
            batch: list[bytes] = []
            while self._k < due_k:
                self._k += 1
                self._rdt += 1
                due_s = start + self._k / rate
                t_s = due_s - self._t0
                self._ft = self._ft_base + self._k
                self._last_due_s = due_s
                window = self.faults.silence_at(t_s)
                if window is not None and window.drop_stream:
                    self._streaming = False
                    self._pending = []
                    break
                status = 0
                if self.faults.error_at(t_s):
                    status = STATUS_ERROR_BIT | STATUS_MONITOR_BIT
                raw, bias = self._counts(t_s), self._bias
                c = [min(_INT32_MAX, max(_INT32_MIN, raw[i] - bias[i])) for i in range(6)]
                record = RdtRecord(
                    self._rdt & 0xFFFFFFFF,
                    self._ft & 0xFFFFFFFF,
                    status,
                    (c[0], c[1], c[2], c[3], c[4], c[5]),
                )
                self._pending.append(record)
                if len(self._pending) >= self._stream_bsize:
                    if any(r.status for r in self._pending):
                        self.faults.note_error_flagged()
                    payload = b"".join(r.pack() for r in self._pending)
                    self.records_sent += len(self._pending)
                    self._pending = []
                    batch.extend(
                        self.faults.outgoing(payload, t_s, avoid_multiple_of=RdtRecord.SIZE)
                    )
                for kind in self.faults.extras(t_s):
                    batch.append(self._bad_datagram(kind))
            if self._limit and self._k >= self._limit:
                self._streaming = False
        for payload in batch:
            try:
                sock.sendto(payload, client)
                self.datagrams_sent += 1
            except OSError:
                pass  # the client went away (ICMP) or the buffer is full: lost on the wire

    def _bad_datagram(self, kind: FaultKind) -> bytes:
        if kind is FaultKind.GARBAGE:
            return self.faults.garbage(max_size=300, avoid_multiple_of=RdtRecord.SIZE)
        # A wrong header: an RDT request echoed back (header 0x1234, bad command), 8 bytes.
        return RdtRequest(0xBAD0 | self.faults.randint(0, 15), 0).pack()
