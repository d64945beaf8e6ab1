"""Mapping a device's clock onto the host clock (DESIGN.md, "Resampling and alignment").

Each sample gives a pair (device time, host receive time). The host receives a sample at its
true instant plus a non-negative delivery delay, so every pair lies on or above the line
``host = a + b · device`` that maps the device clock to host time. The fit is that line's lower
envelope: the supporting line of the pairs' lower convex hull that minimises the total delay
(the linear programme ``min Σ (host_i − a − b·device_i)`` subject to all delays ≥ 0). Delay
spikes lie above the envelope and cannot pull it; the fit is biased only by the smallest delays.

Host times here are seconds since the session start (``SessionInfo.start_time_ns``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt
from scipy import signal
from scipy.spatial import ConvexHull, QhullError

from dataset.errors import DatasetError

F64 = npt.NDArray[np.float64]

#: Low-pass applied to both force magnitudes before cross-correlating them, Hz.
REFINE_CUTOFF_HZ = 20.0
#: Fewest pairs a clock fit accepts.
MIN_FIT_SAMPLES = 3


class ClockFitError(DatasetError, ValueError):
    """A device's clock cannot be fitted (too few pairs, no spread in device time)."""


@dataclass(frozen=True)
class ClockFit:
    """``host_s = intercept_s + slope · (device_time_s − device_ref_s)`` for one device.

    ``host_s`` is seconds since the session start. ``residual_s`` is the median delay of the
    pairs above the envelope (the typical queueing delay); ``max_residual_s`` the largest.
    """

    device: str
    device_ref_s: float
    intercept_s: float
    slope: float
    residual_s: float
    max_residual_s: float
    samples: int

    @property
    def drift_ppm(self) -> float:
        """How fast the device clock runs against the host clock, ppm (ClockTruth's sign)."""
        return (1.0 / self.slope - 1.0) * 1e6

    @property
    def offset_s(self) -> float:
        """The device clock's reading at the session start (host time 0), s."""
        return self.device_ref_s - self.intercept_s / self.slope

    def to_host_s(self, device_time_s: F64) -> F64:
        """Map device times (s, own domain) to host seconds since the session start."""
        d = np.asarray(device_time_s, dtype=np.float64)
        return self.intercept_s + self.slope * (d - self.device_ref_s)

    def shifted(self, delta_s: float) -> ClockFit:
        """The same fit with its host times moved by ``delta_s`` (offset refinement)."""
        return ClockFit(
            device=self.device,
            device_ref_s=self.device_ref_s,
            intercept_s=self.intercept_s + delta_s,
            slope=self.slope,
            residual_s=self.residual_s,
            max_residual_s=self.max_residual_s,
            samples=self.samples,
        )

    def summary(self) -> dict[str, float]:
        """What ``info.json`` records per device (``SourceInfo.clock_fit``)."""
        return {
            "offset_s": self.offset_s,
            "drift_ppm": self.drift_ppm,
            "residual_s": self.residual_s,
            "max_residual_s": self.max_residual_s,
            "samples": float(self.samples),
        }


def _lower_hull(x: F64, y: F64) -> npt.NDArray[np.intp]:
    """Indices of the lower convex hull's vertices, left to right."""
    pts = np.column_stack([x, y])
    try:
        hull = ConvexHull(pts)
    except QhullError:
        # Collinear pairs (e.g. a perfect clock): every point lies on the envelope.
        order = np.argsort(x, kind="stable")
        return order[[0, -1]]
    verts = hull.vertices  # counter-clockwise for 2-D input
    left = int(np.argmin(np.where(x[verts] == x[verts].min(), y[verts], np.inf)))
    right_x = x[verts].max()
    right = int(np.argmin(np.where(x[verts] == right_x, y[verts], np.inf)))
    # Counter-clockwise from the leftmost (lowest) vertex walks the lower hull to the right.
    rolled = np.roll(verts, -left)
    stop = int(np.nonzero(rolled == verts[right])[0][0])
    return np.asarray(rolled[: stop + 1], dtype=np.intp)


def fit_clock(device: str, device_time_s: F64, host_s: F64) -> ClockFit:
    """The lower-envelope fit of ``host_s`` (receive times, s since session start) against
    ``device_time_s``; non-finite pairs are ignored."""
    d = np.asarray(device_time_s, dtype=np.float64)
    h = np.asarray(host_s, dtype=np.float64)
    ok = np.isfinite(d) & np.isfinite(h)
    d, h = d[ok], h[ok]
    if d.size < MIN_FIT_SAMPLES:
        raise ClockFitError(f"{device}: {d.size} timed samples, a clock fit needs at least 3")
    d_ref = float(d[0])
    x = d - d_ref
    span = float(x.max() - x.min())
    if span <= 0.0:
        raise ClockFitError(f"{device}: device times do not advance; cannot fit its clock")
    # Scale x to seconds-like magnitudes already; centre y for conditioning.
    h_ref = float(h[0])
    y = h - h_ref
    hull = _lower_hull(x, y)
    xs, ys = x[hull], y[hull]
    x_mean = float(x.mean())
    k = int(np.searchsorted(xs, x_mean, side="right")) - 1
    k = min(max(k, 0), len(xs) - 2)
    slope = float((ys[k + 1] - ys[k]) / (xs[k + 1] - xs[k]))
    intercept = float(ys[k] - slope * xs[k])
    resid = y - (intercept + slope * x)
    return ClockFit(
        device=device,
        device_ref_s=d_ref,
        intercept_s=intercept + h_ref,
        slope=slope,
        residual_s=float(np.median(resid)),
        max_residual_s=float(resid.max()),
        samples=int(d.size),
    )


def refine_offset_s(
    sensor_t_s: F64,
    sensor_force_n: F64,
    robot_t_s: F64,
    robot_force_n: F64,
    *,
    max_lag_s: float = 0.1,
    grid_hz: float = 1000.0,
) -> tuple[float, float]:
    """(shift, correlation): the time shift (s) to add to the sensor's host times so that its
    force magnitude best matches the robot's wrench estimate (normalised cross-correlation,
    sub-sample peak), and the correlation coefficient at that shift.

    Both signals are on host time already (their clock fits applied); frames differ, so the
    force magnitudes are compared. Returns (0.0, 0.0) when the overlap is too short or flat.
    """
    lo = max(float(sensor_t_s[0]), float(robot_t_s[0]))
    hi = min(float(sensor_t_s[-1]), float(robot_t_s[-1]))
    if hi - lo <= 4 * max_lag_s:
        return 0.0, 0.0
    grid = np.arange(lo, hi, 1.0 / grid_hz)
    s = np.interp(grid, sensor_t_s, np.linalg.norm(sensor_force_n, axis=1))
    r = np.interp(grid, robot_t_s, np.linalg.norm(robot_force_n, axis=1))
    # Both through the same zero-phase low-pass: noise out, no lag added.
    sos = signal.butter(4, REFINE_CUTOFF_HZ / (grid_hz / 2), output="sos")
    s = signal.sosfiltfilt(sos, s)
    r = signal.sosfiltfilt(sos, r)
    s = s - s.mean()
    r = r - r.mean()
    # Every lag compares the same stretch of the robot's signal (no shrinking overlap, which
    # would pull the peak towards zero lag).
    max_lag = round(max_lag_s * grid_hz)
    inner = r[max_lag : r.size - max_lag]
    # Offset m of the sensor's window is lag max_lag − m (FFT correlation; window energies
    # from a running sum).
    num = signal.correlate(s, inner, mode="valid", method="fft")[::-1]
    sq = np.concatenate([[0.0], np.cumsum(s * s)])
    m = np.arange(2 * max_lag + 1)[::-1]
    energy = sq[m + inner.size] - sq[m]
    lag = np.arange(-max_lag, max_lag + 1)
    c = np.where(energy > 0, num / np.sqrt(np.maximum(energy, 1e-300)), 0.0)
    inner_norm = float(np.sqrt(np.sum(inner * inner)))
    if inner_norm <= 0.0 or not np.any(c > 0):
        return 0.0, 0.0
    i = int(np.argmax(c))
    frac = 0.0
    if 0 < i < c.size - 1:
        denom = c[i - 1] - 2 * c[i] + c[i + 1]
        if denom < 0:
            frac = 0.5 * float(c[i - 1] - c[i + 1]) / float(denom)
    # r(t) ≈ s(t − lag): the sensor's samples sit ``lag`` too early on the host clock.
    return (float(lag[i]) + frac) / grid_hz, float(c[i]) / inner_norm
