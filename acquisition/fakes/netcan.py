"""A fake ATI Net CANbus OEM board on any python-can bus (``virtual`` in tests).

It answers the opcodes of ``docs/protocols.md`` with byte-exact frames. Its strain gauges are the
source's wrench (sensor frame) run backwards through its calibration: gauges =
matrix⁻¹ · (wrench · counts-per-unit), rounded to int16 (saturating, with status bit 15 set).
The wrench is sampled at the instant each poll arrives (``t_s`` since start or the shared
``time_origin_s``).
"""

from __future__ import annotations

import threading
import time
from typing import Self

import can
import numpy as np
import numpy.typing as npt

from acquisition.drivers.netcan import (
    STATUS_ERROR_BIT,
    CanOpcode,
    CountsAnswer,
    FirmwareAnswer,
    GaugeAnswer,
    MatrixRowAnswer,
    SerialAnswer,
    UnitsAnswer,
    can_id,
)
from acquisition.errors import AcquisitionError
from acquisition.fakes.base import DeviceFake
from acquisition.fakes.faults import FaultInjector, FaultKind, FaultPlan
from acquisition.fakes.wrench_sources import WrenchSource
from schemas.rig import NetCANSettings

F64 = npt.NDArray[np.float64]
_INT16_MIN, _INT16_MAX = -(2**15), 2**15 - 1


def default_matrix(counts_per_force: int, counts_per_torque: int) -> F64:
    """A well-conditioned calibration (gauges → counts): about 1000 gauge counts per N and
    50 000 per N·m (so ±32 N and ±0.65 N·m fit int16), with some cross-coupling.
    Values are float32-exact, as the board sends float32."""
    coupling = np.array(
        [
            [1.00, 0.04, -0.03, 0.02, 0.01, -0.02],
            [-0.02, 1.00, 0.05, -0.01, 0.03, 0.01],
            [0.03, -0.01, 1.00, 0.04, -0.02, 0.02],
            [0.01, 0.02, -0.04, 1.00, 0.03, -0.01],
            [-0.03, 0.01, 0.02, -0.02, 1.00, 0.04],
            [0.02, -0.03, 0.01, 0.03, -0.01, 1.00],
        ]
    )
    per_gauge = np.array([counts_per_force / 1000.0] * 3 + [counts_per_torque / 50_000.0] * 3)
    matrix: F64 = (coupling * per_gauge[:, None]).astype(np.float32).astype(np.float64)
    return matrix


class FakeNetCAN(DeviceFake):
    """The board on a python-can bus; a context manager with ``start()``/``stop()``."""

    def __init__(
        self,
        source: WrenchSource,
        *,
        interface: str = "virtual",
        channel: str = "netcan-fake",
        base_id: int = 0,
        matrix: F64 | None = None,
        counts_per_force: int = 1_000_000,
        counts_per_torque: int = 1_000_000,
        serial: str = "FTCAN001",
        firmware: tuple[int, int, int] = (1, 0, 0),
        faults: FaultPlan | None = None,
        time_origin_s: float | None = None,
    ) -> None:
        m = default_matrix(counts_per_force, counts_per_torque) if matrix is None else matrix
        m = np.asarray(m, dtype=np.float32).astype(np.float64)
        if m.shape != (6, 6) or abs(np.linalg.det(m)) < 1e-12:
            raise AcquisitionError("fake Net CANbus: the matrix must be an invertible 6×6")
        self._source = source
        self._interface = interface
        self._channel = channel
        self._base_id = base_id
        self.matrix = m
        self._inverse = np.linalg.inv(m)
        self._per_unit = np.array([counts_per_force] * 3 + [counts_per_torque] * 3, dtype=float)
        self._counts = CountsAnswer(counts_per_force, counts_per_torque)
        self._serial = SerialAnswer(serial)
        self._firmware = FirmwareAnswer(*firmware)
        self.faults = FaultInjector(faults or FaultPlan())
        self._time_origin_s = time_origin_s
        self._t0 = 0.0
        self._bus: can.BusABC | None = None
        self._thread: threading.Thread | None = None
        self._stop = threading.Event()
        self.polls_answered = 0
        self.error: BaseException | None = None

    def start(self) -> Self:
        """Join the bus and start answering; returns ``self``."""
        if self._thread is not None:
            return self
        try:
            self._bus = can.Bus(interface=self._interface, channel=self._channel)
        except (can.CanError, OSError, ValueError, ImportError) as exc:
            raise AcquisitionError(
                f"fake Net CANbus: cannot open {self._interface}/{self._channel}: {exc}"
            ) from exc
        self._t0 = time.monotonic() if self._time_origin_s is None else self._time_origin_s
        self._stop.clear()
        self._thread = threading.Thread(target=self._loop, name="fake-netcan", daemon=True)
        self._thread.start()
        return self

    def stop(self) -> None:
        """Stop answering and leave the bus; safe to call twice."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join()
            self._thread = None
        if self._bus is not None:
            self._bus.shutdown()
            self._bus = None

    def settings(self, *, rate_hz: float = 1000.0, timeout_s: float = 0.05) -> NetCANSettings:
        """Rig settings that point a ``NetCANDriver`` at this fake."""
        return NetCANSettings(
            driver="netcan",
            interface=self._interface,
            channel=self._channel,
            base_id=self._base_id,
            rate_hz=rate_hz,
            timeout_s=timeout_s,
        )

    def gauges_for(self, force_n: F64, torque_nm: F64) -> tuple[int, tuple[int, ...]]:
        """(status, gauges) the board reports under this wrench."""
        wrench = np.concatenate([np.asarray(force_n), np.asarray(torque_nm)]) * self._per_unit
        raw = np.rint(self._inverse @ wrench)
        status = 0
        if np.any(raw < _INT16_MIN) or np.any(raw > _INT16_MAX):
            status |= STATUS_ERROR_BIT  # saturated gauge
        g = np.clip(raw, _INT16_MIN, _INT16_MAX).astype(int)
        return status, tuple(int(v) for v in g)

    # -- the board ---------------------------------------------------------------------------
    def _loop(self) -> None:
        try:
            while not self._stop.is_set():
                bus = self._bus
                if bus is None:
                    return
                msg = bus.recv(0.05)
                if msg is None or msg.is_extended_id or msg.is_remote_frame:
                    continue
                if (msg.arbitration_id >> 4) != self._base_id:
                    continue
                self._answer(bus, msg.arbitration_id & 0xF, bytes(msg.data))
        except Exception as exc:  # surfaced to tests through .error; the board goes mute
            self.error = exc

    def _send(self, bus: can.BusABC, nibble: int, payload: bytes) -> None:
        bus.send(
            can.Message(
                arbitration_id=can_id(self._base_id, nibble), data=payload, is_extended_id=False
            )
        )

    def _answer(self, bus: can.BusABC, opcode: int, data: bytes) -> None:
        t_s = time.monotonic() - self._t0
        if self.faults.silence_at(t_s) is not None:
            return
        if opcode == CanOpcode.READ_GAUGES and not data:
            force, torque = self._source(t_s)
            status, g = self.gauges_for(force, torque)
            if self.faults.error_at(t_s):
                status |= STATUS_ERROR_BIT
                self.faults.note_error_flagged()
            first, second = GaugeAnswer(status, (g[0], g[1], g[2], g[3], g[4], g[5])).pack()
            for kind in self.faults.extras(t_s):
                self._send(bus, *self._bad_frame(kind))
            # Faults act on the first frame: cut short, or sent twice.
            for payload in self.faults.outgoing(first, t_s):
                self._send(bus, 0x0, payload)
            self._send(bus, 0x1, second)
            self.polls_answered += 1
        elif opcode == CanOpcode.READ_MATRIX_ROW and len(data) == 1 and data[0] < 6:
            row = self.matrix[data[0]]
            values = (row[0], row[1], row[2], row[3], row[4], row[5])
            for nibble, payload in zip(
                MatrixRowAnswer.IDS, MatrixRowAnswer(values).pack(), strict=True
            ):
                self._send(bus, nibble, payload)
        elif opcode == CanOpcode.READ_SERIAL:
            self._send(bus, SerialAnswer.ID, self._serial.pack())
        elif opcode == CanOpcode.READ_COUNTS:
            self._send(bus, CountsAnswer.ID, self._counts.pack())
        elif opcode == CanOpcode.READ_UNITS:
            self._send(bus, UnitsAnswer.ID, UnitsAnswer(2, 3).pack())
        elif opcode == CanOpcode.READ_FIRMWARE:
            self._send(bus, FirmwareAnswer.ID, self._firmware.pack())

    def _bad_frame(self, kind: FaultKind) -> tuple[int, bytes]:
        if kind is FaultKind.GARBAGE:
            return 0x0, self.faults.garbage(max_size=7)  # a gauge frame of the wrong length
        return 0x1, self.faults.garbage(max_size=8, avoid_multiple_of=6)  # wrong second frame
