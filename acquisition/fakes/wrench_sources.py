"""What a fake force sensor measures: wrench sources, functions of time since the fake's origin.

A force-sensor fake (the Net F/T's, ``acquisition.fakes.netft``; the Net CANbus board's,
``acquisition.fakes.netcan``) asks its source for the wrench at each instant it reports, and
turns it into counts on its own wire. Sources are plain functions so that tests can give a
constant or a sine, and a simulated session the force stream of its clip; every fake of one
session is given the same time origin, so they play the same instant.
"""

from __future__ import annotations

import bisect
from collections.abc import Callable

import numpy as np
import numpy.typing as npt

from acquisition.errors import AcquisitionError
from acquisition.sim.clip import SimulatedClip

F64 = npt.NDArray[np.float64]

WrenchSource = Callable[[float], tuple[F64, F64]]
"""``t_s`` (s since the fake's time origin) → (force N (3,), torque N·m (3,)), sensor frame:
what a force-sensor fake reports at that instant."""


def constant_source(
    force_n: tuple[float, float, float] = (0.0, 0.0, 0.0),
    torque_nm: tuple[float, float, float] = (0.0, 0.0, 0.0),
) -> WrenchSource:
    """A source that always gives the same wrench."""
    f = np.asarray(force_n, dtype=np.float64)
    t = np.asarray(torque_nm, dtype=np.float64)

    def source(t_s: float) -> tuple[F64, F64]:
        return f.copy(), t.copy()

    return source


def sine_source(amplitude_n: float = 1.0, frequency_hz: float = 1.0) -> WrenchSource:
    """A test source: force (a·sin, a·cos, a + a·sin) N, torque 1 % of it in N·m."""

    def source(t_s: float) -> tuple[F64, F64]:
        w = 2.0 * np.pi * frequency_hz * t_s
        s, c = float(np.sin(w)), float(np.cos(w))
        f = np.array([amplitude_n * s, amplitude_n * c, amplitude_n * (1.0 + s)])
        return f, 0.01 * f

    return source


def wrench_source_from_clip(clip: SimulatedClip, loop: bool = True) -> WrenchSource:
    """Interpolate a simulated clip's force stream (sensor frame) at any instant.

    ``t_s`` is matched to the stream's true time ``clip.force.t_s`` (linear interpolation);
    with ``loop`` the clip repeats, otherwise the first/last sample holds outside it.
    """
    t = np.asarray(clip.force.t_s, dtype=np.float64)
    w = np.hstack([clip.force.force_n, clip.force.torque_nm]).astype(np.float64)
    if t.ndim != 1 or len(t) < 2 or w.shape != (len(t), 6):
        raise AcquisitionError(f"clip {clip.clip}: force stream too short or misshapen")
    t0, span = float(t[0]), float(t[-1] - t[0])
    period = span + span / (len(t) - 1)
    times = t.tolist()  # bisect on a list is several times faster than on an array
    n = len(times)

    def source(t_s: float) -> tuple[F64, F64]:
        x = t0 + ((t_s % period) if loop else t_s)
        i = bisect.bisect_left(times, x)
        if i <= 0:
            row = w[0].copy()
        elif i >= n and not loop:
            row = w[-1].copy()
        elif i >= n:
            # The loop's seam: one sample interval from the last sample back to the first.
            a = min(1.0, (x - times[-1]) / (period - span))
            row = w[-1] + (w[0] - w[-1]) * a
        else:
            a = (x - times[i - 1]) / (times[i] - times[i - 1])
            row = w[i - 1] + (w[i] - w[i - 1]) * a
        return row[:3], row[3:]

    return source
