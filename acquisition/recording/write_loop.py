"""The recorder's writer thread: the one owner of the ``SessionWriter``, writing what the
readers, encoders and consumers queued, in log-time order.

It wakes every ``WRITE_PERIOD_S`` and drains its whole queue (one wake-up per ~130 messages
of the nominal rig, not one a message). What it drains waits in a reorder buffer until no
thread can still deliver anything older (``acquisition.reorder``: each reader's floor, the
frames still being encoded), at most the reorder limit; so streaming readers see time move
forward and chunks do not overlap. Log times are host UNIX ns.

The writer closes a chunk every flush span of log or wall time (``SessionWriter.tick``) and
writes a ``RecorderStatus`` on ``/diagnostics`` once a second, queued in order like the rest;
about 4 times a second it checks the streams so silences are noticed promptly. The
``written`` subscribers get each message as it is written. A write error (disk full) is kept,
logged and stops the session; from then on only the pending counts move.
"""

from __future__ import annotations

import queue
import threading
import time
from collections.abc import Callable, Mapping, Sequence
from typing import Any

from acquisition.clock import HostClock
from acquisition.drivers.base import Sample
from acquisition.encoding import ImageEncoding
from acquisition.recording.status import EventLog
from acquisition.recording.streams import END, Encoded, Published, Stream
from acquisition.reorder import InFlight, ReorderBuffer
from acquisition.subscription import Item, Subscription, Written
from schemas import topics
from schemas.messages import FrameInfo, RecorderStatus
from sessions.errors import SessionWriteError
from sessions.writer import SessionWriter

#: How often the writer wakes to drain its queue (s). A wake-up costs the writer some 150 us of
#: CPU besides its messages (its first instructions run cold), so it comes 20 times a second,
#: not 100; the file and the ``written`` subscribers (viewers) see messages up to 50 ms later,
#: the live estimator reads the readers' ``received`` stream and is not held back.
WRITE_PERIOD_S = 0.05
#: How often the writer checks the streams for silences and resumptions (s).
CHECK_PERIOD_S = 0.25
#: How often the writer writes the recorder's status on ``/diagnostics`` (s).
STATUS_PERIOD_S = 1.0

Held = tuple[Stream | None, Any]
"""What the reorder buffer holds: the stream a message came from (None: the recorder's own
status or a published message) and the message (``Sample``, ``Encoded``, ``Published`` or
``RecorderStatus``)."""


class WriteLoop:
    """The writer thread of one session.

    ``inbox``: the queue the readers, encoders and ``Recorder.publish`` fill (shapes:
    ``streams``); ``streams`` and ``inflight`` give the reorder watermark; ``status``: the
    recorder's status now (``Recorder.status``); ``stop``: set when a write fails.
    """

    def __init__(
        self,
        streams: Mapping[str, Stream],
        inbox: queue.Queue[Any],
        inflight: InFlight,
        clock: HostClock,
        events: EventLog,
        *,
        status: Callable[[], RecorderStatus],
        written: Sequence[Subscription[Item]],
        encoding: ImageEncoding,
        reorder_limit_ns: int,
        stop: threading.Event,
    ) -> None:
        self._streams = streams
        self._inbox = inbox
        self._inflight = inflight
        self._clock = clock
        self._events = events
        self._status = status
        self._subs = written
        self._encoding: ImageEncoding = encoding
        self._reorder: ReorderBuffer[Held] = ReorderBuffer(reorder_limit_ns)
        self._stop = stop
        self._late_reported = 0
        self._thread: threading.Thread | None = None
        self.written: dict[str, int] = {}
        """Messages written per topic."""
        self.error: SessionWriteError | None = None
        """The write error that ended the session, if any."""

    def start(self, writer: SessionWriter) -> None:
        """Start the thread, writing through ``writer`` (its header already written)."""
        self._thread = threading.Thread(
            target=self._write_loop, args=(writer,), name="recorder-writer"
        )
        self._thread.start()

    def finish(self) -> None:
        """Tell the thread the session ends (after everything queued so far), and wait for it
        to write all it holds and a last status."""
        self._inbox.put(END)
        if self._thread is not None:
            self._thread.join()

    def _write_loop(self, writer: SessionWriter) -> None:
        next_status = time.monotonic() + STATUS_PERIOD_S
        next_check = time.monotonic() + CHECK_PERIOD_S
        ended = False
        while not ended:
            time.sleep(WRITE_PERIOD_S)
            floor = self._floor_ns()  # before draining: what is queued later lies above it
            ended = self._drain_inbox()
            if ended:
                released = self._reorder.drain()
            else:
                released = self._reorder.release(floor, self._clock.now_ns())
            self._write_released(writer, released)
            if self.error is not None:
                continue
            try:
                writer.tick()
            except SessionWriteError as exc:
                self._fail(exc)
                continue
            if time.monotonic() >= next_check:
                next_check += CHECK_PERIOD_S
                self._status()  # notices silences and resumptions promptly
            if time.monotonic() >= next_status and not ended:
                next_status += STATUS_PERIOD_S
                self._report_late()
                self._reorder.push(self._clock.now_ns(), (None, self._diagnostics()))
        if self.error is None:
            self._report_late()
            try:
                self._write_one(writer, self._clock.now_ns(), self._diagnostics())
            except SessionWriteError as exc:
                self.error = exc

    def _floor_ns(self) -> int | None:
        """The reorder watermark: the oldest log time any reader or encoder may still deliver."""
        floors = [s.floor_ns for s in self._streams.values() if s.floor_ns is not None]
        oldest = self._inflight.oldest()
        if oldest is not None:
            floors.append(oldest)
        return min(floors) if floors else None

    def _drain_inbox(self) -> bool:
        """Move everything queued for the writer into the reorder buffer; True at the end."""
        held = self._reorder
        ended = False
        while True:
            try:
                item = self._inbox.get_nowait()
            except queue.Empty:
                return ended
            if item is END:
                ended = True
                continue
            stream, payload = item
            if isinstance(payload, Published):
                held.push(payload.log_time_ns, (None, payload))
            elif isinstance(payload, Encoded):
                t = payload.frame.host_time_ns
                self._inflight.remove(t)  # now held here, under the watermark's care
                held.push(t, (stream, payload))
            else:
                held.extend([(sample.host_time_ns, (stream, sample)) for sample in payload])

    def _fail(self, exc: SessionWriteError) -> None:
        if self.error is None:
            self.error = exc
            self._events.add(f"write failed, stopping: {exc}")
            self._stop.set()

    def _report_late(self) -> None:
        late = self._reorder.late
        if late > self._late_reported:
            self._events.add(
                f"{late - self._late_reported} messages came more than "
                f"{self._reorder.limit_ns / 1e9:g} s late and were written out of log-time order"
            )
            self._late_reported = late

    def _diagnostics(self) -> RecorderStatus:
        """The status now, its warnings followed by the events since the last one written."""
        status = self._status()
        new = self._events.take_new()
        return status.model_copy(update={"warnings": [*status.warnings, *new]})

    def _count(self, topic: str) -> None:
        self.written[topic] = self.written.get(topic, 0) + 1

    def _offer(self, batch: list[Item]) -> None:
        for sub in self._subs:
            sub.offer(batch)

    def _write_released(self, writer: SessionWriter, released: list[tuple[int, Held]]) -> None:
        """Write what the reorder buffer released, in its (log-time) order; after a write
        error only the pending counts move. Device samples, nearly all of it, take a short
        path: no dispatch on the payload's type, counted per topic once per call."""
        done: dict[str, int] = {}
        topics_done: dict[str, int] = {}
        write, subs = writer.write, self._subs
        for log_ns, (stream, payload) in released:
            if stream is not None:
                done[stream.role] = done.get(stream.role, 0) + 1
            if self.error is not None:
                continue
            try:
                if type(payload) is Sample:
                    topic = payload.topic
                    write(topic, payload.message, log_ns, payload.sequence)
                    topics_done[topic] = topics_done.get(topic, 0) + 1
                    if subs:
                        self._offer([payload])
                else:
                    self._write_one(writer, log_ns, payload)
            except SessionWriteError as exc:
                self._fail(exc)
        written = self.written
        for topic, n in topics_done.items():
            written[topic] = written.get(topic, 0) + n
        for role, n in done.items():
            self._streams[role].add_pending(-n)

    def _write_one(self, writer: SessionWriter, log_ns: int, payload: Any) -> None:
        if isinstance(payload, Sample):
            writer.write(payload.topic, payload.message, log_ns, payload.sequence)
            self._count(payload.topic)
            if self._subs:
                self._offer([payload])
        elif isinstance(payload, Encoded):
            self._write_image(writer, log_ns, payload)
        elif isinstance(payload, Published):
            writer.write(payload.topic, payload.message, log_ns, payload.sequence)
            self._count(payload.topic)
            if self._subs:
                self._offer([Written(payload.topic, log_ns, message=payload.message)])
        else:  # the recorder's own status, queued in order like the rest
            writer.write(topics.DIAGNOSTICS, payload, log_ns)
            self._count(topics.DIAGNOSTICS)
            if self._subs:
                self._offer([Written(topics.DIAGNOSTICS, log_ns, message=payload)])

    def _write_image(self, writer: SessionWriter, log_ns: int, payload: Encoded) -> None:
        """A camera frame: its image, then its ``FrameInfo``, both at the frame's log time."""
        f = payload.frame
        writer.write_image(
            topics.CAMERA_IMAGE, payload.data, self._encoding, log_ns, sequence=f.frame_index
        )
        height, width = f.image.shape[:2]
        info = FrameInfo(
            frame_index=f.frame_index,
            device_time_s=f.device_time_s,
            width=width,
            height=height,
            encoding=self._encoding,
            dropped_before=f.dropped_before,
        )
        writer.write(topics.CAMERA_FRAME_INFO, info, log_ns, f.frame_index)
        self._count(topics.CAMERA_IMAGE)
        self._count(topics.CAMERA_FRAME_INFO)
        if self._subs:
            image = Written(
                topics.CAMERA_IMAGE,
                log_ns,
                image=payload.data,
                image_format=self._encoding,
                sequence=f.frame_index,
            )
            meta = Written(topics.CAMERA_FRAME_INFO, log_ns, message=info)
            self._offer([image, meta])
