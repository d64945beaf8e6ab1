"""The host clock of a recording: monotonic, anchored to UNIX time once at session start.

Host receive times (MCAP ``log_time``) come from here, so they never jump when NTP steps the
wall clock mid-session, yet still read as UNIX nanoseconds.
"""

from __future__ import annotations

import time


class HostClock:
    """``now_ns()`` = UNIX ns at anchoring + monotonic ns elapsed since."""

    def __init__(self) -> None:
        self._mono0 = time.monotonic_ns()
        self._unix0 = time.time_ns()

    @property
    def start_ns(self) -> int:
        """UNIX ns at which the clock was anchored."""
        return self._unix0

    def now_ns(self) -> int:
        """Current host time, UNIX ns, monotonic."""
        return self._unix0 + (time.monotonic_ns() - self._mono0)

    def elapsed_s(self) -> float:
        """Seconds since anchoring."""
        return (time.monotonic_ns() - self._mono0) / 1e9
