"""The live recorder: every device of a rig into one session file (contract 1).

Threads: one reader per device (``driver.read`` in a loop), a small pool of image encoders, and
one writer that owns the ``SessionWriter``. Readers hand batches of samples to one bounded
writer queue and raw frames to a bounded encoder queue, so neither the PNG encoding (about a
core at 30 Hz, 960×540) nor the disk stall a device's socket; cv2 releases the GIL while
encoding, so the encoders run beside the readers. If a queue stays full for ``QUEUE_PUT_S`` the
batch is counted as dropped by the recorder (shown in its stream's ``dropped``) rather than
blocking the reader for good. The encoders run a little nicer than the readers and the writer,
so a machine short of CPU loses camera frames (counted) before force or robot-state samples.

Work is done in batches, because waking a thread per datagram (and handing the GIL over each
time) cost far more than parsing and writing: a reader of a socket-buffered device
(``Driver.batch_wait_s`` > 0: Net F/T, dVRK) sleeps that long after each read and then drains
whatever gathered, and the writer wakes every ``WRITE_PERIOD_S`` and drains its whole queue.
The writer queue's items (what a subscriber to the recorder's samples sees) are:

- ``(stream, list[Sample])``: one reader's batch, in the order its driver parsed it (each
  sample with its own host receive time, ``Sample.host_time_ns``);
- ``(stream, _Encoded)``: one encoded camera frame (the raw ``Frame`` and its PNG/JPEG bytes).

The writer writes in log-time order: what it drains waits in a reorder buffer until no thread
can still deliver anything older (``acquisition.reorder``: each reader's floor, the frames
still being encoded), at most ``REORDER_LIMIT_S``; so streaming readers see time move forward
and chunks do not overlap. Each device's reader starts the moment that device is open, so
nothing waits in a socket while the rest of the rig opens and then arrives with late log times.

The writer closes a chunk every ``FLUSH_SPAN_S`` of log or wall time, so a SIGKILLed recorder
loses at most about that plus the reorder hold (``acq recover`` makes the ``.partial`` file a
session), and writes a ``RecorderStatus`` on ``/diagnostics`` once a second.

Consumers beside the file (the live estimator, the Foxglove server) ``subscribe`` to the
samples as received or to the messages as written (``acquisition.subscription``: bounded,
drop-oldest, never blocking a recorder thread), ``publish`` messages of their own into the
session (an estimate: written like a sample, dropped and counted if the writer queue is full),
and add their counters to ``/diagnostics`` (``set_estimator_status``).

A device that falls silent is reported (a warning, its ``silent_s``) while the others go on; it
is written again as soon as it sends. A device that does not answer when the session starts
stops the session before any file is made, naming the device and address. A write error (disk
full) ends the session with ``SessionWriteError``; chunks already flushed stay readable.
"""

from __future__ import annotations

import os
import queue
import signal
import threading
import time
from collections import deque
from collections.abc import Callable, Iterator, Mapping, Sequence
from contextlib import AbstractContextManager, ExitStack, contextmanager, suppress
from dataclasses import dataclass, field
from pathlib import Path
from types import FrameType
from typing import Any

from acquisition.clock import HostClock
from acquisition.drivers.base import AnyDriver, Frame, Sample, driver_class
from acquisition.encoding import ImageEncoding, encode_image
from acquisition.errors import AcquisitionError
from acquisition.reorder import InFlight, ReorderBuffer
from acquisition.subscription import Item, Subscription, Tap, Written
from schemas import topics
from schemas.conditions import ClipName
from schemas.messages import EstimatorStatus, FrameInfo, Message, RecorderStatus, StreamStatus
from schemas.rig import RigConfig
from schemas.session import CropBox, Pose, RigGeometry, SessionInfo, SimulationTruth
from schemas.version import software_version
from sessions.errors import SessionExistsError, SessionWriteError
from sessions.files import partial_path
from sessions.writer import SessionWriter

#: Seconds of log (or wall) time per chunk: half the one-second loss budget, so a loaded
#: machine's queueing delay still fits in it.
FLUSH_SPAN_S = 0.5
#: How long a reader waits for room in a full queue before dropping the batch (s).
QUEUE_PUT_S = 1.0
#: Timeout of each driver read, so readers notice a stop promptly (s).
READ_TIMEOUT_S = 0.1
#: How often the writer wakes to drain its queue (s): one wake-up per ~100 messages.
WRITE_PERIOD_S = 0.01
#: Longest a message waits in the reorder buffer for an older one still being encoded or read
#: (s): well above the encoders' latency (15-40 ms a 960×540 frame), within the loss budget.
REORDER_LIMIT_S = 0.5
#: How much nicer than the readers the image encoders run (see ``_lower_thread_priority``).
ENCODER_NICENESS = 5
#: The rig roles, in display order.
ROLES: tuple[str, ...] = ("force_sensor", "psm", "camera")


def load_builtin_drivers() -> None:
    """Import the driver package so every driver registers itself (netft, netcan, dvrk, opencv,
    sim). A driver module that fails to import raises: a missing driver is an error here, not
    a rig configuration that later names an unknown driver."""
    import importlib

    importlib.import_module("acquisition.drivers")


def session_path(out_dir: Path, clip: ClipName) -> Path:
    """Where the session of ``clip`` goes in ``out_dir``: ``OUT/CLIP.mcap``."""
    return Path(out_dir) / f"{clip.name}.mcap"


def ensure_no_session(path: Path) -> None:
    """Raise ``SessionExistsError`` if ``path`` or its ``.partial`` file exists (never
    overwrite a session); the one check, made before any device or fake is started."""
    for p in (path, partial_path(path)):
        if p.exists():
            raise SessionExistsError(f"{p}: a session file is already there; not overwriting")


def device_latencies(rig: RigConfig, truth: SimulationTruth | None) -> dict[str, float]:
    """Known constant latencies for the session metadata: the rig's calibrated camera latency,
    or, for the simulated rig, the exposure delay it simulates."""
    if truth is not None:
        return {"camera": float(truth.parameters.get("camera_exposure_delay_s", 0.0))}
    return {"camera": rig.camera.latency_s}


def default_geometry(rig: RigConfig) -> RigGeometry:
    """Rig geometry of a real rig when none is configured: the study's camera at 960×540
    scaled to the camera's size, a 300×300 tissue box (scaled) centred in the image, the camera
    0.2 m above the stage looking straight down. A placeholder: measure and configure it."""
    width, height = rig.camera.width, rig.camera.height
    side = max(1, min(round(300 * width / 960), width, height))
    return RigGeometry(
        camera_pose=Pose(position_m=[0.0, 0.0, 0.2], orientation_xyzw=[1.0, 0.0, 0.0, 0.0]),
        camera_focal_px=800.0 * width / 960,
        image_width=width,
        image_height=height,
        robot_base_offset_m=[0.0, 0.0, 0.0],
        stage_drop_m=0.0,
        tissue_crop_box=CropBox(
            x=(width - side) // 2, y=(height - side) // 2, width=side, height=side
        ),
    )


@dataclass(frozen=True)
class _Encoded:
    frame: Frame
    data: bytes


@dataclass(frozen=True)
class _Published:
    topic: str
    message: Message
    log_time_ns: int
    sequence: int


_END = object()


@dataclass
class _Stream:
    """The recorder's view of one device."""

    role: str
    driver: AnyDriver
    silence_s: float
    overflow: int = 0
    """Samples or frames the recorder itself dropped (queue full)."""
    pending: int = 0
    silent_since_ns: int | None = None
    history: deque[tuple[float, int]] = field(default_factory=lambda: deque(maxlen=64))
    last_dropped: int = 0
    floor_ns: int | None = None
    """Host time (UNIX ns) below which this stream's reader can deliver nothing more: when its
    last finished read began (a driver stamps input when it reads it, or with its kernel
    arrival time, and a read drains what arrived before it began). Read by the writer's
    reorder watermark."""
    lock: threading.Lock = field(default_factory=threading.Lock)

    def add_pending(self, n: int) -> None:
        with self.lock:
            self.pending += n

    def add_overflow(self, n: int) -> None:
        with self.lock:
            self.pending -= n
            self.overflow += n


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
            role: _Stream(role, drv, drv.settings.silence_timeout_s)
            for role, drv in drivers.items()
        }
        self._inbox: queue.Queue[Any] = queue.Queue(maxsize=queue_size)
        """Reader batches and encoded frames for the writer (shapes: the module docstring)."""
        limit_s = REORDER_LIMIT_S if reorder_limit_s is None else reorder_limit_s
        self._reorder: ReorderBuffer[tuple[_Stream | None, Any]] = ReorderBuffer(int(limit_s * 1e9))
        self._inflight = InFlight()
        self._late_reported = 0
        self._images: queue.Queue[Any] = queue.Queue(maxsize=image_queue_size)
        self._stop = stop or threading.Event()
        """Set to end the session (duration, signal, Ctrl-C, or a write error)."""
        self._stop_readers = threading.Event()
        self._threads: list[threading.Thread] = []
        self._encoders: list[threading.Thread] = []
        self._writer_thread: threading.Thread | None = None
        self._writer: SessionWriter | None = None
        self._write_error: SessionWriteError | None = None
        self._events: list[str] = []
        self._events_lock = threading.Lock()
        self._events_reported = 0
        self._written: dict[str, int] = {}
        self._start_s = 0.0
        self._stopped_s: float | None = None
        self._status_lock = threading.Lock()
        self._subs: dict[Tap, list[Subscription[Item]]] = {"received": [], "written": []}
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
            self._inbox.put_nowait((None, _Published(topic, message, log_time_ns, sequence)))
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

    def _offer(self, tap: Tap, batch: list[Any]) -> None:
        for sub in self._subs[tap]:
            sub.offer(batch)

    # -- public --------------------------------------------------------------------------------
    @property
    def stop_event(self) -> threading.Event:
        """Set it (from any thread or a signal handler) to end the session cleanly."""
        return self._stop

    @property
    def write_error(self) -> SessionWriteError | None:
        """The write error that ended the session, if any."""
        return self._write_error

    def start(self) -> None:
        """Open every device (refusing to start if one does not answer), create the session
        file and start the threads.

        Each device's reader starts as soon as that device is open, so what a device sends
        while the others open and the file's header is written is stamped when it arrives
        (and waits in the writer's queue), not read from a socket's backlog later with late
        log times."""
        ensure_no_session(self.path)
        try:
            self._start_encoders()
            for stream in self.streams.values():
                before_open_ns = self.clock.now_ns()  # kernel stamps may go back to the open
                stream.driver.open()
                self._start_reader(stream, before_open_ns)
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
                writer.add_attachment(name, data, _media_type(name))
            for stream in self.streams.values():
                for name, data in stream.driver.attachments().items():
                    writer.add_attachment(name, data, _media_type(name))
            if self.simulation_truth is not None:
                writer.add_simulation_truth(self.simulation_truth)
            writer.flush()
        except (OSError, SessionWriteError) as exc:
            self._abort_start()
            raise SessionWriteError(
                f"{writer.partial}: writing the session header failed: {exc}"
            ) from exc
        self._start_s = time.monotonic()
        now_ns = self.clock.now_ns()
        with self._status_lock:
            for stream in self.streams.values():
                stream.driver.counters.last_receive_ns = now_ns
                stream.history.append((time.monotonic(), stream.driver.counters.snapshot()[0]))
        self._writer_thread = threading.Thread(target=self._write_loop, name="recorder-writer")
        self._writer_thread.start()

    def _start_encoders(self) -> None:
        for i in range(self.encoder_threads):
            t = threading.Thread(target=self._encode_loop, name=f"recorder-encoder-{i}")
            t.start()
            self._encoders.append(t)

    def _start_reader(self, stream: _Stream, floor_ns: int) -> None:
        stream.floor_ns = floor_ns
        t = threading.Thread(
            target=self._read_loop, args=(stream,), name=f"recorder-reader-{stream.role}"
        )
        t.start()
        self._threads.append(t)

    def _stop_devices(self) -> None:
        """Stop the readers, close every device (idempotent) and end the encoders."""
        self._stop_readers.set()
        for t in self._threads:
            t.join()
        for stream in self.streams.values():
            stream.driver.close()
        for _ in self._encoders:
            self._images.put(_END)
        for t in self._encoders:
            t.join()
        self._encoders.clear()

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
        self._inbox.put(_END)
        if self._writer_thread is not None:
            self._writer_thread.join()
        for subs in self._subs.values():
            for sub in subs:
                sub.close()
        writer = self._writer
        elapsed = self.elapsed_s()
        status = self.status()
        if writer is None:
            raise AcquisitionError(f"{self.path}: the session was never started")
        if self._write_error is not None:
            with suppress(SessionWriteError):
                writer.close()
            raise SessionWriteError(
                f"{self._write_error} — the session stopped after {elapsed:.1f} s; every chunk "
                f"flushed before the error is in {writer.partial} (free space, then run "
                f"`acq recover {writer.partial}`)"
            ) from self._write_error
        final = writer.finish()
        return RecordingResult(
            path=final,
            elapsed_s=elapsed,
            written=dict(self._written),
            streams=status.streams,
            events=list(self._events),
        )

    def status(self) -> RecorderStatus:
        """The session's counters now (thread-safe; also what ``/diagnostics`` carries)."""
        now = time.monotonic()
        now_ns = self.clock.now_ns()
        rows: list[StreamStatus] = []
        warnings: list[str] = []
        with self._status_lock:
            for role, s in self.streams.items():
                received, rejected, dropped = s.driver.counters.snapshot()
                dropped += s.overflow
                s.history.append((now, received))
                while len(s.history) > 2 and now - s.history[1][0] >= 1.0:
                    s.history.popleft()
                t0, r0 = s.history[0]
                rate = (received - r0) / (now - t0) if now - t0 > 0.05 else 0.0
                last = s.driver.counters.last_receive_ns
                silent_s = max((now_ns - last) / 1e9, 0.0) if last is not None else 0.0
                self._track_silence(s, silent_s, now_ns)
                for notice in s.driver.notices():
                    self._event(notice)
                if s.silent_since_ns is not None:
                    warnings.append(f"{s.driver.describe()}: silent for {silent_s:.1f} s")
                if dropped > s.last_dropped:
                    warnings.append(f"{role}: {dropped - s.last_dropped} dropped since last check")
                with s.lock:
                    depth = s.pending
                rows.append(
                    StreamStatus(
                        stream=role,
                        received=received,
                        rejected=rejected,
                        dropped=dropped,
                        queue_depth=max(depth, 0),
                        rate_hz=max(rate, 0.0),
                        silent_s=silent_s if s.silent_since_ns is not None else 0.0,
                    )
                )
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
        with self._events_lock:
            return list(self._events)

    # -- internals -------------------------------------------------------------------------------
    def _event(self, text: str) -> None:
        with self._events_lock:
            self._events.append(f"{self.elapsed_s():7.2f} s  {text}")

    def _track_silence(self, s: _Stream, silent_s: float, now_ns: int) -> None:
        if self._stop_readers.is_set():
            return  # shutting down: the readers stopped, the devices did not fall silent
        if s.silent_since_ns is None and silent_s > s.silence_s:
            s.silent_since_ns = now_ns - int(silent_s * 1e9)
            self._event(f"{s.driver.describe()}: silent (nothing for {silent_s:.1f} s)")
        elif s.silent_since_ns is not None and silent_s <= s.silence_s:
            gap = (now_ns - s.silent_since_ns) / 1e9
            s.silent_since_ns = None
            self._event(f"{s.driver.describe()}: resumed after about {gap:.1f} s")
        _, _, dropped = s.driver.counters.snapshot()
        s.last_dropped = dropped + s.overflow

    def _read_loop(self, stream: _Stream) -> None:
        driver = stream.driver
        wait_s = driver.batch_wait_s
        failures = 0
        got = False
        next_read_s = 0.0
        while not self._stop_readers.is_set():
            if got and wait_s > 0:
                # Reads begin every ``wait_s`` at most: the socket gathers a batch meanwhile
                # (one wake-up, not one a datagram), and a reader behind reads on at once.
                pause = next_read_s - time.monotonic()
                if pause > 0:
                    time.sleep(pause)
            began_ns = self.clock.now_ns()
            next_read_s = time.monotonic() + wait_s
            try:
                items = driver.read(READ_TIMEOUT_S)
                failures = 0
            except Exception as exc:  # a driver's failure must not end the other streams
                failures += 1
                if failures == 1:
                    self._event(f"{driver.describe()}: read failed: {exc}")
                got = False
                self._stop_readers.wait(0.2)
                continue
            got = bool(items)
            if items:
                self._hand_over(stream, items)
            stream.floor_ns = began_ns  # what is still to come arrived after this read began

    def _hand_over(self, stream: _Stream, items: list[Sample | Frame]) -> None:
        """One read's items to the ``received`` subscribers, its samples to the writer as one
        batch, its frames to the encoders."""
        if self._subs["received"]:
            self._offer("received", items)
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

    def _encode_loop(self) -> None:
        _lower_thread_priority(ENCODER_NICENESS)
        while True:
            item = self._images.get()
            if item is _END:
                return
            stream, frame = item
            try:
                data = encode_image(frame.image, self.encoding, self.png_level, self.jpeg_quality)
            except AcquisitionError as exc:
                self._inflight.remove(frame.host_time_ns)
                stream.add_overflow(1)
                self._event(str(exc))
                continue
            self._inbox.put((stream, _Encoded(frame, data)))

    def _floor_ns(self) -> int | None:
        """The reorder watermark: the oldest log time any reader or encoder may still deliver."""
        floors = [s.floor_ns for s in self.streams.values() if s.floor_ns is not None]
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
            if item is _END:
                ended = True
                continue
            stream, payload = item
            if isinstance(payload, _Published):
                held.push(payload.log_time_ns, (None, payload))
            elif isinstance(payload, _Encoded):
                t = payload.frame.host_time_ns
                self._inflight.remove(t)  # now held here, under the watermark's care
                held.push(t, (stream, payload))
            else:
                for sample in payload:
                    held.push(sample.host_time_ns, (stream, sample))

    def _write_loop(self) -> None:
        writer = self._writer
        if writer is None:
            return
        next_status = time.monotonic() + 1.0
        next_check = time.monotonic() + 0.25
        ended = False
        while not ended:
            time.sleep(WRITE_PERIOD_S)
            floor = self._floor_ns()  # before draining: what is queued later lies above it
            ended = self._drain_inbox()
            if ended:
                released = self._reorder.drain()
            else:
                released = self._reorder.release(floor, self.clock.now_ns())
            self._write_released(writer, released)
            if self._write_error is not None:
                continue
            try:
                writer.tick()
            except SessionWriteError as exc:
                self._fail(exc)
                continue
            if time.monotonic() >= next_check:
                next_check += 0.25
                self.status()  # notices silences and resumptions promptly
            if time.monotonic() >= next_status and not ended:
                next_status += 1.0
                self._report_late()
                self._reorder.push(self.clock.now_ns(), (None, self._diagnostics()))
        if self._write_error is None:
            self._report_late()
            try:
                self._write_one(writer, self.clock.now_ns(), self._diagnostics())
            except SessionWriteError as exc:
                self._write_error = exc

    def _fail(self, exc: SessionWriteError) -> None:
        if self._write_error is None:
            self._write_error = exc
            self._event(f"write failed, stopping: {exc}")
            self._stop.set()

    def _report_late(self) -> None:
        late = self._reorder.late
        if late > self._late_reported:
            self._event(
                f"{late - self._late_reported} messages came more than "
                f"{self._reorder.limit_ns / 1e9:g} s late and were written out of log-time order"
            )
            self._late_reported = late

    def _diagnostics(self) -> RecorderStatus:
        """The status now, its warnings followed by the events since the last one written."""
        status = self.status()
        with self._events_lock:
            new = self._events[self._events_reported :]
            self._events_reported = len(self._events)
        return status.model_copy(update={"warnings": [*status.warnings, *new]})

    def _count(self, topic: str) -> None:
        self._written[topic] = self._written.get(topic, 0) + 1

    def _write_released(
        self, writer: SessionWriter, released: list[tuple[int, tuple[_Stream | None, Any]]]
    ) -> None:
        """Write what the reorder buffer released, in its (log-time) order; after a write
        error only the pending counts move."""
        done: dict[str, int] = {}
        for log_ns, (stream, payload) in released:
            if stream is not None:
                done[stream.role] = done.get(stream.role, 0) + 1
            if self._write_error is not None:
                continue
            try:
                self._write_one(writer, log_ns, payload)
            except SessionWriteError as exc:
                self._fail(exc)
        for role, n in done.items():
            self.streams[role].add_pending(-n)

    def _write_one(self, writer: SessionWriter, log_ns: int, payload: Any) -> None:
        if isinstance(payload, Sample):
            writer.write(payload.topic, payload.message, log_ns, payload.sequence)
            self._count(payload.topic)
            if self._subs["written"]:
                self._offer("written", [payload])
        elif isinstance(payload, _Encoded):
            f = payload.frame
            writer.write_image(
                topics.CAMERA_IMAGE, payload.data, self.encoding, log_ns, sequence=f.frame_index
            )
            height, width = f.image.shape[:2]
            info = FrameInfo(
                frame_index=f.frame_index,
                device_time_s=f.device_time_s,
                width=width,
                height=height,
                encoding=self.encoding,
                dropped_before=f.dropped_before,
            )
            writer.write(topics.CAMERA_FRAME_INFO, info, log_ns, f.frame_index)
            self._count(topics.CAMERA_IMAGE)
            self._count(topics.CAMERA_FRAME_INFO)
            if self._subs["written"]:
                image = Written(
                    topics.CAMERA_IMAGE,
                    log_ns,
                    image=payload.data,
                    image_format=self.encoding,
                    sequence=f.frame_index,
                )
                meta = Written(topics.CAMERA_FRAME_INFO, log_ns, message=info)
                self._offer("written", [image, meta])
        elif isinstance(payload, _Published):
            writer.write(payload.topic, payload.message, log_ns, payload.sequence)
            self._count(payload.topic)
            if self._subs["written"]:
                self._offer("written", [Written(payload.topic, log_ns, message=payload.message)])
        else:  # the recorder's own status, queued in order like the rest
            writer.write(topics.DIAGNOSTICS, payload, log_ns)
            self._count(topics.DIAGNOSTICS)
            if self._subs["written"]:
                self._offer("written", [Written(topics.DIAGNOSTICS, log_ns, message=payload)])


def _lower_thread_priority(increment: int) -> None:
    """Raise this thread's niceness by ``increment`` (Linux schedules threads one by one), so
    that on a starved machine the encoders yield to the readers and the writer: frames are then
    dropped (and counted) before force or robot-state samples are. Best effort elsewhere."""
    try:
        tid = threading.get_native_id()
        current = os.getpriority(os.PRIO_PROCESS, tid)
        os.setpriority(os.PRIO_PROCESS, tid, min(current + increment, 19))
    except (OSError, AttributeError):
        pass


def _media_type(name: str) -> str:
    if name.endswith(".toml"):
        return "application/toml"
    if name.endswith(".xml"):
        return "application/xml"
    if name.endswith(".json"):
        return "application/json"
    return "application/octet-stream"


@contextmanager
def stop_on_signals(stop: threading.Event) -> Iterator[None]:
    """While inside, SIGTERM and SIGINT set ``stop`` (main thread only; elsewhere a no-op)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def handler(signum: int, frame: FrameType | None) -> None:
        stop.set()

    previous = {sig: signal.signal(sig, handler) for sig in (signal.SIGTERM, signal.SIGINT)}
    try:
        yield
    finally:
        for sig, old in previous.items():
            signal.signal(sig, old)


def make_drivers(rig: RigConfig, clock: HostClock) -> dict[str, AnyDriver]:
    """The rig's three drivers, by role, from the registry (not yet opened)."""
    load_builtin_drivers()
    return {
        "force_sensor": driver_class(rig.force_sensor.driver)(rig.force_sensor, clock),
        "psm": driver_class(rig.psm.driver)(rig.psm, clock),
        "camera": driver_class(rig.camera.driver)(rig.camera, clock),
    }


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
    with stop_on_signals(recorder.stop_event) if handle_signals else _nothing():
        try:
            with suppress(KeyboardInterrupt):
                recorder.run(duration_s, tick)
        except BaseException:
            with suppress(AcquisitionError):
                recorder.finish()  # stop the threads and devices; keep the .partial file
            raise
        return recorder.finish()


@contextmanager
def _nothing() -> Iterator[None]:
    yield
