"""A bounded, drop-oldest tap on the recorder's streams, for consumers beside the session file
(the live estimator, the Foxglove server).

The recorder's threads ``offer`` whole batches (a list per driver read, per written item): one
deque append under a lock, never a wait, so a slow or stalled consumer cannot slow recording.
When the consumer falls ``max_batches`` behind, the oldest batches go (counted in
``dropped_batches`` and ``dropped_items``); the session file loses nothing. Consumers ``take``
every batch waiting, oldest first, and iterate the items of each: a batch is a sequence, so
the recorder may hand over whatever batches its queues carry.
"""

from __future__ import annotations

import threading
from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Generic, Literal, TypeVar

from acquisition.drivers.base import Frame, Sample
from schemas.messages import Message

T = TypeVar("T")

#: Where a subscription taps the recorder: as read from the devices (samples and raw frames,
#: before any queue), or as written to the session file (encoded images, diagnostics and
#: published messages too).
Tap = Literal["received", "written"]


@dataclass(frozen=True)
class Written:
    """One message the recorder wrote that is not a device sample: an encoded camera image
    (``image`` bytes in ``image_format``, protobuf ``foxglove.CompressedImage`` in the file),
    or a JSON message (diagnostics, a published estimate)."""

    topic: str
    log_time_ns: int
    message: Message | None = None
    image: bytes | None = None
    image_format: str = ""
    sequence: int = 0


#: What a ``received`` batch holds; a ``written`` batch holds ``Sample`` and ``Written``.
Item = Sample | Frame | Written


class Subscription(Generic[T]):
    """Batches of items, at most ``max_batches`` waiting; the oldest dropped past that."""

    def __init__(self, tap: Tap, max_batches: int = 4096) -> None:
        if max_batches < 1:
            raise ValueError(f"subscription: max_batches {max_batches} must be >= 1")
        self.tap: Tap = tap
        self._batches: deque[Sequence[T]] = deque()
        self._max = max_batches
        self._cond = threading.Condition()
        self._closed = False
        self.offered_batches = 0
        self.dropped_batches = 0
        self.dropped_items = 0

    def offer(self, batch: Sequence[T]) -> None:
        """Add a batch (recorder threads); drops the oldest when full. Never blocks long."""
        with self._cond:
            if self._closed:
                return
            self.offered_batches += 1
            if len(self._batches) >= self._max:
                old = self._batches.popleft()
                self.dropped_batches += 1
                self.dropped_items += len(old)
            self._batches.append(batch)
            self._cond.notify()

    def take(self, timeout_s: float | None = None) -> list[Sequence[T]]:
        """Every batch waiting, oldest first; waits up to ``timeout_s`` for one (empty list
        on timeout or once closed and drained)."""
        with self._cond:
            if not self._batches and not self._closed:
                self._cond.wait(timeout_s)
            out = list(self._batches)
            self._batches.clear()
            return out

    def close(self) -> None:
        """No more batches; wakes a waiting ``take``."""
        with self._cond:
            self._closed = True
            self._cond.notify_all()

    @property
    def closed(self) -> bool:
        """Whether the recorder has stopped offering."""
        return self._closed
