"""Reading a file's chunks for their messages, and putting those messages in log-time order.

``ChunkLoader`` decompresses the chunk a ``ChunkRef`` points at and returns its messages sorted
by log time; a damaged chunk is reported (the byte range, messages and log-time span it held,
with what was kept so far) and skipped, and loading goes on with the next.
``in_log_time_order`` merges the chunks with ``heapq.merge``: each chunk enters the merge as a
marker at its start time and is decompressed only when the merge reaches that time, so at most
the chunks that overlap in time are held at once, and a message is released once no later chunk
can hold an earlier one.
"""

from __future__ import annotations

import heapq
from collections.abc import Callable, Iterable, Iterator, Sequence
from typing import NamedTuple

from sessions.index import ChunkRef
from sessions.records import (
    Buffer,
    ChunkMessage,
    RecordDamageError,
    chunk_messages,
    log_time_of,
    message_at,
    read_chunk,
    record_at,
)
from sessions.salvage import SalvageReport, Skipped

OnDamage = Callable[[RecordDamageError, SalvageReport], None]
"""Called at each damaged chunk with the damage and the report so far (its last skipped range
is this chunk)."""


class ChunkLoader:
    """Loads chunks of one file (``buf``, ``size`` bytes) in the order they are asked for.

    ``wanted``: channels to keep (None: all); ``payload``: channels whose bytes are kept (None:
    all; others get ``b""``).
    """

    def __init__(
        self,
        buf: Buffer,
        size: int,
        on_damage: OnDamage,
        wanted: set[int] | None = None,
        payload: set[int] | None = None,
    ) -> None:
        self._buf = buf
        self._size = size
        self._on_damage = on_damage
        self._wanted = wanted
        self._payload = payload
        self.skipped: list[Skipped] = []
        self.kept_chunks = 0
        self.kept_messages = 0
        self._span: tuple[int, int] | None = None

    def load(self, ref: ChunkRef) -> list[ChunkMessage]:
        """The messages of ``ref`` sorted by log time ([] if the chunk is damaged)."""
        try:
            msgs = self._messages(ref)
        except RecordDamageError as exc:
            end = ref.offset + ref.length if ref.length else self._size
            self.skipped.append(
                Skipped(ref.offset, end, exc.why, ref.messages, ref.start_ns, ref.end_ns)
            )
            self._on_damage(exc, self.report())
            return []
        self.kept_chunks += 0 if ref.loose else 1
        self.kept_messages += len(msgs)
        if msgs:
            lo, hi = msgs[0].log_time_ns, msgs[-1].log_time_ns
            span = self._span
            self._span = (lo, hi) if span is None else (min(span[0], lo), max(span[1], hi))
        return msgs

    def _messages(self, ref: ChunkRef) -> list[ChunkMessage]:
        if ref.loose:
            _op, body, end = record_at(self._buf, ref.offset, self._size)
            msg = message_at(self._buf, body, end, ref.offset)
            wanted = self._wanted
            return [msg] if wanted is None or msg.channel_id in wanted else []
        _chunk, data, _end = read_chunk(self._buf, ref.offset, self._size)
        return chunk_messages(data, ref.offset, self._wanted, self._payload)

    def report(self) -> SalvageReport:
        """What was kept and skipped so far."""
        span = self._span
        seconds = 0.0 if span is None else (span[1] - span[0]) / 1e9
        kept_bytes = self._size - sum(s.end - s.start for s in self.skipped)
        return SalvageReport(
            self.kept_chunks,
            self.kept_messages,
            seconds,
            self._size,
            kept_bytes,
            tuple(self.skipped),
        )


def start_order(refs: Iterable[ChunkRef]) -> list[ChunkRef]:
    """Chunks by start time, then by place in the file."""
    return sorted(refs, key=lambda r: (r.start_ns, r.offset))


class _ChunkStart(NamedTuple):
    """A chunk's place in the merge before it is decompressed."""

    log_time_ns: int


def _lazy(
    ref: ChunkRef, load: Callable[[ChunkRef], list[ChunkMessage]]
) -> Iterator[ChunkMessage | _ChunkStart]:
    yield _ChunkStart(ref.start_ns)
    yield from load(ref)


def _overlapping(refs: Sequence[ChunkRef]) -> Iterator[list[ChunkRef]]:
    """Runs of consecutive chunks whose log-time spans overlap (``refs`` in start order)."""
    run: list[ChunkRef] = []
    run_end = 0
    for ref in refs:
        if run and ref.start_ns >= run_end:
            yield run
            run = []
        run_end = ref.end_ns if not run else max(run_end, ref.end_ns)
        run.append(ref)
    if run:
        yield run


def in_log_time_order(
    refs: Sequence[ChunkRef], load: Callable[[ChunkRef], list[ChunkMessage]]
) -> Iterator[ChunkMessage]:
    """Every message of ``refs`` in log-time order; equal times keep chunk order, then the
    order within the chunk. ``refs`` must be in ``start_order``.

    Chunks that do not overlap in time follow one another; only a run of overlapping chunks
    goes through the merge (a lone chunk is the merge's fast path).
    """
    for run in _overlapping(refs):
        if len(run) == 1:
            yield from load(run[0])
            continue
        for item in heapq.merge(*(_lazy(r, load) for r in run), key=log_time_of):
            if type(item) is ChunkMessage:
                yield item
