"""The live recorder: every device of a rig into one session file (contract 1).

``record_session`` records one clip from a rig configuration; ``Recorder`` is the session it
runs (start, run until stopped, finish), built from the parts in ``acquisition.recording``:

- one reader thread a device (``recording.readers``), started the moment that device is open,
  so nothing waits in a socket while the rest of the rig opens and then arrives with late log
  times;
- a small pool of image encoders (``recording.encoders``), running a little nicer than the
  rest, so a machine short of CPU loses camera frames (counted) before force or robot-state
  samples;
- one writer thread that owns the ``SessionWriter`` (``recording.write_loop``) and writes in
  log-time order.

Readers hand batches of samples to one bounded writer queue and raw frames to a bounded encoder
queue (``recording.streams``), so neither the PNG encoding nor the disk stalls a device's
socket; a batch that finds a queue full for long is dropped and counted in its stream's
``dropped``. The status (``recording.status``) is shown live and on ``/diagnostics``.

A chunk is closed every ``FLUSH_SPAN_S`` of log or wall time and a message waits at most
``REORDER_LIMIT_S`` for an older one, so a SIGKILLed recorder loses at most about their sum
(``acq recover`` makes the ``.partial`` file a session).

Consumers beside the file (the live estimator, the Foxglove server) ``subscribe`` to the
samples as received or to the messages as written (``acquisition.subscription``: bounded,
drop-oldest, never blocking a recorder thread), ``publish`` messages of their own into the
session (an estimate: written like a sample, dropped and counted if the writer queue is full),
and add their counters to ``/diagnostics`` (``set_estimator_status``).

A device that falls silent is reported (a warning, its ``silent_s``) while the others go on; it
is written again as soon as it sends. A device that does not answer when the session starts
stops the session before any file is made, naming the device and address. A write error (disk
full) ends the session with ``SessionWriteError``; chunks already flushed stay readable.
SIGTERM and Ctrl-C end it cleanly (``recording.signals``).
"""

from __future__ import annotations

import queue
import threading
import time
from collections.abc import Callable, Mapping, Sequence
from contextlib import AbstractContextManager, ExitStack, nullcontext, suppress
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from acquisition.clock import HostClock
from acquisition.drivers.base import AnyDriver
from acquisition.encoding import ImageEncoding
from acquisition.errors import AcquisitionError
from acquisition.recording.encoders import Encoders
from acquisition.recording.readers import Readers
from acquisition.recording.session_setup import (
    default_geometry,
    device_latencies,
    ensure_no_session,
    make_drivers,
    media_type,
    session_path,
)
from acquisition.recording.signals import stop_on_signals
from acquisition.recording.status import EventLog, StreamMonitor
from acquisition.recording.streams import Published, Stream
from acquisition.recording.write_loop import WriteLoop
from acquisition.reorder import InFlight
from acquisition.subscription import Item, Subscription, Tap
from schemas import topics
from schemas.conditions import ClipName
from schemas.messages import EstimatorStatus, Message, RecorderStatus, StreamStatus
from schemas.rig import RigConfig
from schemas.session import RigGeometry, SessionInfo, SimulationTruth
from schemas.version import software_version
from sessions.errors import SessionWriteError
from sessions.writer import SessionWriter

#: Seconds of log (or wall) time per chunk: half the one-second loss budget, so a loaded
#: machine's queueing delay still fits in it.
FLUSH_SPAN_S = 0.5
#: Longest a message waits in the reorder buffer for an older one still being encoded or read
#: (s): well above the encoders' latency (15-40 ms a 960×540 frame), within the loss budget.
REORDER_LIMIT_S = 0.5


@dataclass
class RecordingResult:
    """What a finished recording did."""

    path: Path
    elapsed_s: float
    written: dict[str, int]
    """Messages written per topic."""
    streams: list[StreamStatus]
    events: list[str]
    """Silences, resumptions, drops and errors, in order, with their elapsed time."""


class Recorder:
    """One session: start, run until stopped, finish. ``record_session`` wraps it.

    ``drivers`` are the rig's devices by role, constructed (not yet opened) on ``clock``.
    """

    def __init__(
        self,
        path: Path,
        info: SessionInfo,
        drivers: Mapping[str, AnyDriver],
        clock: HostClock,
        *,
        encoding: ImageEncoding = "png",
        png_level: int = 1,
        jpeg_quality: int = 95,
        queue_size: int = 4096,
        image_queue_size: int = 64,
        encoder_threads: int = 2,
        attachments: Mapping[str, bytes] | None = None,
        simulation_truth: SimulationTruth | None = None,
        flush_span_s: float = FLUSH_SPAN_S,
        reorder_limit_s: float | None = None,
        writer_factory: Callable[[Path, SessionInfo, float], SessionWriter] | None = None,
        stop: threading.Event | None = None,
    ) -> None:
        self.path = Path(path)
        self.info = info
        self.clock = clock
        self.encoding: ImageEncoding = encoding
        self.png_level = png_level
        self.jpeg_quality = jpeg_quality
        self.encoder_threads = encoder_threads
        self.attachments = dict(attachments or {})
        self.simulation_truth = simulation_truth
        self.flush_span_s = flush_span_s
        self._writer_factory = writer_factory or (
            lambda p, i, span: SessionWriter(p, i, chunk_span_s=span)
        )
        self.streams = {
            role: Stream(role, drv, drv.settings.silence_timeout_s) for role, drv in drivers.items()
        }
        self._inbox: queue.Queue[Any] = queue.Queue(maxsize=queue_size)
        """Reader batches, encoded frames and published messages for the writer (shapes:
        ``recording.streams``)."""
        images: queue.Queue[Any] = queue.Queue(maxsize=image_queue_size)
        inflight = InFlight()
        self._stop = stop or threading.Event()
        """Set to end the session (duration, signal, Ctrl-C, or a write error)."""
        self._subs: dict[Tap, list[Subscription[Item]]] = {"received": [], "written": []}
        self._events = EventLog(self.elapsed_s)
        self._readers = Readers(
            clock, self._inbox, images, inflight, self._events, self._subs["received"]
        )
        self._encoders = Encoders(
            encoder_threads,
            images,
            self._inbox,
            inflight,
            self._events,
            encoding=encoding,
            png_level=png_level,
            jpeg_quality=jpeg_quality,
        )
        self._monitor = StreamMonitor(self.streams, clock, self._events, self._readers.stopping)
        limit_s = REORDER_LIMIT_S if reorder_limit_s is None else reorder_limit_s
        self._write_loop = WriteLoop(
            self.streams,
            self._inbox,
            inflight,
            clock,
            self._events,
            status=self.status,
            written=self._subs["written"],
            encoding=encoding,
            reorder_limit_ns=int(limit_s * 1e9),
            stop=self._stop,
        )
        self._writer: SessionWriter | None = None
        self._start_s = 0.0
        self._stopped_s: float | None = None
        self._before_end: list[Callable[[], None]] = []
        self._estimator_status: Callable[[], EstimatorStatus | None] | None = None
        self.published_dropped = 0
        """Published messages dropped because the writer queue was full."""

    # -- consumers beside the file ---------------------------------------------------------------
    def subscribe(self, tap: Tap, max_batches: int = 4096) -> Subscription[Item]:
        """A bounded drop-oldest tap: ``received`` gets each driver read's batch (``Sample`` and
        raw ``Frame``) as the reader hands it on; ``written`` gets what the writer wrote
        (``Sample`` batches, then ``Written`` images, diagnostics and published messages).
        Subscribe before ``start``; the subscriptions close when the session finishes."""
        sub: Subscription[Item] = Subscription(tap, max_batches)
        self._subs[tap].append(sub)
        return sub

    def publish(self, topic: str, message: Message, log_time_ns: int, sequence: int = 0) -> bool:
        """Queue ``message`` for the session file on ``topic`` (any thread, never blocks);
        False (and counted in ``published_dropped``) when the writer queue is full."""
        try:
            self._inbox.put_nowait((None, Published(topic, message, log_time_ns, sequence)))
        except queue.Full:
            self.published_dropped += 1
            return False
        return True

    def before_end(self, hook: Callable[[], None]) -> None:
        """Call ``hook`` in ``finish`` once the readers have stopped and before the writer's
        last message, so a consumer's final ``publish`` still reaches the file."""
        self._before_end.append(hook)

    def set_estimator_status(self, source: Callable[[], EstimatorStatus | None]) -> None:
        """Where ``status()`` (and so ``/diagnostics``) takes the live estimator's counters."""
        self._estimator_status = source

    # -- public --------------------------------------------------------------------------------
    @property
    def stop_event(self) -> threading.Event:
        """Set it (from any thread or a signal handler) to end the session cleanly."""
        return self._stop

    @property
    def write_error(self) -> SessionWriteError | None:
        """The write error that ended the session, if any."""
        return self._write_loop.error

    def start(self) -> None:
        """Open every device (refusing to start if one does not answer), create the session
        file and start the threads.

        Each device's reader starts as soon as that device is open, so what a device sends
        while the others open and the file's header is written is stamped when it arrives
        (and waits in the writer's queue), not read from a socket's backlog later with late
        log times."""
        ensure_no_session(self.path)
        try:
            self._encoders.start()
            for stream in self.streams.values():
                before_open_ns = self.clock.now_ns()  # kernel stamps may go back to the open
                stream.driver.open()
                self._readers.start(stream, before_open_ns)
            devices = {role: s.driver.device_info() for role, s in self.streams.items()}
            info = self.info.model_copy(update={"devices": devices})
            self.info = info
            self._writer = self._writer_factory(self.path, info, self.flush_span_s)
        except BaseException:
            self._stop_devices()
            raise
        writer = self._writer
        try:
            for name, data in self.attachments.items():
                writer.add_attachment(name, data, media_type(name))
            for stream in self.streams.values():
                for name, data in stream.driver.attachments().items():
                    writer.add_attachment(name, data, media_type(name))
            if self.simulation_truth is not None:
                writer.add_simulation_truth(self.simulation_truth)
            writer.flush()
        except (OSError, SessionWriteError) as exc:
            self._abort_start()
            raise SessionWriteError(
                f"{writer.partial}: writing the session header failed: {exc}"
            ) from exc
        self._start_s = time.monotonic()
        self._monitor.begin()
        self._write_loop.start(writer)

    def _stop_devices(self) -> None:
        """Stop the readers, close every device (idempotent) and end the encoders."""
        self._readers.stop()
        for stream in self.streams.values():
            stream.driver.close()
        self._encoders.stop()

    def _abort_start(self) -> None:
        self._stop_devices()
        if self._writer is not None:
            with suppress(SessionWriteError):
                self._writer.close()

    def elapsed_s(self) -> float:
        """Seconds since the threads started (until the session was told to stop)."""
        if not self._start_s:
            return 0.0
        end = self._stopped_s if self._stopped_s is not None else time.monotonic()
        return end - self._start_s

    def run(
        self, duration_s: float | None = None, on_tick: Callable[[], None] | None = None
    ) -> None:
        """Wait until ``duration_s`` passes or ``stop_event`` is set; ``on_tick`` 4 times a
        second (the live display)."""
        while not self._stop.is_set():
            if duration_s is not None and self.elapsed_s() >= duration_s:
                break
            wait = 0.25
            if duration_s is not None:
                wait = max(min(wait, duration_s - self.elapsed_s()), 0.0)
            self._stop.wait(wait)
            if on_tick is not None:
                on_tick()

    def finish(self) -> RecordingResult:
        """Stop the threads, close the devices and finish the file (rename from ``.partial``).

        Raises ``SessionWriteError`` if writing failed during the session; the flushed part of
        the file stays under the ``.partial`` name for ``acq recover``.
        """
        self._stop.set()
        if self._stopped_s is None:
            self._stopped_s = time.monotonic()
        self._stop_devices()
        for hook in self._before_end:
            hook()
        self._write_loop.finish()
        for subs in self._subs.values():
            for sub in subs:
                sub.close()
        writer = self._writer
        elapsed = self.elapsed_s()
        status = self.status()
        if writer is None:
            raise AcquisitionError(f"{self.path}: the session was never started")
        error = self._write_loop.error
        if error is not None:
            with suppress(SessionWriteError):
                writer.close()
            raise SessionWriteError(
                f"{error} — the session stopped after {elapsed:.1f} s; every chunk "
                f"flushed before the error is in {writer.partial} (free space, then run "
                f"`acq recover {writer.partial}`)"
            ) from error
        final = writer.finish()
        return RecordingResult(
            path=final,
            elapsed_s=elapsed,
            written=dict(self._write_loop.written),
            streams=status.streams,
            events=self._events.all(),
        )

    def status(self) -> RecorderStatus:
        """The session's counters now (thread-safe; also what ``/diagnostics`` carries)."""
        rows, warnings = self._monitor.check()
        writer = self._writer
        estimator = self._estimator_status() if self._estimator_status is not None else None
        return RecorderStatus(
            elapsed_s=self.elapsed_s(),
            file_size_bytes=writer.bytes_written if writer is not None else 0,
            streams=rows,
            warnings=warnings,
            estimator=estimator,
        )

    @property
    def events(self) -> list[str]:
        """Silences, resumptions and errors so far."""
        return self._events.all()


def record_session(
    rig: RigConfig,
    *,
    clip: ClipName,
    out_dir: Path,
    duration_s: float | None = None,
    operator: str = "",
    notes: str = "",
    rig_toml: bytes = b"",
    geometry: RigGeometry | None = None,
    simulated: bool = False,
    simulation_truth: SimulationTruth | None = None,
    encoding: ImageEncoding | None = None,
    drivers: Mapping[str, AnyDriver] | None = None,
    clock: HostClock | None = None,
    on_tick: Callable[[Recorder], None] | None = None,
    stop: threading.Event | None = None,
    handle_signals: bool = True,
    writer_factory: Callable[[Path, SessionInfo, float], SessionWriter] | None = None,
    extra_streams: Mapping[str, AnyDriver] | None = None,
    attach: Sequence[Callable[[Recorder], AbstractContextManager[object]]] = (),
) -> RecordingResult:
    """Record one session of ``clip`` into ``out_dir/CLIP.mcap`` until ``duration_s`` passes,
    ``stop`` is set, SIGTERM or Ctrl-C.

    ``geometry`` defaults to the rig configuration's ``[geometry]``, else to
    ``default_geometry(rig)`` (a placeholder for a real rig).
    ``on_tick`` is called about 4 times a second with the recorder (for a live display).
    ``extra_streams`` are recorded beside the rig's devices (a simulated rig's contact truth).
    ``attach``: consumers beside the file (live estimator, Foxglove server), each a context
    entered with the recorder before it starts (subscribe there) and left after it finished.
    """
    clock = clock or HostClock()
    path = session_path(out_dir, clip)
    ensure_no_session(path)
    if rig.psm.tool is None:  # the body Jacobian needs the mounted tool's kinematic model
        psm = rig.psm.model_copy(update={"tool": clip.tool.value})
        rig = rig.model_copy(update={"psm": psm})
    if drivers is None:
        drivers = make_drivers(rig, clock)
    if extra_streams:
        drivers = {**drivers, **extra_streams}
    info = SessionInfo(
        clip=clip,
        operator=operator,
        notes=notes,
        start_time_ns=clock.start_ns,
        rig=geometry or rig.geometry or default_geometry(rig),
        software_version=software_version(),
        simulated=simulated,
        latency_s=device_latencies(rig, simulation_truth),
    )
    attachments = {topics.RIG_CONFIG_ATTACHMENT: rig_toml} if rig_toml else {}
    chosen: ImageEncoding = encoding or rig.camera.encoding
    recorder = Recorder(
        path,
        info,
        drivers,
        clock,
        encoding=chosen,
        png_level=rig.camera.png_level,
        jpeg_quality=rig.camera.jpeg_quality,
        queue_size=rig.recorder.queue_size,
        image_queue_size=rig.recorder.image_queue_size,
        encoder_threads=rig.recorder.encoder_threads,
        attachments=attachments,
        simulation_truth=simulation_truth,
        flush_span_s=min(FLUSH_SPAN_S, rig.recorder.chunk_seconds),
        writer_factory=writer_factory,
        stop=stop,
    )
    with ExitStack() as consumers:
        for consumer in attach:
            consumers.enter_context(consumer(recorder))
        return _record(recorder, duration_s, on_tick, handle_signals)


def _record(
    recorder: Recorder,
    duration_s: float | None,
    on_tick: Callable[[Recorder], None] | None,
    handle_signals: bool,
) -> RecordingResult:
    recorder.start()
    tick = (lambda: on_tick(recorder)) if on_tick is not None else None
    signals = stop_on_signals(recorder.stop_event) if handle_signals else nullcontext()
    with signals:
        try:
            with suppress(KeyboardInterrupt):
                recorder.run(duration_s, tick)
        except BaseException:
            with suppress(AcquisitionError):
                recorder.finish()  # stop the threads and devices; keep the .partial file
            raise
        return recorder.finish()
