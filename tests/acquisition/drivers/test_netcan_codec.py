"""Codecs of the Net CANbus OEM frames: round trips, bytes, malformed payloads."""

from __future__ import annotations

import math
import struct

import pytest
from hypothesis import given
from hypothesis import strategies as st

from acquisition.drivers.netcan import (
    CanDecodeError,
    CountsAnswer,
    FirmwareAnswer,
    GaugeAnswer,
    MatrixRowAnswer,
    SerialAnswer,
    UnitsAnswer,
    can_id,
)

i16 = st.integers(-(2**15), 2**15 - 1)
f32 = st.floats(width=32, allow_nan=False, allow_infinity=False)


def test_ids_put_the_base_above_the_opcode() -> None:
    assert can_id(0, 0x0) == 0x000
    assert can_id(0x12, 0x7) == 0x127
    assert can_id(0x7F, 0xF) == 0x7FF


@given(st.integers(0, 2**16 - 1), st.tuples(i16, i16, i16, i16, i16, i16))
def test_gauge_answer_round_trips(status: int, gauges: tuple[int, ...]) -> None:
    answer = GaugeAnswer(status, gauges)  # type: ignore[arg-type]
    first, second = answer.pack()
    assert (len(first), len(second)) == (8, 6)
    assert GaugeAnswer.unpack(first, second) == answer


def test_gauge_answer_interleaves_even_and_odd_gauges() -> None:
    first, second = GaugeAnswer(0x8000, (0, 1, 2, 3, 4, -5)).pack()
    assert first == struct.pack(">Hhhh", 0x8000, 0, 2, 4)
    assert second == struct.pack(">hhh", 1, 3, -5)


@pytest.mark.parametrize(("first", "second"), [(b"\0" * 7, b"\0" * 6), (b"\0" * 8, b"\0" * 5)])
def test_gauge_answer_refuses_short_frames(first: bytes, second: bytes) -> None:
    with pytest.raises(CanDecodeError, match="gauge answer"):
        GaugeAnswer.unpack(first, second)


@given(st.tuples(f32, f32, f32, f32, f32, f32))
def test_matrix_row_round_trips(values: tuple[float, ...]) -> None:
    answer = MatrixRowAnswer(values)  # type: ignore[arg-type]
    parts = answer.pack()
    assert [len(p) for p in parts] == [8, 8, 8]
    assert MatrixRowAnswer.unpack(parts).values == values


def test_matrix_row_refuses_bad_frames() -> None:
    good = struct.pack(">ff", 1.0, 2.0)
    with pytest.raises(CanDecodeError, match="frame 1"):
        MatrixRowAnswer.unpack((good, good[:7], good))
    with pytest.raises(CanDecodeError, match="finite"):
        MatrixRowAnswer.unpack((good, struct.pack(">ff", math.nan, 0.0), good))


def test_small_answers_round_trip_and_check_their_fields() -> None:
    assert SerialAnswer.unpack(SerialAnswer("FT12345").pack()) == SerialAnswer("FT12345")
    assert SerialAnswer("FT12345").pack() == b"FT12345\0"
    assert CountsAnswer.unpack(CountsAnswer(1000, 20).pack()) == CountsAnswer(1000, 20)
    assert UnitsAnswer.unpack(bytes([2, 3])) == UnitsAnswer(2, 3)
    firmware = FirmwareAnswer.unpack(FirmwareAnswer(2, 1, 300).pack())
    assert str(firmware) == "2.1.300"
    with pytest.raises(CanDecodeError, match="not ASCII"):
        SerialAnswer.unpack(b"\xff" * 8)
    with pytest.raises(CanDecodeError, match="not positive"):
        CountsAnswer.unpack(struct.pack(">ii", 0, 5))
    with pytest.raises(CanDecodeError, match="unknown"):
        UnitsAnswer.unpack(bytes([2, 99]))
    with pytest.raises(CanDecodeError, match="firmware"):
        FirmwareAnswer.unpack(b"\1\2")


@given(st.binary(max_size=9), st.binary(max_size=9))
def test_any_payload_is_parsed_or_refused_with_the_codec_error(a: bytes, b: bytes) -> None:
    for parse in (
        lambda: GaugeAnswer.unpack(a, b),
        lambda: MatrixRowAnswer.unpack((a, b, a)),
        lambda: SerialAnswer.unpack(a),
        lambda: CountsAnswer.unpack(a),
        lambda: UnitsAnswer.unpack(a),
        lambda: FirmwareAnswer.unpack(a),
    ):
        try:
            parse()
        except CanDecodeError:
            continue
