"""The recorder's reader threads: one a device, each calling ``driver.read`` in a loop and
handing what it read on, so that neither image encoding nor the disk stalls a device's socket.

A read's samples go to the writer's queue as one batch and its raw frames to the encoders'
queue; the ``received`` subscribers get the whole read as it came. If a queue stays full for
``QUEUE_PUT_S`` the batch is dropped and counted in its stream's ``overflow`` (shown in its
``dropped``) rather than blocking the reader for good.

Work is done in batches, because waking a thread per datagram (and handing the interpreter lock
over each time) costs far more than parsing one: a reader of a socket-buffered device
(``Driver.batch_wait_s`` > 0: Net F/T, dVRK) begins a read at most every ``batch_wait_s`` and
drains whatever gathered meanwhile. After each read the stream's ``floor_ns`` moves to the host
time at which that read began: nothing the reader delivers later can be older (the writer's
reorder watermark). A read that stopped at its driver's batch bound with input still waiting
(``Driver.backlog``: a reader starved for a while) moves it only to the newest stamp it
delivered, since what waits arrived before the read began; and a floor never passes input the
driver holds back (``Driver.held_since_ns``: records awaiting a sequence jump's verdict, which
come out later with their own receive stamps). A driver whose read raises is logged once and
retried; it never ends the other streams.
"""

from __future__ import annotations

import queue
import threading
import time
from collections.abc import Sequence
from typing import Any

from acquisition.clock import HostClock
from acquisition.drivers.base import Frame, Sample
from acquisition.recording.status import EventLog
from acquisition.recording.streams import Stream
from acquisition.reorder import InFlight
from acquisition.subscription import Item, Subscription

#: How long a reader waits for room in a full queue before dropping the batch (s).
QUEUE_PUT_S = 1.0
#: Timeout of each driver read, so readers notice a stop promptly (s).
READ_TIMEOUT_S = 0.1
#: Pause after a failed read before the next try (s).
RETRY_PAUSE_S = 0.2


class Readers:
    """The reader threads of one session, started one by one as each device opens.

    ``inbox`` is the writer's queue and ``images`` the encoders' (item shapes: ``streams``);
    a frame's stamp goes into ``inflight`` before it is queued, so the writer's watermark
    waits for it. ``received``: the subscribers to each read as it came.
    """

    def __init__(
        self,
        clock: HostClock,
        inbox: queue.Queue[Any],
        images: queue.Queue[Any],
        inflight: InFlight,
        events: EventLog,
        received: Sequence[Subscription[Item]],
    ) -> None:
        self._clock = clock
        self._inbox = inbox
        self._images = images
        self._inflight = inflight
        self._events = events
        self._received = received
        self.stopping = threading.Event()
        """Set to stop every reader (they notice within ``READ_TIMEOUT_S``)."""
        self._threads: list[threading.Thread] = []

    def start(self, stream: Stream, floor_ns: int) -> None:
        """Read ``stream``'s (open) device from now on; nothing it delivers is older than
        ``floor_ns`` (host UNIX ns)."""
        stream.floor_ns = floor_ns
        t = threading.Thread(
            target=self._read_loop, args=(stream,), name=f"recorder-reader-{stream.role}"
        )
        t.start()
        self._threads.append(t)

    def stop(self) -> None:
        """Stop every reader and wait for it (idempotent)."""
        self.stopping.set()
        for t in self._threads:
            t.join()

    def _read_loop(self, stream: Stream) -> None:
        driver = stream.driver
        wait_s = driver.batch_wait_s
        failures = 0
        got = False
        next_read_s = 0.0
        while not self.stopping.is_set():
            if got and wait_s > 0:
                # Reads begin every ``wait_s`` at most: the socket gathers a batch meanwhile
                # (one wake-up, not one a datagram), and a reader behind reads on at once.
                pause = next_read_s - time.monotonic()
                if pause > 0:
                    time.sleep(pause)
            began_ns = self._clock.now_ns()
            next_read_s = time.monotonic() + wait_s
            try:
                items = driver.read(READ_TIMEOUT_S)
                failures = 0
            except Exception as exc:  # a driver's failure must not end the other streams
                failures += 1
                if failures == 1:
                    self._events.add(f"{driver.describe()}: read failed: {exc}")
                got = False
                self.stopping.wait(RETRY_PAUSE_S)
                continue
            got = bool(items)
            if items:
                self._hand_over(stream, items)
            stream.floor_ns = self.floor_after(
                stream.floor_ns, began_ns, items, driver.backlog, driver.held_since_ns()
            )

    @staticmethod
    def floor_after(
        floor_ns: int | None,
        began_ns: int,
        items: Sequence[Sample | Frame],
        backlog: bool,
        held_since_ns: int | None,
    ) -> int | None:
        """A stream's floor after a read that began at ``began_ns``: that instant when the read
        drained its input (what comes next arrived after it began), else only the newest stamp
        it delivered (what still waits arrived after that one, not after the read began); and
        never past the oldest input the driver holds back (``held_since_ns``)."""
        floor: int | None
        if not backlog:
            floor = began_ns
        else:
            newest = max((x.host_time_ns for x in items), default=None)
            if newest is None:
                floor = floor_ns
            else:
                floor = newest if floor_ns is None else max(floor_ns, newest)
        if held_since_ns is not None and (floor is None or held_since_ns < floor):
            floor = held_since_ns
        return floor

    def _hand_over(self, stream: Stream, items: list[Sample | Frame]) -> None:
        """One read's items to the ``received`` subscribers, its samples to the writer as one
        batch, its frames to the encoders."""
        for sub in self._received:
            sub.offer(items)
        samples = [x for x in items if isinstance(x, Sample)]
        if samples:
            stream.add_pending(len(samples))
            try:
                self._inbox.put((stream, samples), timeout=QUEUE_PUT_S)
            except queue.Full:
                stream.add_overflow(len(samples))
        for frame in items:
            if isinstance(frame, Frame):
                stream.add_pending(1)
                self._inflight.add(frame.host_time_ns)  # before the floor moves past it
                try:
                    self._images.put((stream, frame), timeout=QUEUE_PUT_S)
                except queue.Full:
                    self._inflight.remove(frame.host_time_ns)
                    stream.add_overflow(1)
