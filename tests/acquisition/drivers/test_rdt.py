"""Codecs of the Net F/T wire formats: round trips, the bytes themselves, malformed input."""

from __future__ import annotations

import contextlib
import struct

import pytest
from hypothesis import given
from hypothesis import strategies as st

from acquisition.drivers.rdt import (
    FORCE_UNITS,
    RDT_HEADER,
    TORQUE_UNITS,
    XML_TAGS,
    CalInfoRequest,
    CalInfoResponse,
    NetFTConfig,
    RdtCommand,
    RdtDecodeError,
    RdtRecord,
    RdtRequest,
    force_scale_to_n,
    pack_datagram,
    torque_scale_to_nm,
    unpack_datagram,
    unpack_fields,
)

u16 = st.integers(0, 2**16 - 1)
u32 = st.integers(0, 2**32 - 1)
i32 = st.integers(-(2**31), 2**31 - 1)
counts6 = st.tuples(i32, i32, i32, i32, i32, i32)
records = st.builds(RdtRecord, u32, u32, u32, counts6)


@given(u16, u32)
def test_request_round_trips(command: int, count: int) -> None:
    request = RdtRequest(command, count)
    data = request.pack()
    assert len(data) == 8 and data[:2] == b"\x12\x34"
    assert RdtRequest.unpack(data) == request


def test_start_request_bytes_are_big_endian() -> None:
    assert RdtRequest(RdtCommand.START_BUFFERED, 5).pack() == bytes.fromhex("1234000300000005")
    assert RdtRequest(RdtCommand.SET_SOFTWARE_BIAS).pack() == bytes.fromhex("1234004200000000")


@pytest.mark.parametrize(
    "data", [b"", b"\x12\x34\x00\x02", bytes.fromhex("4321000200000000"), b"\x12\x34" + b"\0" * 7]
)
def test_request_refuses_malformed_bytes(data: bytes) -> None:
    with pytest.raises(RdtDecodeError, match="RDT request"):
        RdtRequest.unpack(data)


@given(records)
def test_record_round_trips(record: RdtRecord) -> None:
    data = record.pack()
    assert len(data) == 36
    assert RdtRecord.unpack(data) == record


def test_record_layout_field_by_field() -> None:
    record = RdtRecord(7, 1000, 1 << 31, (1, -1, 2, -2, 3, -3))
    expected = struct.pack(">III6i", 7, 1000, 1 << 31, 1, -1, 2, -2, 3, -3)
    assert record.pack() == expected
    assert record.is_error
    assert not RdtRecord(1, 1, 0x7FFFFFFF, (0,) * 6).is_error


@pytest.mark.parametrize("size", [0, 1, 35, 37, 72])
def test_record_refuses_the_wrong_size(size: int) -> None:
    with pytest.raises(RdtDecodeError, match="36"):
        RdtRecord.unpack(b"\0" * size)


@given(st.lists(records, min_size=1, max_size=40))
def test_datagram_round_trips(batch: list[RdtRecord]) -> None:
    data = pack_datagram(batch)
    assert len(data) == 36 * len(batch)
    assert unpack_datagram(data) == batch
    # The reader's form: the same records as field tuples, in wire order.
    assert unpack_fields(data) == [
        (r.rdt_sequence, r.ft_sequence, r.status, *r.counts) for r in batch
    ]


@pytest.mark.parametrize("size", [0, 8, 35, 37, 71, 36 * 41])
def test_datagram_refuses_sizes_that_are_not_whole_records(size: int) -> None:
    with pytest.raises(RdtDecodeError, match="RDT datagram"):
        unpack_datagram(b"\x01" * size)


@given(st.binary(max_size=2000))
def test_datagram_parser_only_raises_its_own_error(data: bytes) -> None:
    try:
        out = unpack_datagram(data)
    except RdtDecodeError:
        assert not data or len(data) % 36 or len(data) > 36 * 40
    else:
        assert len(out) == len(data) // 36


def test_calibration_command_is_20_bytes_starting_with_one() -> None:
    data = CalInfoRequest().pack()
    assert data == b"\x01" + b"\0" * 19
    assert CalInfoRequest.unpack(data).command == 1
    with pytest.raises(RdtDecodeError):
        CalInfoRequest.unpack(data[:19])


@given(
    st.sampled_from(sorted(FORCE_UNITS)),
    st.sampled_from(sorted(TORQUE_UNITS)),
    st.integers(1, 2**32 - 1),
    st.integers(1, 2**32 - 1),
    st.tuples(u16, u16, u16, u16, u16, u16),
)
def test_calibration_answer_round_trips(
    fu: int, tu: int, cpf: int, cpt: int, sf: tuple[int, int, int, int, int, int]
) -> None:
    answer = CalInfoResponse(fu, tu, cpf, cpt, sf)
    data = answer.pack()
    assert len(data) == 24 and struct.unpack(">H", data[:2]) == (RDT_HEADER,)
    assert CalInfoResponse.unpack(data) == answer


def test_calibration_answer_layout() -> None:
    data = CalInfoResponse(2, 3, 1_000_000, 2_000_000).pack()
    assert data == struct.pack(">HBBII6H", 0x1234, 2, 3, 1_000_000, 2_000_000, 1, 1, 1, 1, 1, 1)
    answer = CalInfoResponse.unpack(data)
    assert (answer.force_unit, answer.torque_unit) == ("N", "N-m")


@pytest.mark.parametrize(
    ("data", "match"),
    [
        (b"\x12\x34" + b"\0" * 21, "24"),
        (struct.pack(">HBBII6H", 0x4321, 2, 3, 1, 1, 1, 1, 1, 1, 1, 1), "header"),
        (struct.pack(">HBBII6H", 0x1234, 9, 3, 1, 1, 1, 1, 1, 1, 1, 1), "unit"),
        (struct.pack(">HBBII6H", 0x1234, 2, 0, 1, 1, 1, 1, 1, 1, 1, 1), "unit"),
        (struct.pack(">HBBII6H", 0x1234, 2, 3, 0, 1, 1, 1, 1, 1, 1, 1), "zero"),
    ],
    ids=["short", "header", "force-unit", "torque-unit", "zero-counts"],
)
def test_calibration_answer_refuses_malformed_bytes(data: bytes, match: str) -> None:
    with pytest.raises(RdtDecodeError, match=match):
        CalInfoResponse.unpack(data)


@given(st.binary(max_size=64))
def test_calibration_answer_parser_only_raises_its_own_error(data: bytes) -> None:
    with contextlib.suppress(RdtDecodeError):
        CalInfoResponse.unpack(data)


# -- /netftapi2.xml --------------------------------------------------------------------------

configs = st.builds(
    NetFTConfig,
    counts_per_force=st.integers(1, 2**32 - 1),
    counts_per_torque=st.integers(1, 2**32 - 1),
    rate_hz=st.integers(1, 7000),
    buffer_size=st.integers(1, 40),
    force_unit=st.sampled_from(["N", "lbf"]),
    torque_unit=st.sampled_from(["Nm", "lbf-in"]),
    product=st.text(st.characters(min_codepoint=32, max_codepoint=126), max_size=20).map(str.strip),
    serial=st.text("ABCDEF0123456789-", max_size=12),
    firmware=st.text("0123456789.", max_size=8),
    bias=st.tuples(i32, i32, i32, i32, i32, i32),
)


@given(configs)
def test_settings_page_round_trips(config: NetFTConfig) -> None:
    data = config.pack()
    assert data.startswith(b"<?xml") and b"<netft>" in data
    assert NetFTConfig.unpack(data) == config


def test_settings_page_reads_a_device_page_with_extra_elements() -> None:
    page = (
        b"<?xml version='1.0'?><netft><setserial>FT1</setserial><cfgcpf>1000000</cfgcpf>"
        b"<cfgcpt>1000</cfgcpt><runsg>1;2;3</runsg><comrdtrate>7000</comrdtrate>"
        b"<comrdtbsiz>40</comrdtbsiz><scfgfu>N</scfgfu><scfgtu>Nmm</scfgtu>"
        b"<setbias>0;0;0;0;0;1</setbias></netft>"
    )
    config = NetFTConfig.unpack(page)
    assert (config.counts_per_force, config.counts_per_torque) == (1_000_000, 1000)
    assert (config.rate_hz, config.buffer_size, config.serial) == (7000, 40, "FT1")
    assert config.bias == (0, 0, 0, 0, 0, 1)
    assert torque_scale_to_nm(config.torque_unit) == 0.001


@pytest.mark.parametrize(
    ("page", "match"),
    [
        (b"not xml at all", "not XML"),
        (b"<html><body/></html>", "<html>"),
        (b"<netft><cfgcpt>1</cfgcpt><comrdtrate>1</comrdtrate></netft>", "cfgcpf"),
        (b"<netft><cfgcpf>x</cfgcpf></netft>", "not an integer"),
        (
            b"<netft><cfgcpf>1</cfgcpf><cfgcpt>1</cfgcpt><comrdtrate>9000</comrdtrate>"
            b"<comrdtbsiz>1</comrdtbsiz></netft>",
            "outside",
        ),
        (
            b"<netft><cfgcpf>1</cfgcpf><cfgcpt>1</cfgcpt><comrdtrate>10</comrdtrate>"
            b"<comrdtbsiz>1</comrdtbsiz><setbias>a;b</setbias></netft>",
            "setbias",
        ),
    ],
    ids=["not-xml", "wrong-root", "missing", "not-integer", "out-of-range", "bad-bias"],
)
def test_settings_page_refuses_malformed_pages(page: bytes, match: str) -> None:
    with pytest.raises(RdtDecodeError, match=match):
        NetFTConfig.unpack(page)


@given(st.binary(max_size=300))
def test_settings_page_parser_only_raises_its_own_error(data: bytes) -> None:
    with contextlib.suppress(RdtDecodeError):
        NetFTConfig.unpack(data)


def test_unit_scales() -> None:
    assert force_scale_to_n("N") == 1.0
    assert force_scale_to_n("lbf") == pytest.approx(4.448222)
    assert torque_scale_to_nm("lbf-in") == pytest.approx(0.112985, rel=1e-5)
    with pytest.raises(RdtDecodeError, match="furlong"):
        force_scale_to_n("furlong")
    assert set(XML_TAGS) >= {"counts_per_force", "rate_hz", "buffer_size", "serial"}
