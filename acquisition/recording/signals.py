"""SIGTERM and Ctrl-C end a recording cleanly: while a session records, either signal sets its
stop event, so the recorder finishes the file (renamed from ``.partial``) instead of dying
with it half written. Python runs signal handlers on the main thread only, so elsewhere (a
recording started from a worker thread) this is a no-op and the caller stops the session.
"""

from __future__ import annotations

import signal
import threading
from collections.abc import Iterator
from contextlib import contextmanager
from types import FrameType


@contextmanager
def stop_on_signals(stop: threading.Event) -> Iterator[None]:
    """While inside, SIGTERM and SIGINT set ``stop`` (main thread only; elsewhere a no-op);
    the previous handlers come back on leaving."""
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
