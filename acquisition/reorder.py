"""Log-time ordering of the recorder's output: a reorder buffer released by a watermark.

Messages reach the recorder's writer out of log-time order: a camera frame is stamped when it
arrives but written only after an encoder has turned it into PNG (tens of ms later), and each
reader hands over its samples in batches. The writer therefore holds what it drains in a
``ReorderBuffer`` (a heap by log time) and writes only messages older than a *watermark*: the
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

import heapq
import threading
from collections import Counter
from typing import Generic, TypeVar

T = TypeVar("T")


class ReorderBuffer(Generic[T]):
    """Items by log time (UNIX ns), released in order once below a watermark."""

    def __init__(self, limit_ns: int) -> None:
        self.limit_ns = limit_ns
        """Longest an item is held for a slower producer (ns)."""
        self._heap: list[tuple[int, int, T]] = []
        self._n = 0
        self.last_released_ns: int | None = None
        self.late = 0
        """Items pushed below the log time already released (written out of order)."""

    def __len__(self) -> int:
        return len(self._heap)

    def push(self, log_time_ns: int, item: T) -> None:
        """Hold ``item`` until the watermark passes ``log_time_ns``."""
        if self.last_released_ns is not None and log_time_ns < self.last_released_ns:
            self.late += 1
        heapq.heappush(self._heap, (log_time_ns, self._n, item))
        self._n += 1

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
        heap = self._heap
        out: list[tuple[int, T]] = []
        while heap and (watermark is None or heap[0][0] < watermark):
            t, _, item = heapq.heappop(heap)
            out.append((t, item))
        if out:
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
