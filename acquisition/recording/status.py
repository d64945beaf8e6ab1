"""What the recorder reports as it goes: its event log, and each stream's counters, rate and
silence (the rows of ``RecorderStatus``, shown live and written on ``/diagnostics``).

Any thread may add an event (a reader's failed read, an encoder's bad frame, the writer's
error); each is stamped with the session's elapsed seconds. The writer thread checks the
streams about 4 times a second, so a device that falls silent (nothing for longer than its
driver's ``silence_timeout_s``) is reported promptly while the others go on, and reported again
as resumed as soon as it sends. Rates are over the last second or so of monotonic time (Hz).
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable, Mapping

from acquisition.clock import HostClock
from acquisition.recording.streams import Stream
from schemas.messages import StreamStatus


class EventLog:
    """Silences, resumptions, drops and errors, in order, each after its elapsed time (s)."""

    def __init__(self, elapsed_s: Callable[[], float]) -> None:
        self._elapsed_s = elapsed_s
        self._events: list[str] = []
        self._lock = threading.Lock()
        self._reported = 0

    def add(self, text: str) -> None:
        """Log ``text`` now (any thread)."""
        with self._lock:
            self._events.append(f"{self._elapsed_s():7.2f} s  {text}")

    def all(self) -> list[str]:
        """Every event so far."""
        with self._lock:
            return list(self._events)

    def take_new(self) -> list[str]:
        """The events since the last call (each ``/diagnostics`` message carries its own)."""
        with self._lock:
            new = self._events[self._reported :]
            self._reported = len(self._events)
        return new


class StreamMonitor:
    """Counters, rates, drops and silences of every stream of a session.

    ``stopping`` is set once the readers are told to stop: from then on a quiet stream is the
    shutdown, not a device falling silent.
    """

    def __init__(
        self,
        streams: Mapping[str, Stream],
        clock: HostClock,
        events: EventLog,
        stopping: threading.Event,
    ) -> None:
        self._streams = streams
        self._clock = clock
        self._events = events
        self._stopping = stopping
        self._lock = threading.Lock()

    def begin(self) -> None:
        """The session starts now: every stream counts as just heard from, its rate from here."""
        now_ns = self._clock.now_ns()
        with self._lock:
            for stream in self._streams.values():
                stream.driver.counters.last_receive_ns = now_ns
                stream.history.append((time.monotonic(), stream.driver.counters.snapshot()[0]))

    def check(self) -> tuple[list[StreamStatus], list[str]]:
        """Each stream's row now, and the warnings (silent streams, drops since the last check);
        logs silences, resumptions and the drivers' notices as events. Thread-safe."""
        now = time.monotonic()
        now_ns = self._clock.now_ns()
        rows: list[StreamStatus] = []
        warnings: list[str] = []
        with self._lock:
            for role, s in self._streams.items():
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
                    self._events.add(notice)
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
        return rows, warnings

    def _track_silence(self, s: Stream, silent_s: float, now_ns: int) -> None:
        if self._stopping.is_set():
            return  # shutting down: the readers stopped, the devices did not fall silent
        if s.silent_since_ns is None and silent_s > s.silence_s:
            s.silent_since_ns = now_ns - int(silent_s * 1e9)
            self._events.add(f"{s.driver.describe()}: silent (nothing for {silent_s:.1f} s)")
        elif s.silent_since_ns is not None and silent_s <= s.silence_s:
            gap = (now_ns - s.silent_since_ns) / 1e9
            s.silent_since_ns = None
            self._events.add(f"{s.driver.describe()}: resumed after about {gap:.1f} s")
        _, _, dropped = s.driver.counters.snapshot()
        s.last_dropped = dropped + s.overflow
