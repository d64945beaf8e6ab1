"""Log-time order across chunks: chunks open only when the merge reaches them."""

from __future__ import annotations

from sessions.chunks import in_log_time_order, start_order
from sessions.index import ChunkRef
from sessions.records import ChunkMessage


def _msgs(*times: int, cid: int = 0) -> list[ChunkMessage]:
    return [ChunkMessage(t, cid, k, t, b"") for k, t in enumerate(times)]


def test_overlapping_chunks_merge_and_open_lazily() -> None:
    chunks = {
        0: _msgs(0, 5, 12, cid=0),  # overlaps the next chunk
        100: _msgs(10, 11, 20, cid=1),
        200: _msgs(30, 31, cid=2),  # starts after both end
    }
    refs = start_order(
        [ChunkRef(o, m[0].log_time_ns, m[-1].log_time_ns) for o, m in chunks.items()]
    )
    opened: list[int] = []

    def load(ref: ChunkRef) -> list[ChunkMessage]:
        opened.append(ref.offset)
        return chunks[ref.offset]

    out = []
    for m in in_log_time_order(refs, load):
        out.append(m)
        if m.log_time_ns == 5:
            assert opened == [0]  # the second chunk starts at 10: not yet opened
    assert [m.log_time_ns for m in out] == [0, 5, 10, 11, 12, 20, 30, 31]
    assert opened == [0, 100, 200]


def test_equal_times_keep_chunk_order() -> None:
    a, b = _msgs(1, 2, cid=0), _msgs(2, 3, cid=1)
    refs = [ChunkRef(0, 1, 2), ChunkRef(50, 2, 3)]
    got = list(in_log_time_order(refs, lambda r: a if r.offset == 0 else b))
    assert [(m.log_time_ns, m.channel_id) for m in got] == [(1, 0), (2, 0), (2, 1), (3, 1)]
