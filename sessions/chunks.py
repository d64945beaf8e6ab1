"""Reading a file's chunks for their messages, and putting those messages in log-time order.

``ChunkLoader`` decompresses the chunk a ``ChunkRef`` points at (an uncompressed one is read in
place) and returns its messages sorted by log time; a damaged chunk is reported (the byte range,
messages and log-time span it held, with what was kept so far) and skipped, and loading goes on
with the next. A ``ChunkMemo`` shared by the loaders of one reader keeps what a first read learnt
of each whole chunk, so that later reads of the same file check no CRC twice, skip chunks without
a wanted channel, and take the messages a first read left without their bytes (camera frames,
after a read of the timing) straight from where they lie, without walking the chunk again.
``in_log_time_order`` merges the chunks with ``heapq.merge``: each chunk enters the merge as a
marker at its start time and is decompressed only when the merge reaches that time, so at most
the chunks that overlap in time are held at once, and a message is released once no later chunk
can hold an earlier one.
"""

from __future__ import annotations

import heapq
from collections.abc import Callable, Iterable, Iterator, Sequence
from dataclasses import dataclass, field
from typing import NamedTuple

from sessions.index import ChunkRef
from sessions.records import (
    Buffer,
    ChunkMessage,
    LeftOut,
    RecordDamageError,
    chunk_messages,
    load_chunk,
    log_time_of,
    message_at,
    record_at,
)
from sessions.salvage import SalvageReport, Skipped

OnDamage = Callable[[RecordDamageError, SalvageReport], None]
"""Called at each damaged chunk with the damage and the report so far (its last skipped range
is this chunk)."""


@dataclass(frozen=True)
class _Known:
    """A chunk that loaded whole once: the channels its messages are on and, where it is
    uncompressed (its records in the file itself), the messages that read left without their
    bytes, in log-time order, on channels ``left_out_channels`` (every message of those)."""

    channels: frozenset[int]
    left_out: tuple[LeftOut, ...] = ()
    left_out_channels: frozenset[int] = frozenset()


@dataclass
class ChunkMemo:
    """What the reads of one file learnt of its chunks, by chunk offset: each chunk that
    decompressed to its size and passed its CRC (a damaged chunk is not kept: every read checks
    it, and reports it, again). The file must not change while the memo is in use (the reader
    holds it open read-only; curation checks its hash)."""

    known: dict[int, _Known] = field(default_factory=dict)


class ChunkLoader:
    """Loads chunks of one file (``buf``, ``size`` bytes) in the order they are asked for.

    ``wanted``: channels to keep (None: all); ``payload``: channels whose bytes are kept (None:
    all; others get ``b""``); ``memo``: what earlier loads of the file learnt (see ``ChunkMemo``),
    added to by this one.
    """

    def __init__(
        self,
        buf: Buffer,
        size: int,
        on_damage: OnDamage,
        wanted: set[int] | None = None,
        payload: set[int] | None = None,
        memo: ChunkMemo | None = None,
    ) -> None:
        self._buf = buf
        self._size = size
        self._on_damage = on_damage
        self._wanted = wanted
        self._payload = payload
        self._memo = memo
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
        wanted = self._wanted
        if ref.loose:
            _op, body, end = record_at(self._buf, ref.offset, self._size)
            msg = message_at(self._buf, body, end, ref.offset)
            return [msg] if wanted is None or msg.channel_id in wanted else []
        known = None if self._memo is None else self._memo.known.get(ref.offset)
        if known is None:
            return self._first_load(ref)
        if wanted is not None:
            present = known.channels & wanted
            if not present:
                return []
            if present <= known.left_out_channels:
                return self._from_left_out(known, wanted)
        _chunk, rec, _end = load_chunk(self._buf, ref.offset, self._size, verify=False)
        return chunk_messages(
            rec.buf, ref.offset, wanted, self._payload, start=rec.start, stop=rec.stop
        )

    def _first_load(self, ref: ChunkRef) -> list[ChunkMessage]:
        _chunk, rec, _end = load_chunk(self._buf, ref.offset, self._size)
        if self._memo is None:
            return chunk_messages(
                rec.buf, ref.offset, self._wanted, self._payload, start=rec.start, stop=rec.stop
            )
        channels: set[int] = set()
        in_place = rec.buf is self._buf
        left_out: list[LeftOut] | None = [] if in_place and self._payload is not None else None
        msgs = chunk_messages(
            rec.buf,
            ref.offset,
            self._wanted,
            self._payload,
            start=rec.start,
            stop=rec.stop,
            channels=channels,
            left_out=left_out,
        )
        known = _Known(frozenset(channels))
        if left_out is not None and self._payload is not None:
            kept = channels if self._wanted is None else channels & self._wanted
            left_out.sort(key=log_time_of)  # stable, as the messages were sorted
            known = _Known(known.channels, tuple(left_out), frozenset(kept - self._payload))
        self._memo.known[ref.offset] = known
        return msgs

    def _from_left_out(self, known: _Known, wanted: set[int]) -> list[ChunkMessage]:
        buf = self._buf
        payload = self._payload
        new = tuple.__new__
        return [
            new(
                ChunkMessage,
                (
                    m.log_time_ns,
                    m.channel_id,
                    m.sequence,
                    m.publish_time_ns,
                    buf[m.start : m.stop] if payload is None or m.channel_id in payload else b"",
                ),
            )
            for m in known.left_out
            if m.channel_id in wanted
        ]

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
