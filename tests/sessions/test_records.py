"""The layouts ``sessions.records`` unpacks itself agree with the MCAP library's codecs."""

from __future__ import annotations

import zlib

import pytest
import zstandard
from mcap.data_stream import RecordBuilder
from mcap.opcode import Opcode
from mcap.records import Chunk, Message, MessageIndex

from sessions.records import (
    RECORD_HEADER,
    ChunkMessage,
    RecordDamageError,
    chunk_header,
    chunk_messages,
    message_index_times,
    read_chunk,
    record_at,
)


def test_message_prefix_matches_the_library() -> None:
    builder = RecordBuilder()
    for seq, t in ((7, 30), (8, 10), (9, 20)):
        Message(channel_id=3, log_time=t, data=b"{}" * seq, publish_time=t + 1, sequence=seq).write(
            builder
        )
    data = bytes(builder.end())
    got = chunk_messages(data, 0)
    assert got == [
        ChunkMessage(10, 3, 8, 11, b"{}" * 8),
        ChunkMessage(20, 3, 9, 21, b"{}" * 9),
        ChunkMessage(30, 3, 7, 31, b"{}" * 7),
    ]
    assert [m.sequence for m in chunk_messages(data, 0, ordered=False)] == [7, 8, 9]
    assert [m.data for m in chunk_messages(data, 0, payload=set())] == [b"", b"", b""]


def test_message_index_entries_match_the_library() -> None:
    builder = RecordBuilder()
    MessageIndex(channel_id=5, records=[(100, 0), (90, 40), (300, 80)]).write(builder)
    data = bytes(builder.end())
    opcode, body, end = record_at(data, 0, len(data))
    assert opcode == Opcode.MESSAGE_INDEX and end == len(data)
    assert RECORD_HEADER.size == 9
    cid, times = message_index_times(data, body, end)
    assert cid == 5 and times.tolist() == [100, 90, 300]


def _chunk_record(records: bytes, compression: str, crc: int | None = None) -> bytes:
    data = zstandard.ZstdCompressor().compress(records) if compression == "zstd" else records
    builder = RecordBuilder()
    Chunk(
        compression=compression,
        data=data,
        message_end_time=20,
        message_start_time=10,
        uncompressed_crc=zlib.crc32(records) if crc is None else crc,
        uncompressed_size=len(records),
    ).write(builder)
    return b"pad" + bytes(builder.end())  # the record starts at byte 3, not 0


@pytest.mark.parametrize("compression", ["zstd", ""])
def test_chunk_prefix_matches_the_library(compression: str) -> None:
    builder = RecordBuilder()
    Message(channel_id=1, log_time=10, data=b"x" * 50, publish_time=10, sequence=0).write(builder)
    records = bytes(builder.end())
    buf = _chunk_record(records, compression)
    opcode, body, end = record_at(buf, 3, len(buf))
    assert opcode == Opcode.CHUNK and end == len(buf)
    chunk, _start, stop = chunk_header(buf, 3, body, end)
    assert (chunk.compression, chunk.message_start_time, chunk.message_end_time) == (
        compression,
        10,
        20,
    )
    assert chunk.uncompressed_size == len(records) and stop == end
    _chunk, data, rec_end = read_chunk(buf, 3, len(buf))
    assert data == records and type(data) is bytes and rec_end == end


def test_chunk_damage_is_reported_at_the_chunk() -> None:
    builder = RecordBuilder()
    Message(channel_id=1, log_time=10, data=b"y" * 50, publish_time=10, sequence=0).write(builder)
    records = bytes(builder.end())
    bad_crc = _chunk_record(records, "zstd", crc=zlib.crc32(records) ^ 1)
    with pytest.raises(RecordDamageError, match="CRC") as info:
        read_chunk(bad_crc, 3, len(bad_crc))
    assert info.value.offset == 3
    good = bytearray(_chunk_record(records, "zstd"))
    good[-5] ^= 0xFF  # inside the compressed bytes
    with pytest.raises(RecordDamageError) as info:
        read_chunk(bytes(good), 3, len(good))
    assert info.value.offset == 3
    # A record whose stated records length runs past its end.
    cut = _chunk_record(records, "")
    _op, body, end = record_at(cut, 3, len(cut))
    with pytest.raises(RecordDamageError, match="past"):
        chunk_header(cut, 3, body, end - 1)
