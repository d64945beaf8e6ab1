"""The recorder's bookkeeping of one device, and the items its threads hand each other.

A ``Stream`` is shared by the threads of a session: its reader moves ``floor_ns`` and counts
what it queues (``pending``) or has to drop (``overflow``), an encoder counts frames it fails
to encode, the writer counts down what it wrote, and the status thread keeps the stream's rate
history and silence. The counters shared across threads change under the stream's ``lock``.

The writer's queue carries (shapes read by ``write_loop``):

- ``(stream, list[Sample])``: one reader's batch, in the order its driver parsed it (each
  sample with its own host receive time, ``Sample.host_time_ns``);
- ``(stream, Encoded)``: one encoded camera frame (the raw ``Frame`` and its PNG/JPEG bytes);
- ``(None, Published)``: a message a consumer beside the file published (an estimate);
- ``END``: the session is ending; nothing follows.

The encoders' queue carries ``(stream, Frame)`` and, once per encoder, ``END``.
"""

from __future__ import annotations

import threading
from collections import deque
from dataclasses import dataclass, field
from typing import Final

from acquisition.drivers.base import AnyDriver, Frame
from schemas.messages import Message


@dataclass(frozen=True)
class Encoded:
    """A camera frame and its encoded image bytes (PNG or JPEG, the session's encoding)."""

    frame: Frame
    data: bytes


@dataclass(frozen=True)
class Published:
    """A message a consumer beside the file asked the recorder to write (``Recorder.publish``),
    at its own log time (host UNIX ns) and sequence number."""

    topic: str
    message: Message
    log_time_ns: int
    sequence: int


END: Final = object()
"""Put on a queue to tell the thread reading it that nothing more comes."""


@dataclass
class Stream:
    """The recorder's view of one device."""

    role: str
    driver: AnyDriver
    silence_s: float
    """Seconds without input after which the stream is reported silent."""
    overflow: int = 0
    """Samples or frames the recorder itself dropped (queue full)."""
    pending: int = 0
    """Samples or frames queued and not yet written (the status's queue depth)."""
    silent_since_ns: int | None = None
    history: deque[tuple[float, int]] = field(default_factory=lambda: deque(maxlen=64))
    """(monotonic s, received) pairs over the last second or so, for the rate."""
    last_dropped: int = 0
    floor_ns: int | None = None
    """Host time (UNIX ns) below which this stream's reader can deliver nothing more: when its
    last finished read began (a driver stamps input when it reads it, or with its kernel
    arrival time, and a read drains what arrived before it began), or the newest stamp that
    read delivered when it stopped with input still waiting (``Driver.backlog``). Read by the
    writer's reorder watermark."""
    lock: threading.Lock = field(default_factory=threading.Lock)

    def add_pending(self, n: int) -> None:
        with self.lock:
            self.pending += n

    def add_overflow(self, n: int) -> None:
        with self.lock:
            self.pending -= n
            self.overflow += n
