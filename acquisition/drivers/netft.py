"""ATI Net F/T over RDT/UDP (``docs/protocols.md``), calibration from HTTP ``/netftapi2.xml`` or TCP
49151 READCALINFO.

Opening reads counts-per-unit, the RDT rate and buffer size from the device, writes
``comrdtrate``/``comrdtbsiz`` through ``/comm.cgi`` where they differ from the rig settings
(HTTP only), then starts real-time (buffer size 1) or buffered streaming. Each record becomes
one ``WrenchSample`` (sensor frame, N and N·m) stamped with the host receive time.

What the wire may do and what the driver does about it:

- a datagram that is not a non-zero multiple of 36 bytes: counted in ``counters.rejected``;
- a record whose ``ft_sequence`` does not advance (duplicate, out of order): rejected;
- a gap in ``rdt_sequence``: the missing records are added to ``counters.dropped``;
- either counter jumping (``ft_sequence`` by more than ``MAX_JUMP_COUNTS``, ``rdt_sequence``
  by as much or backwards): the record is held until the records after it decide
  (``acquisition.drivers.sequence``). Carried on from the old line, it was an outlier
  (rejected, ``outliers``); confirmed by ``buffer_size + 2`` records (more than one datagram),
  it was a restart (followed, ``sequence_restarts``, logged). Both counters wrap at 2³²;
- ``rdt_sequence`` starting over while ``ft_sequence`` advances: a new stream (after a
  restart request), confirmed as above; records missed before its first one count as dropped;
- status bit 31: the record is kept, its status says so, and ``error_records`` counts it;
- silence longer than ``silence_timeout_s``: the start request is sent again every
  ``silence_timeout_s`` until data comes back (``restarts`` counts them).
"""

from __future__ import annotations

import contextlib
import http.client
import ipaddress
import select
import socket
import time
import urllib.error
import urllib.request
from collections.abc import Sequence
from typing import ClassVar

from acquisition.clock import HostClock
from acquisition.drivers.base import Driver, Frame, Sample, register_driver
from acquisition.drivers.rdt import (
    MAX_RATE_HZ,
    STATUS_ERROR_BIT,
    CalInfoRequest,
    CalInfoResponse,
    NetFTConfig,
    RdtCommand,
    RdtDecodeError,
    RdtFields,
    RdtRequest,
    RecordRun,
    force_scale_to_n,
    torque_scale_to_nm,
    unpack_fields,
    unpack_run,
)
from acquisition.drivers.rdt_samples import sample_of, samples_of_run
from acquisition.drivers.sequence import UINT32, SequenceTracker
from acquisition.drivers.udp import StampedReceiver
from acquisition.errors import AcquisitionError, DeviceConnectionError, DeviceError
from schemas.rig import NetFTSettings
from schemas.session import DeviceInfo

CALIBRATION_TIMEOUT_S = 1.0
"""How long opening waits for the HTTP or TCP calibration to answer."""
RECEIVE_BUFFER_BYTES = 4 * 1024 * 1024
"""UDP receive buffer asked of the OS: about 0.5 s of 7 kHz real-time datagrams."""
MAX_DATAGRAMS_PER_READ = 256
DATAGRAMS_PER_CALL = 64
"""Datagrams read by one system call (``StampedReceiver.recv_batch``)."""
DATAGRAM_BYTES = 2048
"""Receive buffer per datagram: a whole datagram of 40 records is 1440 bytes; anything longer
is cut to this and rejected as no whole number of records."""
BATCH_WAIT_S = 0.02
"""Seconds the recorder lets datagrams gather in the socket between reads (``Driver``): 20 to
140 records a wake-up at 1-7 kHz instead of one (a wake-up costs the reader some 60 us of CPU
besides its datagrams on a busy host, as much as 4 records); the 4 MB receive buffer holds far
more, each datagram keeps its kernel arrival time (``acquisition.drivers.udp``), and the
writer's watermark waits as long for the dVRK's reads and longer for the camera's encoders."""
MAX_JUMP_COUNTS = MAX_RATE_HZ
"""Largest advance of either counter taken as the same stream: 1 s at the sensor's highest
internal rate (``ft_sequence`` counts internal samples, which may outpace RDT records)."""

_Held = tuple[RdtFields, int]
"""A record's fields and its host receive time, UNIX ns, while the sequence trackers hold it."""

XML_PATH = "/netftapi2.xml"
SETTINGS_PATH = "/comm.cgi"
XML_ATTACHMENT = "netft_netftapi2.xml"
CALINFO_ATTACHMENT = "netft_readcalinfo.bin"


@register_driver
class NetFTDriver(Driver[NetFTSettings]):
    """An ATI Net F/T box: one ``/force_sensor/wrench`` sample per RDT record."""

    name: ClassVar[str] = "netft"
    device: ClassVar[str] = "force_sensor"
    batch_wait_s: ClassVar[float] = BATCH_WAIT_S

    def __init__(self, settings: NetFTSettings, clock: HostClock) -> None:
        super().__init__(settings, clock)
        self._sock: socket.socket | None = None
        self._receiver: StampedReceiver | None = None
        self._config: NetFTConfig | None = None
        self._calibration: tuple[str, bytes] | None = None
        self._force_scale = 1.0
        self._torque_scale = 1.0
        self._rate_hz = float(settings.rate_hz)
        self._buffer_size = settings.buffer_size
        self._silence_s = settings.silence_timeout_s
        self._ft_track, self._rdt_track = self._trackers(settings.buffer_size)
        self._last_data_s = 0.0
        self._last_start_s = 0.0
        self._restarts = 0
        self._error_records = 0
        self._silent = False
        self._opener = urllib.request.build_opener(urllib.request.ProxyHandler({}))

    # -- what it read ------------------------------------------------------------------------
    def address(self) -> str:
        return f"udp://{self.settings.host}:{self.settings.rdt_port}"

    def calibration_address(self) -> str:
        """Where the calibration is read from, as a URL."""
        s = self.settings
        if s.calibration_source == "tcp":
            return f"tcp://{s.host}:{s.calibration_port}"
        return f"http://{s.host}:{s.http_port}{XML_PATH}"

    @property
    def rate_hz(self) -> float:
        """RDT output rate the device runs at (from the device), Hz."""
        return self._rate_hz

    @property
    def buffer_size(self) -> int:
        """Records per datagram the device sends."""
        return self._buffer_size

    @property
    def counts_per_newton(self) -> float:
        """Counts per N: the device's counts-per-force over its force unit, as read."""
        return 1.0 / self._force_scale if self._force_scale else 0.0

    @property
    def restarts(self) -> int:
        """Start requests re-sent because the device fell silent."""
        return self._restarts

    @property
    def outliers(self) -> int:
        """Records whose counters jumped and that the records after them refuted (rejected)."""
        return self._ft_track.stats.outliers + self._rdt_track.stats.outliers

    @property
    def sequence_restarts(self) -> int:
        """Counter jumps the records after them confirmed (followed: a device restart)."""
        return self._ft_track.stats.restarts + self._rdt_track.stats.restarts

    @property
    def error_records(self) -> int:
        """Records received with status bit 31 set (kept, flagged in their status)."""
        return self._error_records

    @property
    def silent(self) -> bool:
        """Whether the device has sent nothing for longer than the silence timeout."""
        return self._silent

    def device_info(self) -> DeviceInfo:
        c = self._config
        if c is None:
            return DeviceInfo(driver=self.name, address=self.address())
        return DeviceInfo(
            driver=self.name,
            address=self.address(),
            serial=c.serial,
            firmware=c.firmware,
            model=c.product,
        )

    def attachments(self) -> dict[str, bytes]:
        return dict([self._calibration]) if self._calibration else {}

    # -- lifecycle ---------------------------------------------------------------------------
    def _open(self) -> None:
        s = self.settings
        if s.calibration_source == "tcp":
            self._read_tcp_calibration()
        else:
            self._read_http_settings()
        # Slow or deeply buffered streams must not look silent between two datagrams.
        self._silence_s = max(s.silence_timeout_s, 3.0 * self._buffer_size / self._rate_hz)
        try:
            remote = socket.gethostbyname(s.host)
        except OSError as exc:
            raise DeviceConnectionError(f"{self.describe()}: cannot resolve host: {exc}") from exc
        local = "127.0.0.1" if ipaddress.ip_address(remote).is_loopback else "0.0.0.0"
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self._sock = sock
        try:
            sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, RECEIVE_BUFFER_BYTES)
            sock.bind((local, s.local_port))
            # Connected: the OS passes only datagrams from the device's address and port.
            sock.connect((remote, s.rdt_port))
            self._receiver = StampedReceiver(sock, self.clock)
        except OSError as exc:
            raise DeviceConnectionError(
                f"{self.describe()}: cannot bind UDP {local}:{s.local_port}: {exc}"
            ) from exc
        self._start_stream()
        if s.bias_on_start:
            self.set_bias()

    def _close(self) -> None:
        sock, self._sock = self._sock, None
        self._receiver = None
        if sock is None:
            return
        with contextlib.suppress(OSError):  # the device may be gone; closing must succeed
            sock.send(RdtRequest(RdtCommand.STOP).pack())
        sock.close()

    def set_bias(self) -> None:
        """Ask the device to zero its software bias at the current reading (no answer comes)."""
        self._send(RdtRequest(RdtCommand.SET_SOFTWARE_BIAS))

    # -- calibration -------------------------------------------------------------------------
    def _http_get(self, path: str) -> bytes:
        s = self.settings
        url = f"http://{s.host}:{s.http_port}{path}"
        try:
            with self._opener.open(url, timeout=CALIBRATION_TIMEOUT_S) as resp:
                body: bytes = resp.read()
                return body
        except (urllib.error.URLError, http.client.HTTPException, OSError, ValueError) as exc:
            reason = getattr(exc, "reason", exc)
            raise DeviceConnectionError(
                f"{self.device} ({self.name}): no answer from {url}: {reason}"
            ) from exc

    def _read_http_settings(self) -> None:
        s = self.settings
        raw = self._http_get(XML_PATH)
        config = self._parse_xml(raw)
        if config.rate_hz != s.rate_hz or config.buffer_size != s.buffer_size:
            self._http_get(f"{SETTINGS_PATH}?comrdtrate={s.rate_hz}&comrdtbsiz={s.buffer_size}")
            raw = self._http_get(XML_PATH)
            config = self._parse_xml(raw)
            if config.rate_hz != s.rate_hz or config.buffer_size != s.buffer_size:
                raise DeviceError(
                    f"{self.describe()}: device kept comrdtrate={config.rate_hz} "
                    f"comrdtbsiz={config.buffer_size} after {SETTINGS_PATH} asked for "
                    f"{s.rate_hz} and {s.buffer_size}"
                )
        try:
            self._force_scale = force_scale_to_n(config.force_unit) / config.counts_per_force
            self._torque_scale = torque_scale_to_nm(config.torque_unit) / config.counts_per_torque
        except RdtDecodeError as exc:
            raise DeviceError(f"{self.calibration_address()}: {exc}") from exc
        self._config = config
        self._calibration = (XML_ATTACHMENT, raw)
        self._rate_hz = float(config.rate_hz)
        self._buffer_size = config.buffer_size
        self._ft_track, self._rdt_track = self._trackers(self._buffer_size)

    def _parse_xml(self, raw: bytes) -> NetFTConfig:
        try:
            return NetFTConfig.unpack(raw)
        except RdtDecodeError as exc:
            raise DeviceError(f"{self.calibration_address()}: {exc}") from exc

    def _read_tcp_calibration(self) -> None:
        s = self.settings
        where = self.calibration_address()
        try:
            with socket.create_connection(
                (s.host, s.calibration_port), timeout=CALIBRATION_TIMEOUT_S
            ) as conn:
                conn.sendall(CalInfoRequest().pack())
                raw = b""
                while len(raw) < CalInfoResponse.SIZE:
                    chunk = conn.recv(CalInfoResponse.SIZE - len(raw))
                    if not chunk:
                        break
                    raw += chunk
        except OSError as exc:
            raise DeviceConnectionError(
                f"{self.device} ({self.name}): no answer from {where}: {exc}"
            ) from exc
        try:
            cal = CalInfoResponse.unpack(raw)
            self._force_scale = force_scale_to_n(cal.force_unit) / cal.counts_per_force
            self._torque_scale = torque_scale_to_nm(cal.torque_unit) / cal.counts_per_torque
        except RdtDecodeError as exc:
            raise DeviceError(f"{where}: {exc}") from exc
        self._calibration = (CALINFO_ATTACHMENT, raw)
        # READCALINFO says nothing of the RDT rate: the device is taken to run as configured.
        self._rate_hz = float(s.rate_hz)
        self._buffer_size = s.buffer_size

    # -- streaming ---------------------------------------------------------------------------
    def _send(self, request: RdtRequest) -> None:
        if self._sock is None:
            raise AcquisitionError(f"{self.describe()}: not open")
        with contextlib.suppress(OSError):  # unreachable now; the silence watchdog keeps asking
            self._sock.send(request.pack())

    def _start_stream(self) -> None:
        command = RdtCommand.START_REALTIME if self._buffer_size == 1 else RdtCommand.START_BUFFERED
        self._send(RdtRequest(command, 0))
        now = time.monotonic()
        self._last_start_s = now
        if not self._last_data_s:
            self._last_data_s = now

    def _silence_left_s(self, now_s: float) -> float:
        """Seconds until the device counts as silent (0 or less: it is)."""
        return self._silence_s - (now_s - max(self._last_data_s, self._last_start_s))

    def _watch_silence(self, now_s: float) -> None:
        """Re-send the start request if the device has been silent too long. Called only when
        nothing is queued, so a reader that was busy does not mistake a backlog for silence."""
        if self._silence_left_s(now_s) <= 0:
            self._silent = True
            self._restarts += 1
            self._start_stream()

    def _recv_batch(self, wait_s: float) -> list[tuple[bytes, int]]:
        """The datagrams queued (with their arrival times, UNIX ns), waiting up to ``wait_s``
        for the first; ``[]`` if none came."""
        sock, receiver = self._sock, self._receiver
        if sock is None or receiver is None:
            return []
        try:
            if wait_s > 0:
                ready, _, _ = select.select([sock], [], [], wait_s)
                if not ready:
                    return []
            return receiver.recv_batch(DATAGRAM_BYTES, DATAGRAMS_PER_CALL)
        except (BlockingIOError, TimeoutError, InterruptedError):
            return []
        except OSError:
            # ICMP port unreachable (connection refused/reset) while the device is away.
            return []

    def held_since_ns(self) -> int | None:
        """The oldest receive stamp of records a sequence tracker holds for a jump's verdict."""
        ft, rdt = self._ft_track, self._rdt_track
        if not ft.pending and not rdt.pending:  # nearly always: asked after every read
            return None
        stamps = [ns for _, ns in (*ft.held, *rdt.held)]
        return min(stamps) if stamps else None

    def _recv(self, timeout_s: float) -> list[Sample | Frame]:
        out: list[Sample] = []
        end_s = time.monotonic() + max(0.0, timeout_s)
        datagrams = received = rejected = dropped = 0
        self.backlog = False
        while True:
            if datagrams >= MAX_DATAGRAMS_PER_READ:
                self.backlog = True  # stopped at the bound: more may be waiting
                break
            if out:
                wait = 0.0
            else:
                now = time.monotonic()
                wait = min(end_s - now, self._silence_left_s(now))
            batch = self._recv_batch(wait)
            if not batch:
                self._watch_silence(time.monotonic())
                if out or time.monotonic() >= end_s:
                    break
                continue
            datagrams += len(batch)
            n, bad, missed = self._parse_batch(batch, out)
            received += n
            rejected += bad
            dropped += missed
            if len(batch) < DATAGRAMS_PER_CALL:
                break  # the socket is empty
        if received or rejected or dropped:
            self.counters.add(received=received, rejected=rejected, dropped=dropped)
        return list(out)

    def _trackers(self, buffer_size: int) -> tuple[SequenceTracker[_Held], SequenceTracker[_Held]]:
        """Sequence trackers of ``ft_sequence`` (order, duplicates) and ``rdt_sequence`` (gaps).

        A jump is confirmed only by more records than one datagram holds, so one bogus
        datagram can never confirm itself. ``rdt_sequence`` has no stale window: the sensor's
        counter already rejected repeats, so ``rdt_sequence`` going back is a new stream."""
        confirm = buffer_size + 2
        where = self.describe()
        ft: SequenceTracker[_Held] = SequenceTracker(
            step=1,
            max_jump=MAX_JUMP_COUNTS,
            confirm=confirm,
            modulus=UINT32,
            name=f"{where} ft_sequence",
        )
        rdt: SequenceTracker[_Held] = SequenceTracker(
            step=1,
            max_jump=MAX_JUMP_COUNTS,
            confirm=confirm,
            modulus=UINT32,
            stale_window=0,
            remember=0,
            name=f"{where} rdt_sequence",
        )
        return ft, rdt

    def _rejections(self) -> int:
        ft, rdt = self._ft_track.stats, self._rdt_track.stats
        return ft.stale + ft.outliers + rdt.stale + rdt.outliers

    def parse_datagram(self, data: bytes, host_time_ns: int) -> list[Sample]:
        """Samples of one datagram received at ``host_time_ns``, updating the counters and the
        sequence checks; malformed input is counted as rejected, never raised. Records held
        while a jump awaits its verdict come out (with their own receive times) once the
        records after them confirm it, or count as rejected once they refute it."""
        out: list[Sample] = []
        received, rejected, dropped = self._parse_into(data, host_time_ns, out)
        self.counters.add(received=received, rejected=rejected, dropped=dropped)
        return out

    def parse_datagrams(self, batch: Sequence[tuple[bytes, int]]) -> list[Sample]:
        """``parse_datagram`` for several datagrams in arrival order, each with its receive
        time: the samples and counters are the same, a healthy run is decoded in one pass."""
        out: list[Sample] = []
        received, rejected, dropped = self._parse_batch(batch, out)
        self.counters.add(received=received, rejected=rejected, dropped=dropped)
        return out

    def _parse_batch(
        self, batch: Sequence[tuple[bytes, int]], out: list[Sample]
    ) -> tuple[int, int, int]:
        """``_parse_into`` for a read's datagrams. Where they are one run that continues both
        counters (``rdt.unpack_run``: nearly always), they are unpacked and checked at once
        and the sequence trackers take the whole run, and give the same samples; anything else
        goes datagram by datagram."""
        if len(batch) > 1:
            run = unpack_run([data for data, _ in batch])
            ft_track, rdt_track = self._ft_track, self._rdt_track
            if (
                run is not None
                and ft_track.continues(run.ft_sequence[0])
                and rdt_track.continues(run.rdt_sequence[0])
            ):
                ft_track.take_run(run.ft_sequence)
                rdt_track.take_run(run.rdt_sequence)
                self._error_records += sum(1 for r in run.records if r[2] & STATUS_ERROR_BIT)
                self._samples_of_run(run, [ns for _, ns in batch], out)
                self._last_data_s = time.monotonic()
                self._silent = False
                return len(run.rdt_sequence), 0, 0
        received = rejected = dropped = 0
        for data, host_ns in batch:
            n, bad, missed = self._parse_into(data, host_ns, out)
            received += n
            rejected += bad
            dropped += missed
        return received, rejected, dropped

    def _samples_of_run(self, run: RecordRun, stamps_ns: list[int], out: list[Sample]) -> None:
        samples_of_run(run, stamps_ns, self._force_scale, self._torque_scale, self._rate_hz, out)

    def _parse_into(
        self, data: bytes, host_time_ns: int, out: list[Sample]
    ) -> tuple[int, int, int]:
        """``parse_datagram`` appending to ``out`` and returning (received, rejected, dropped)
        for the caller to count, so a read of many datagrams updates the counters once.

        Records stay the codec's field tuples (``unpack_fields``) through the sequence checks:
        building an ``RdtRecord`` for each costs more than checking it."""
        try:
            records = unpack_fields(data)
        except RdtDecodeError:
            return 0, 1, 0
        ft_track, rdt_track = self._ft_track, self._rdt_track
        ft_push, rdt_push = ft_track.push, rdt_track.push
        before = self._rejections()
        dropped = 0
        n = len(out)
        for record in records:
            # The next record of both counters (nearly always): no held line to consult.
            if ft_track.follow(record[1]) is not None:
                missed = rdt_track.follow(record[0])
                if missed is not None:
                    dropped += missed
                    out.append(self._sample(record, host_time_ns))
                    continue
                checked_items = [(record, host_time_ns)]
            else:
                checked_items = [a.item for a in ft_push(record[1], (record, host_time_ns))]
            for item in checked_items:
                for accepted in rdt_push(item[0][0], item):
                    fields, received_ns = accepted.item
                    dropped += accepted.missed
                    rdt_sequence = fields[0]
                    if accepted.restart and accepted.advance < 0 and rdt_sequence:
                        # A new RDT stream counts from 1: what came before its first record
                        # was missed.
                        dropped += min(rdt_sequence - 1, MAX_JUMP_COUNTS)
                    out.append(self._sample(fields, received_ns))
        received = len(out) - n
        if received:
            self._last_data_s = time.monotonic()
            self._silent = False
        return received, self._rejections() - before, dropped

    def _sample(self, fields: RdtFields, host_time_ns: int) -> Sample:
        if fields[2] & STATUS_ERROR_BIT:
            self._error_records += 1
        return sample_of(fields, host_time_ns, self._force_scale, self._torque_scale, self._rate_hz)
