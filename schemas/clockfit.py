"""A running lower-envelope clock fit: a device's clock mapped onto the host clock as pairs
arrive (live estimation), the same fit curation makes on a whole clip (``dataset.align``).

Each pair is (device time, host receive time). The host receives a sample at its true instant
plus a non-negative delay, so every pair lies on or above ``host = a + b · device``; the fit is
the supporting line of the pairs' lower convex hull at the mean device time, the line that
minimises the total delay. Here the lower hull is kept incrementally (Andrew's monotone chain:
device times arrive in order, so each pair is pushed once and popped at most once), so a fit
costs O(1) amortised per pair and a hull search per query.

Until the pairs span ``min_span_s`` of device time the drift cannot be told from jitter: the
fit is then the pure offset (slope 1) under every pair. Times are seconds, host times in the
caller's origin (``acq live``: seconds since the session start). Lives in ``schemas`` (numpy
only) so both the live side and curation can use it without importing each other.
"""

from __future__ import annotations

import bisect
from dataclasses import dataclass

#: Device-time span (s) the pairs must cover before the fit's slope is trusted.
MIN_SPAN_S = 1.0


@dataclass(frozen=True)
class LineFit:
    """``host_s = intercept_s + slope · (device_s − device_ref_s)``."""

    device_ref_s: float
    intercept_s: float
    slope: float

    def to_host_s(self, device_s: float) -> float:
        """A device time (s, own domain) on the host clock (s)."""
        return self.intercept_s + self.slope * (device_s - self.device_ref_s)


class RunningClockFit:
    """The lower-envelope fit of (device, host) pairs received so far.

    ``add`` takes pairs in device-time order; a pair whose device time goes backwards is
    ignored (counted in ``out_of_order``), one with the same device time keeps the lower host
    time.
    """

    def __init__(self, min_span_s: float = MIN_SPAN_S) -> None:
        self.min_span_s = min_span_s
        self.samples = 0
        self.out_of_order = 0
        self._ref: tuple[float, float] | None = None
        self._hx: list[float] = []
        self._hy: list[float] = []
        self._sum_x = 0.0
        self._min_offset = float("inf")
        self._last_x = float("-inf")
        self._fit: LineFit | None = None

    def add(self, device_s: float, host_s: float) -> None:
        """Add one pair (device time s, host receive time s)."""
        if self._ref is None:
            self._ref = (device_s, host_s)
        x = device_s - self._ref[0]
        y = host_s - self._ref[1]
        if x < self._last_x:
            self.out_of_order += 1
            return
        self._fit = None
        self.samples += 1
        self._sum_x += x
        self._min_offset = min(self._min_offset, y - x)
        hx, hy = self._hx, self._hy
        if hx and x == hx[-1]:
            if y >= hy[-1]:
                return
            hx.pop()
            hy.pop()
        while len(hx) >= 2:
            cross = (hx[-1] - hx[-2]) * (y - hy[-2]) - (hy[-1] - hy[-2]) * (x - hx[-2])
            if cross > 0:  # a left (counter-clockwise) turn: the hull stays convex from below
                break
            hx.pop()
            hy.pop()
        hx.append(x)
        hy.append(y)
        self._last_x = x

    @property
    def ready(self) -> bool:
        """Whether any pair has arrived (else ``fit`` raises)."""
        return self._ref is not None and self.samples > 0

    def fit(self) -> LineFit:
        """The fit now (cached until the next pair)."""
        if self._fit is not None:
            return self._fit
        if self._ref is None or self.samples == 0:
            raise ValueError("clock fit: no pairs yet")
        d_ref, h_ref = self._ref
        hx, hy = self._hx, self._hy
        if len(hx) < 2 or hx[-1] - hx[0] < self.min_span_s:
            fit = LineFit(d_ref, h_ref + self._min_offset, 1.0)
        else:
            x_mean = self._sum_x / self.samples
            k = bisect.bisect_right(hx, x_mean) - 1
            k = min(max(k, 0), len(hx) - 2)
            slope = (hy[k + 1] - hy[k]) / (hx[k + 1] - hx[k])
            fit = LineFit(d_ref, h_ref + hy[k] - slope * hx[k], slope)
        self._fit = fit
        return fit

    def to_host_s(self, device_s: float) -> float:
        """A device time (s) on the host clock (s) by the fit now."""
        return self.fit().to_host_s(device_s)
