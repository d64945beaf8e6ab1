"""The recorder's image encoders: a small pool of threads turning raw camera frames (BGR) into
the session's PNG or JPEG bytes, off the camera reader's thread.

Encoding costs about a core at 30 Hz and 960×540 (15-40 ms a frame), more than everything else
the recorder does; cv2 releases the interpreter lock while it encodes, so the pool runs beside
the readers and the writer. The encoders run ``ENCODER_NICENESS`` nicer than those threads, so a
machine short of CPU loses camera frames (they wait, the encoders' queue fills and the reader
drops and counts them) before force or robot-state samples. A frame that fails to encode is
counted as dropped and logged; the encoders go on.
"""

from __future__ import annotations

import os
import queue
import threading
from typing import Any

from acquisition.encoding import ImageEncoding, encode_image
from acquisition.errors import AcquisitionError
from acquisition.recording.status import EventLog
from acquisition.recording.streams import END, Encoded
from acquisition.reorder import InFlight

#: How much nicer than the readers and the writer the image encoders run (Linux niceness).
ENCODER_NICENESS = 5


class Encoders:
    """``n_threads`` encoders taking ``(stream, Frame)`` from ``images`` and putting
    ``(stream, Encoded)`` on the writer's ``inbox``. A frame that fails leaves ``inflight`` here;
    one encoded leaves it when the writer takes it."""

    def __init__(
        self,
        n_threads: int,
        images: queue.Queue[Any],
        inbox: queue.Queue[Any],
        inflight: InFlight,
        events: EventLog,
        *,
        encoding: ImageEncoding,
        png_level: int,
        jpeg_quality: int,
    ) -> None:
        self._n_threads = n_threads
        self._images = images
        self._inbox = inbox
        self._inflight = inflight
        self._events = events
        self._encoding: ImageEncoding = encoding
        self._png_level = png_level
        self._jpeg_quality = jpeg_quality
        self._threads: list[threading.Thread] = []

    def start(self) -> None:
        """Start the pool."""
        for i in range(self._n_threads):
            t = threading.Thread(target=self._encode_loop, name=f"recorder-encoder-{i}")
            t.start()
            self._threads.append(t)

    def stop(self) -> None:
        """Encode what is queued, then end every encoder and wait for it (idempotent; the
        readers must have stopped)."""
        for _ in self._threads:
            self._images.put(END)
        for t in self._threads:
            t.join()
        self._threads.clear()

    def _encode_loop(self) -> None:
        lower_thread_priority(ENCODER_NICENESS)
        while True:
            item = self._images.get()
            if item is END:
                return
            stream, frame = item
            try:
                data = encode_image(
                    frame.image, self._encoding, self._png_level, self._jpeg_quality
                )
            except AcquisitionError as exc:
                self._inflight.remove(frame.host_time_ns)
                stream.add_overflow(1)
                self._events.add(str(exc))
                continue
            self._inbox.put((stream, Encoded(frame, data)))


def lower_thread_priority(increment: int) -> None:
    """Raise this thread's niceness by ``increment`` (Linux schedules threads one by one), so
    that on a starved machine the encoders yield to the readers and the writer: frames are then
    dropped (and counted) before force or robot-state samples are. Best effort elsewhere."""
    try:
        tid = threading.get_native_id()
        current = os.getpriority(os.PRIO_PROCESS, tid)
        os.setpriority(os.PRIO_PROCESS, tid, min(current + increment, 19))
    except (OSError, AttributeError):
        pass
