"""The fake Net CANbus board spoken to with raw python-can frames."""

from __future__ import annotations

import struct
import uuid
from collections.abc import Iterator

import can
import numpy as np
import pytest

from acquisition.drivers.netcan import STATUS_ERROR_BIT, GaugeAnswer, MatrixRowAnswer
from acquisition.errors import AcquisitionError
from acquisition.fakes.netcan import FakeNetCAN, default_matrix
from acquisition.fakes.wrench_sources import constant_source


@pytest.fixture
def bus_name() -> str:
    return f"fake-netcan-{uuid.uuid4().hex}"


@pytest.fixture
def bus(bus_name: str) -> Iterator[can.BusABC]:
    b = can.Bus(interface="virtual", channel=bus_name)
    yield b
    b.shutdown()


def ask(bus: can.BusABC, arbitration_id: int, data: bytes, answers: int) -> list[can.Message]:
    bus.send(can.Message(arbitration_id=arbitration_id, data=data, is_extended_id=False))
    out = []
    for _ in range(answers):
        msg = bus.recv(1.0)
        assert msg is not None, f"no answer to 0x{arbitration_id:03x}"
        out.append(msg)
    return out


def test_answers_every_opcode_with_exact_frames(bus: can.BusABC, bus_name: str) -> None:
    with FakeNetCAN(
        constant_source(), channel=bus_name, base_id=0x12, serial="AB12", firmware=(4, 5, 6)
    ) as fake:
        (serial,) = ask(bus, 0x125, b"", 1)
        (counts,) = ask(bus, 0x127, b"", 1)
        (units,) = ask(bus, 0x128, b"", 1)
        (firmware,) = ask(bus, 0x12F, b"", 1)
        row = ask(bus, 0x122, bytes([4]), 3)
        matrix = fake.matrix
    assert (serial.arbitration_id, bytes(serial.data)) == (0x125, b"AB12\0\0\0\0")
    assert bytes(counts.data) == struct.pack(">ii", 1_000_000, 1_000_000)
    assert bytes(units.data) == bytes([2, 3])
    assert bytes(firmware.data) == struct.pack(">BBH", 4, 5, 6)
    assert [m.arbitration_id for m in row] == [0x122, 0x123, 0x124]
    parts = (bytes(row[0].data), bytes(row[1].data), bytes(row[2].data))
    assert MatrixRowAnswer.unpack(parts).values == tuple(matrix[4])
    assert not any(m.is_extended_id for m in [serial, counts, units, firmware, *row])


def test_gauges_are_the_wrench_run_back_through_the_matrix(bus: can.BusABC, bus_name: str) -> None:
    force, torque = (3.0, -1.5, 0.25), (0.02, -0.01, 0.05)
    with FakeNetCAN(constant_source(force, torque), channel=bus_name, base_id=1) as fake:
        first, second = ask(bus, 0x010, b"", 2)
        matrix = fake.matrix
    assert (first.arbitration_id, first.dlc, second.arbitration_id, second.dlc) == (
        0x010,
        8,
        0x011,
        6,
    )
    answer = GaugeAnswer.unpack(bytes(first.data), bytes(second.data))
    assert answer.status == 0
    wrench = matrix @ np.array(answer.gauges) / 1_000_000
    tolerance = 0.5 * np.abs(matrix).sum(axis=1) / 1_000_000
    assert np.all(np.abs(wrench - np.array(force + torque)) <= tolerance)


def test_saturated_gauges_set_the_error_bit(bus_name: str) -> None:
    with FakeNetCAN(constant_source((500.0, 0.0, 0.0)), channel=bus_name) as fake:
        status, gauges = fake.gauges_for(np.array([500.0, 0, 0]), np.zeros(3))
    assert status & STATUS_ERROR_BIT
    assert max(gauges) == 2**15 - 1


def test_stays_quiet_for_other_boards_and_unknown_opcodes(bus: can.BusABC, bus_name: str) -> None:
    with FakeNetCAN(constant_source(), channel=bus_name, base_id=2) as fake:
        bus.send(can.Message(arbitration_id=0x030, data=b"", is_extended_id=False))
        bus.send(can.Message(arbitration_id=0x02C, data=b"", is_extended_id=False))
        bus.send(can.Message(arbitration_id=0x022, data=bytes([9]), is_extended_id=False))
        assert bus.recv(0.15) is None
        assert fake.polls_answered == 0


def test_refuses_a_singular_matrix(bus_name: str) -> None:
    with pytest.raises(AcquisitionError, match="invertible"):
        FakeNetCAN(constant_source(), channel=bus_name, matrix=np.zeros((6, 6)))


def test_default_matrix_is_float32_exact_and_well_conditioned() -> None:
    m = default_matrix(1_000_000, 1_000_000)
    np.testing.assert_array_equal(m, m.astype(np.float32).astype(np.float64))
    assert np.linalg.cond(m / np.abs(m).max(axis=1, keepdims=True)) < 2.0
