"""ATI Net CANbus OEM board over python-can (``docs/protocols.md``), and the codecs of its frames.

Standard 11-bit IDs ``(base_id << 4) | opcode``, data big-endian. Opening reads the serial
number, counts per unit, unit codes, firmware and the 6×6 calibration matrix; each ``read``
then sends one strain-gauge poll at the configured rate (paced by absolute deadlines) and
returns its sample: force/torque = matrix · gauges / counts-per-unit, in N and N·m (sensor
frame). A poll that gets no whole answer within ``timeout_s`` counts as dropped; answers that
arrive late, twice, or with the wrong length are rejected. Frames of other boards are ignored.
"""

from __future__ import annotations

import struct
import time
from dataclasses import dataclass
from enum import IntEnum
from typing import Any, ClassVar, Self

import can
import numpy as np
import numpy.typing as npt

from acquisition.clock import HostClock
from acquisition.drivers.base import Driver, Frame, Sample, register_driver
from acquisition.drivers.rdt import (
    FORCE_UNITS,
    TORQUE_UNITS,
    RdtDecodeError,
    force_scale_to_n,
    torque_scale_to_nm,
)
from acquisition.errors import AcquisitionError, DeviceConnectionError, DeviceError
from schemas.ati import NETCAN_STATUS_BUS_ERROR_BIT, NETCAN_STATUS_ERROR_BIT
from schemas.messages import WrenchSample
from schemas.rig import NetCANSettings
from schemas.session import DeviceInfo
from schemas.topics import FORCE

STATUS_ERROR_BIT = NETCAN_STATUS_ERROR_BIT
"""Status bit 15: any error (``schemas.ati``)."""
STATUS_BUS_ERROR_BIT = NETCAN_STATUS_BUS_ERROR_BIT
"""Status bit 14: CAN bus error (``schemas.ati``)."""
_CATCH_UP_S = 0.1
"""Behind the poll schedule by more than this, the driver re-anchors instead of bursting."""


class CanDecodeError(AcquisitionError, ValueError):
    """A CAN payload that is not the answer it claims to be."""


class CanOpcode(IntEnum):
    """Low nibble of a request ID (answers use the IDs listed in each codec)."""

    READ_GAUGES = 0x0
    READ_MATRIX_ROW = 0x2
    READ_SERIAL = 0x5
    READ_COUNTS = 0x7
    READ_UNITS = 0x8
    READ_FIRMWARE = 0xF


def can_id(base_id: int, low_nibble: int) -> int:
    """The 11-bit identifier ``(base_id << 4) | low_nibble``."""
    return ((base_id & 0x7F) << 4) | (low_nibble & 0xF)


def _exact(data: bytes, fmt: struct.Struct, what: str) -> tuple[Any, ...]:
    if len(data) != fmt.size:
        raise CanDecodeError(f"Net CANbus {what}: {len(data)} bytes, expected {fmt.size}")
    return fmt.unpack(data)


@dataclass(frozen=True)
class GaugeAnswer:
    """Answer to opcode 0x0: status word and six strain gauges, in two frames."""

    FIRST: ClassVar[struct.Struct] = struct.Struct(
        ">"
        "H"  # status: bit 15 any error, bit 14 CAN bus error
        "h"  # sg0
        "h"  # sg2
        "h"  # sg4
    )  # on ID base|0
    SECOND: ClassVar[struct.Struct] = struct.Struct(
        ">"
        "h"  # sg1
        "h"  # sg3
        "h"  # sg5
    )  # on ID base|1
    IDS: ClassVar[tuple[int, int]] = (0x0, 0x1)
    ANSWERS: ClassVar[tuple[tuple[int, int], ...]] = ((0x0, 8), (0x1, 6))
    """(ID low nibble, payload length) of each answer frame."""

    status: int
    gauges: tuple[int, int, int, int, int, int]
    """sg0..sg5, in order."""

    def pack(self) -> tuple[bytes, bytes]:
        """Payloads of the two answer frames (base|0, base|1)."""
        g = self.gauges
        return self.FIRST.pack(self.status, g[0], g[2], g[4]), self.SECOND.pack(g[1], g[3], g[5])

    @classmethod
    def unpack(cls, first: bytes, second: bytes) -> Self:
        """Parse the two answer frames."""
        status, g0, g2, g4 = _exact(first, cls.FIRST, "gauge answer (first frame)")
        g1, g3, g5 = _exact(second, cls.SECOND, "gauge answer (second frame)")
        return cls(status, (g0, g1, g2, g3, g4, g5))


@dataclass(frozen=True)
class MatrixRowAnswer:
    """Answer to opcode 0x2 (request data: one byte, the row 0-5): six float32 in three frames."""

    PART: ClassVar[struct.Struct] = struct.Struct(
        ">"
        "f"  # matrix[row][2 * part]
        "f"  # matrix[row][2 * part + 1]
    )  # on IDs base|2, base|3, base|4
    REQUEST: ClassVar[struct.Struct] = struct.Struct(">B")  # row 0-5
    IDS: ClassVar[tuple[int, int, int]] = (0x2, 0x3, 0x4)
    ANSWERS: ClassVar[tuple[tuple[int, int], ...]] = ((0x2, 8), (0x3, 8), (0x4, 8))

    values: tuple[float, float, float, float, float, float]

    def pack(self) -> tuple[bytes, bytes, bytes]:
        """Payloads of the three answer frames."""
        v = self.values
        return self.PART.pack(v[0], v[1]), self.PART.pack(v[2], v[3]), self.PART.pack(v[4], v[5])

    @classmethod
    def unpack(cls, parts: tuple[bytes, bytes, bytes]) -> Self:
        """Parse the three answer frames, in ID order."""
        vals: list[float] = []
        for i, part in enumerate(parts):
            vals.extend(_exact(part, cls.PART, f"matrix row answer (frame {i})"))
        if not all(np.isfinite(vals)):
            raise CanDecodeError("Net CANbus matrix row answer: not finite")
        return cls((vals[0], vals[1], vals[2], vals[3], vals[4], vals[5]))


@dataclass(frozen=True)
class SerialAnswer:
    """Answer to opcode 0x5 on base|5: the serial number."""

    FORMAT: ClassVar[struct.Struct] = struct.Struct("8s")  # ASCII, NUL/space padded
    ID: ClassVar[int] = 0x5

    serial: str

    def pack(self) -> bytes:
        """The answer payload."""
        return self.FORMAT.pack(self.serial.encode("ascii")[:8])

    @classmethod
    def unpack(cls, data: bytes) -> Self:
        """Parse the answer; non-ASCII bytes are refused."""
        (raw,) = _exact(data, cls.FORMAT, "serial answer")
        try:
            return cls(raw.rstrip(b"\x00 ").decode("ascii"))
        except UnicodeDecodeError:
            raise CanDecodeError("Net CANbus serial answer: not ASCII") from None


@dataclass(frozen=True)
class CountsAnswer:
    """Answer to opcode 0x7 on base|7: counts per force and per torque unit."""

    FORMAT: ClassVar[struct.Struct] = struct.Struct(
        ">"
        "i"  # counts_per_force
        "i"  # counts_per_torque
    )
    ID: ClassVar[int] = 0x7

    counts_per_force: int
    counts_per_torque: int

    def pack(self) -> bytes:
        """The answer payload."""
        return self.FORMAT.pack(self.counts_per_force, self.counts_per_torque)

    @classmethod
    def unpack(cls, data: bytes) -> Self:
        """Parse the answer; counts must be positive."""
        cpf, cpt = _exact(data, cls.FORMAT, "counts answer")
        if cpf <= 0 or cpt <= 0:
            raise CanDecodeError(f"Net CANbus counts answer: not positive ({cpf}, {cpt})")
        return cls(cpf, cpt)


@dataclass(frozen=True)
class UnitsAnswer:
    """Answer to opcode 0x8 on base|8: unit codes (the Net F/T's codes)."""

    FORMAT: ClassVar[struct.Struct] = struct.Struct(
        ">"
        "B"  # force unit code (1 lbf, 2 N, ...)
        "B"  # torque unit code (1 lbf-in, ..., 3 N-m, ...)
    )
    ID: ClassVar[int] = 0x8

    force_units: int = 2
    torque_units: int = 3

    def pack(self) -> bytes:
        """The answer payload."""
        return self.FORMAT.pack(self.force_units, self.torque_units)

    @classmethod
    def unpack(cls, data: bytes) -> Self:
        """Parse the answer; unknown codes are refused."""
        fu, tu = _exact(data, cls.FORMAT, "units answer")
        if fu not in FORCE_UNITS or tu not in TORQUE_UNITS:
            raise CanDecodeError(f"Net CANbus units answer: unknown codes ({fu}, {tu})")
        return cls(fu, tu)


@dataclass(frozen=True)
class FirmwareAnswer:
    """Answer to opcode 0xF on base|F: firmware version (layout *unverified*)."""

    FORMAT: ClassVar[struct.Struct] = struct.Struct(
        ">"
        "B"  # major
        "B"  # minor
        "H"  # build
    )
    ID: ClassVar[int] = 0xF

    major: int
    minor: int
    build: int

    def pack(self) -> bytes:
        """The answer payload."""
        return self.FORMAT.pack(self.major, self.minor, self.build)

    @classmethod
    def unpack(cls, data: bytes) -> Self:
        """Parse the answer."""
        return cls(*_exact(data, cls.FORMAT, "firmware answer"))

    def __str__(self) -> str:
        return f"{self.major}.{self.minor}.{self.build}"


@register_driver
class NetCANDriver(Driver[NetCANSettings]):
    """An ATI Net CANbus OEM board: one ``/force_sensor/wrench`` sample per gauge poll."""

    name: ClassVar[str] = "netcan"
    device: ClassVar[str] = "force_sensor"

    def __init__(self, settings: NetCANSettings, clock: HostClock) -> None:
        super().__init__(settings, clock)
        self._bus: can.BusABC | None = None
        self._period_s = 1.0 / settings.rate_hz
        self._next_poll_s = 0.0
        self._polls = 0
        self._error_records = 0
        self._scaled = np.zeros((6, 6))
        self.matrix: npt.NDArray[np.float64] = np.zeros((6, 6))
        """The calibration matrix as read (gauges → counts)."""
        self.counts: CountsAnswer | None = None
        self.units: UnitsAnswer | None = None
        self.serial = ""
        self.firmware = ""

    def address(self) -> str:
        s = self.settings
        return f"can://{s.interface}/{s.channel}#base={s.base_id}"

    @property
    def error_records(self) -> int:
        """Samples whose status had bit 15 set (kept, flagged in their status)."""
        return self._error_records

    def device_info(self) -> DeviceInfo:
        return DeviceInfo(
            driver=self.name,
            address=self.address(),
            serial=self.serial,
            firmware=self.firmware,
            model="ATI Net CANbus OEM",
        )

    def attachments(self) -> dict[str, bytes]:
        if self.counts is None or self.units is None:
            return {}
        lines = [
            f"serial {self.serial}",
            f"firmware {self.firmware}",
            f"counts_per_force {self.counts.counts_per_force}",
            f"counts_per_torque {self.counts.counts_per_torque}",
            f"force_unit {FORCE_UNITS[self.units.force_units]}",
            f"torque_unit {TORQUE_UNITS[self.units.torque_units]}",
            "matrix (rows Fx Fy Fz Tx Ty Tz, columns sg0..sg5)",
            *(" ".join(repr(float(v)) for v in row) for row in self.matrix),
        ]
        return {"netcan_calibration.txt": ("\n".join(lines) + "\n").encode()}

    # -- lifecycle ---------------------------------------------------------------------------
    def _open(self) -> None:
        s = self.settings
        options: dict[str, Any] = {"interface": s.interface, "channel": s.channel}
        if s.bitrate is not None:
            options["bitrate"] = s.bitrate
        try:
            self._bus = can.Bus(**options)
        except (can.CanError, OSError, ValueError, ImportError) as exc:
            raise DeviceConnectionError(f"{self.describe()}: cannot open the bus: {exc}") from exc
        try:
            serial = self._query(CanOpcode.READ_SERIAL, b"", ((0x5, 8),))
            self.serial = SerialAnswer.unpack(serial[0]).serial
            counts = self._query(CanOpcode.READ_COUNTS, b"", ((0x7, 8),))
            self.counts = CountsAnswer.unpack(counts[0])
            self.units = UnitsAnswer.unpack(self._query(CanOpcode.READ_UNITS, b"", ((0x8, 2),))[0])
            firmware = self._query(CanOpcode.READ_FIRMWARE, b"", ((0xF, 4),))
            self.firmware = str(FirmwareAnswer.unpack(firmware[0]))
            rows = []
            for row in range(6):
                request = MatrixRowAnswer.REQUEST.pack(row)
                parts = self._query(CanOpcode.READ_MATRIX_ROW, request, MatrixRowAnswer.ANSWERS)
                rows.append(MatrixRowAnswer.unpack((parts[0], parts[1], parts[2])).values)
            fscale = force_scale_to_n(FORCE_UNITS[self.units.force_units])
            tscale = torque_scale_to_nm(TORQUE_UNITS[self.units.torque_units])
        except (CanDecodeError, RdtDecodeError) as exc:
            raise DeviceError(f"{self.describe()}: {exc}") from exc
        self.matrix = np.array(rows, dtype=np.float64)
        per_unit = np.array(
            [fscale / self.counts.counts_per_force] * 3
            + [tscale / self.counts.counts_per_torque] * 3
        )
        self._scaled = self.matrix * per_unit[:, None]
        self._next_poll_s = time.monotonic()

    def _close(self) -> None:
        bus, self._bus = self._bus, None
        if bus is not None:
            bus.shutdown()

    def _send(self, opcode: int, data: bytes) -> None:
        if self._bus is None:
            raise AcquisitionError(f"{self.describe()}: not open")
        msg = can.Message(
            arbitration_id=can_id(self.settings.base_id, opcode), data=data, is_extended_id=False
        )
        try:
            self._bus.send(msg)
        except can.CanError as exc:
            raise DeviceError(f"{self.describe()}: cannot send opcode 0x{opcode:x}: {exc}") from exc

    def _query(self, opcode: int, data: bytes, answers: tuple[tuple[int, int], ...]) -> list[bytes]:
        """Send a request and wait for one answer frame of each (low nibble, length)."""
        timeout_s = max(self.settings.timeout_s, 0.2)
        for _attempt in range(2):
            self._send(opcode, data)
            got = self._collect(answers, time.monotonic() + timeout_s, during_open=True)
            if got is not None:
                return got
        raise DeviceConnectionError(
            f"{self.describe()}: no answer to opcode 0x{opcode:x} within {timeout_s:.2f} s"
        )

    def _collect(
        self,
        answers: tuple[tuple[int, int], ...],
        deadline_s: float,
        *,
        during_open: bool = False,
    ) -> list[bytes] | None:
        """One frame of each (low nibble, length) before ``deadline_s``, or None on time-out.

        Frames of the board that are not wanted (late, repeated, the wrong length) are
        rejected, except while opening, when leftovers of an earlier session may linger."""
        bus = self._bus
        if bus is None:
            return None
        base = can_id(self.settings.base_id, 0)
        sizes = dict(answers)
        got: dict[int, bytes] = {}
        while len(got) < len(sizes):
            wait = deadline_s - time.monotonic()
            if wait <= 0:
                return None
            msg = bus.recv(wait)
            if msg is None:
                return None
            if msg.is_extended_id or msg.is_remote_frame or (msg.arbitration_id & ~0xF) != base:
                continue  # another board's traffic
            nibble = msg.arbitration_id & 0xF
            if nibble == 0 and msg.dlc == 0:
                continue  # a poll request from another host, not an answer
            if nibble in got or sizes.get(nibble) != msg.dlc:
                if not during_open:
                    self.counters.add(rejected=1)  # late, repeated, unexpected or misshapen
                continue
            got[nibble] = bytes(msg.data)
        return [got[n] for n, _size in answers]

    # -- polling -----------------------------------------------------------------------------
    def _recv(self, timeout_s: float) -> list[Sample | Frame]:
        now = time.monotonic()
        wait = self._next_poll_s - now
        if wait > max(0.0, timeout_s):
            self._drain(now + max(0.0, timeout_s))
            return []
        if wait > 0:
            self._drain(self._next_poll_s)
        now = time.monotonic()
        if now - self._next_poll_s > _CATCH_UP_S:
            self._next_poll_s = now
        self._next_poll_s += self._period_s
        self._polls += 1
        self._send(CanOpcode.READ_GAUGES, b"")
        frames = self._collect(GaugeAnswer.ANSWERS, time.monotonic() + self.settings.timeout_s)
        host_ns = self.clock.now_ns()
        if frames is None:
            self.counters.add(dropped=1)
            return []
        try:
            answer = GaugeAnswer.unpack(frames[0], frames[1])
        except CanDecodeError:
            self.counters.add(rejected=1)
            return []
        self.counters.add(received=1)
        return [self._sample(answer, host_ns)]

    def _drain(self, until_s: float) -> None:
        """Wait until ``until_s``, rejecting stray answers that arrive meanwhile."""
        bus = self._bus
        if bus is None:
            return
        base = can_id(self.settings.base_id, 0)
        while True:
            wait = until_s - time.monotonic()
            if wait <= 0:
                return
            msg = bus.recv(wait)
            if msg is None:
                return
            if (msg.arbitration_id & ~0xF) == base and msg.dlc and not msg.is_extended_id:
                self.counters.add(rejected=1)

    def _sample(self, answer: GaugeAnswer, host_time_ns: int) -> Sample:
        wrench = self._scaled @ np.asarray(answer.gauges, dtype=np.float64)
        if answer.status & STATUS_ERROR_BIT:
            self._error_records += 1
        message = WrenchSample.model_construct(
            frame_id="sensor",
            device_time_s=None,  # the board has no clock of its own
            force_n=[float(wrench[0]), float(wrench[1]), float(wrench[2])],
            torque_nm=[float(wrench[3]), float(wrench[4]), float(wrench[5])],
            rdt_sequence=None,
            ft_sequence=None,
            status=answer.status,
        )
        return Sample(FORCE, message, host_time_ns, self._polls)
