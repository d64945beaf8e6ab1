"""Log-time ordering of the recorder's output: a reorder buffer released by a watermark.

Messages reach the recorder's writer out of log-time order: a camera frame is stamped when it
arrives but written only after an encoder has turned it into PNG (tens of ms later), and each
reader hands over its samples in batches. The writer therefore holds what it drains in a
``ReorderBuffer`` (sorted by log time) and writes only messages older than a *watermark*: the
oldest log time that may still come. Every producer keeps a floor under what it can still
deliver (a reader: the host time at which its current read began, since every sample it parses
is stamped later; a frame still being encoded: its own stamp, in ``InFlight``), and the
watermark is the lowest of those floors, read *before* the writer drains its queue.

So messages leave in log-time order with the least holding the encoders' latency allows. The
hold is capped at ``limit_ns`` (``REORDER_LIMIT_S`` in the recorder): a starved encoder must
not hold the file back past the recorder's loss budget. A message that comes in below what
was already written (past the cap, or a device record held by a sequence check) is still
written, at once, and counted in ``late``.
"""

from __future__ import annotations

import threading
from bisect import bisect_left
from collections import Counter
from collections.abc import Iterable
from operator import itemgetter
from typing import Generic, TypeVar

T = TypeVar("T")

_LOG_TIME = itemgetter(0)


class ReorderBuffer(Generic[T]):
    """Items by log time (UNIX ns), released in order once below a watermark.

    Held as one list of ``(log_time_ns, item)``, sorted again (stably: equal times leave in the
    order they came) only when a release follows new items. The items come in a few runs
    already in order (each reader's batch), which the sort merges in C; a heap would cost two
    Python-level calls an item instead."""

    def __init__(self, limit_ns: int) -> None:
        self.limit_ns = limit_ns
        """Longest an item is held for a slower producer (ns)."""
        self._held: list[tuple[int, T]] = []
        self._sorted = True
        self.last_released_ns: int | None = None
        self.late = 0
        """Items pushed below the log time already released (written out of order)."""

    def __len__(self) -> int:
        return len(self._held)

    def push(self, log_time_ns: int, item: T) -> None:
        """Hold ``item`` until the watermark passes ``log_time_ns``."""
        if self.last_released_ns is not None and log_time_ns < self.last_released_ns:
            self.late += 1
        self._held.append((log_time_ns, item))
        self._sorted = False

    def extend(self, items: Iterable[tuple[int, T]]) -> None:
        """``push`` each ``(log_time_ns, item)`` of ``items``, in their order."""
        held = self._held
        first = len(held)
        held.extend(items)
        if len(held) == first:
            return
        self._sorted = False
        last = self.last_released_ns
        if last is not None and min(held[first:], key=_LOG_TIME)[0] < last:
            self.late += sum(1 for t, _ in held[first:] if t < last)

    def release(self, floor_ns: int | None, now_ns: int) -> list[tuple[int, T]]:
        """Items older than the watermark, oldest first: ``floor_ns`` (the lowest log time any
        producer may still deliver; ``None``: no producer holds anything back) raised to
        ``now_ns - limit_ns`` at least."""
        watermark = now_ns - self.limit_ns
        if floor_ns is None:
            watermark = now_ns
        elif floor_ns > watermark:
            watermark = floor_ns
        return self._pop_below(watermark)

    def drain(self) -> list[tuple[int, T]]:
        """Everything held, oldest first (the session is ending)."""
        return self._pop_below(None)

    def _pop_below(self, watermark: int | None) -> list[tuple[int, T]]:
        held = self._held
        if not held:
            return []
        if not self._sorted:
            held.sort(key=_LOG_TIME)
            self._sorted = True
        if watermark is None:
            out, self._held = held, []
        else:
            n = bisect_left(held, watermark, key=_LOG_TIME)
            if not n:
                return []
            out = held[:n]
            del held[:n]
        last = out[-1][0]
        if self.last_released_ns is None or last > self.last_released_ns:
            self.last_released_ns = last
        return out


class InFlight:
    """Log times of frames handed to the encoders and not yet back (a thread-safe multiset)."""

    def __init__(self) -> None:
        self._times: Counter[int] = Counter()
        self._lock = threading.Lock()

    def add(self, log_time_ns: int) -> None:
        """A frame stamped ``log_time_ns`` went to the encoders."""
        with self._lock:
            self._times[log_time_ns] += 1

    def remove(self, log_time_ns: int) -> None:
        """That frame came back encoded, or was dropped."""
        with self._lock:
            left = self._times[log_time_ns] - 1
            if left > 0:
                self._times[log_time_ns] = left
            else:
                del self._times[log_time_ns]

    def oldest(self) -> int | None:
        """The oldest log time still being encoded, or None."""
        with self._lock:
            return min(self._times) if self._times else None
