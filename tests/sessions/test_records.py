"""The two layouts ``sessions.records`` unpacks itself agree with the MCAP library's codecs."""

from __future__ import annotations

from mcap.data_stream import RecordBuilder
from mcap.opcode import Opcode
from mcap.records import Message, MessageIndex

from sessions.records import (
    RECORD_HEADER,
    ChunkMessage,
    chunk_messages,
    message_index_times,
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
