"""Resampling a stream at the camera frames' instants (``docs/design.md``, "Alignment").

``interp``: streams faster than the frames are low-pass filtered below half the frame rate
(Butterworth, zero phase forward-backward with odd padding, ``schemas.filters``, per
stretch between gaps), then linearly
interpolated at each frame time; quaternions are slerped along the shortest arc. ``hold``: the
latest sample at or before each frame, unfiltered (the study's extraction).

Frames outside a stream's time span are marked *uncovered* and take the nearest end sample
(never extrapolated); frames whose bracketing samples are further apart than ``gap_factor``
sample periods are marked as in a *gap*. All times are host seconds (one clock for all).
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass
from enum import StrEnum

import numpy as np
import numpy.typing as npt

from schemas.filters import butter_sos, sosfiltfilt

F64 = npt.NDArray[np.float64]
BoolArray = npt.NDArray[np.bool_]

#: A gap is a pause longer than this many median sample periods.
DEFAULT_GAP_FACTOR = 5.0
#: Butterworth order of the anti-alias filter (applied twice: forward and backward).
FILTER_ORDER = 4
#: Default cut-off as a fraction of the frames' Nyquist frequency (fps / 2).
DEFAULT_CUTOFF_FRACTION = 0.8


class Method(StrEnum):
    """How a stream is read at a frame's instant."""

    INTERP = "interp"
    HOLD = "hold"


@dataclass(frozen=True)
class Resampled:
    """A stream read at the query times: values (n, k), and why some rows are less trusted."""

    values: F64
    uncovered: BoolArray
    gap: BoolArray


def default_cutoff_hz(fps: float) -> float:
    """The anti-alias cut-off for frames at ``fps``: below their Nyquist frequency."""
    return DEFAULT_CUTOFF_FRACTION * fps / 2.0


def median_period_s(t_s: F64) -> float:
    """The median spacing of sorted sample times, s (0.0 for fewer than two samples)."""
    if t_s.size < 2:
        return 0.0
    return float(np.median(np.diff(t_s)))


def sort_samples(t_s: F64, values: F64) -> tuple[F64, F64]:
    """Samples in time order with repeated instants dropped (the last one kept)."""
    order = np.argsort(t_s, kind="stable")
    t, v = t_s[order], values[order]
    if t.size > 1:
        keep = np.append(np.diff(t) > 0, True)
        t, v = t[keep], v[keep]
    return t, v


def segments(t_s: F64, max_gap_s: float) -> list[slice]:
    """Stretches of samples without a pause longer than ``max_gap_s``."""
    if t_s.size == 0:
        return []
    breaks = np.nonzero(np.diff(t_s) > max_gap_s)[0] + 1
    edges = [0, *breaks.tolist(), t_s.size]
    return [slice(a, b) for a, b in itertools.pairwise(edges)]


def lowpass(t_s: F64, values: F64, cutoff_hz: float, max_gap_s: float) -> F64:
    """Zero-phase Butterworth low-pass of ``values`` (n, k) sampled at ``t_s``.

    The sample rate is the median rate; each stretch between gaps is filtered on its own
    (a filter must not smear across a pause). A stream whose Nyquist frequency is already below
    the cut-off, or a stretch too short to pad, is returned unfiltered.
    """
    period = median_period_s(t_s)
    if period <= 0.0:
        return values
    nyquist_hz = 0.5 / period
    if cutoff_hz >= nyquist_hz:
        return values
    sos = butter_sos(FILTER_ORDER, cutoff_hz / nyquist_hz)
    out = np.array(values, dtype=np.float64, copy=True)
    pad = 3 * (2 * len(sos) + 1)
    for seg in segments(t_s, max_gap_s):
        n = seg.stop - seg.start
        if n <= pad:
            continue
        out[seg] = sosfiltfilt(sos, values[seg], axis=0, padlen=pad)
    return out


def _bracket(t_s: F64, query_s: F64) -> tuple[npt.NDArray[np.intp], BoolArray]:
    """Index ``i`` with ``t[i] <= q < t[i+1]`` (clipped to valid pairs) and the coverage mask."""
    covered = (query_s >= t_s[0]) & (query_s <= t_s[-1])
    i = np.searchsorted(t_s, query_s, side="right") - 1
    i = np.clip(i, 0, max(t_s.size - 2, 0))
    return i, covered


def gap_mask(t_s: F64, query_s: F64, max_gap_s: float) -> BoolArray:
    """Queries whose bracketing samples are more than ``max_gap_s`` apart."""
    if t_s.size < 2:
        return np.zeros(query_s.shape, dtype=bool)
    i, covered = _bracket(t_s, query_s)
    return covered & ((t_s[i + 1] - t_s[i]) > max_gap_s)


def interp_linear(t_s: F64, values: F64, query_s: F64) -> F64:
    """Linear interpolation of ``values`` (n, k) at ``query_s``; outside the span the nearest
    end sample is held."""
    if t_s.size == 1:
        return np.repeat(values[:1], query_s.size, axis=0)
    i, _ = _bracket(t_s, query_s)
    w = (query_s - t_s[i]) / (t_s[i + 1] - t_s[i])
    w = np.clip(w, 0.0, 1.0)[:, None]
    return values[i] * (1.0 - w) + values[i + 1] * w


def hold_latest(t_s: F64, values: F64, query_s: F64) -> F64:
    """The latest sample at or before each query (the first sample before the span)."""
    i = np.searchsorted(t_s, query_s, side="right") - 1
    return values[np.clip(i, 0, t_s.size - 1)]


def continuous_quaternions(q_xyzw: F64) -> F64:
    """Flip signs so consecutive quaternions lie in the same hemisphere (q and −q are one
    rotation); the first keeps its sign."""
    q = np.array(q_xyzw, dtype=np.float64, copy=True)
    if q.shape[0] < 2:
        return q
    dots = np.einsum("ij,ij->i", q[1:], q[:-1])
    flips = np.concatenate([[0], np.cumsum(dots < 0)]) % 2
    q[flips == 1] *= -1.0
    return q


def normalise(q_xyzw: F64) -> F64:
    """Unit quaternions (rows)."""
    n = np.linalg.norm(q_xyzw, axis=1, keepdims=True)
    return np.asarray(q_xyzw / np.where(n > 0, n, 1.0), dtype=np.float64)


def slerp(t_s: F64, q_xyzw: F64, query_s: F64) -> F64:
    """Spherical linear interpolation of unit quaternions (n, 4) at ``query_s``, along the
    shortest arc between the bracketing samples; outside the span the end sample is held."""
    q = normalise(np.asarray(q_xyzw, dtype=np.float64))
    if t_s.size == 1:
        return np.repeat(q[:1], query_s.size, axis=0)
    i, _ = _bracket(t_s, query_s)
    w = np.clip((query_s - t_s[i]) / (t_s[i + 1] - t_s[i]), 0.0, 1.0)
    q0, q1 = q[i], q[i + 1]
    dot = np.einsum("ij,ij->i", q0, q1)
    q1 = np.where((dot < 0)[:, None], -q1, q1)
    dot = np.abs(dot)
    theta = np.arccos(np.clip(dot, -1.0, 1.0))
    sin_theta = np.sin(theta)
    near = sin_theta < 1e-9
    safe = np.where(near, 1.0, sin_theta)
    a = np.where(near, 1.0 - w, np.sin((1.0 - w) * theta) / safe)
    b = np.where(near, w, np.sin(w * theta) / safe)
    return normalise(a[:, None] * q0 + b[:, None] * q1)


def resample(
    t_s: F64,
    values: F64,
    query_s: F64,
    *,
    method: Method,
    cutoff_hz: float | None,
    quaternion: bool = False,
    gap_factor: float = DEFAULT_GAP_FACTOR,
) -> Resampled:
    """Read one stream (times ``t_s``, values (n, k)) at ``query_s``.

    ``cutoff_hz`` None skips the filter. Quaternion streams (k = 4, x y z w) are made
    sign-continuous, filtered component-wise and renormalised, then slerped.
    """
    values = np.asarray(values, dtype=np.float64)
    if values.ndim == 1:
        values = values[:, None]
    t, v = sort_samples(np.asarray(t_s, dtype=np.float64), values)
    query = np.asarray(query_s, dtype=np.float64)
    if t.size == 0:
        n = query.size
        return Resampled(
            values=np.zeros((n, v.shape[1])),
            uncovered=np.ones(n, dtype=bool),
            gap=np.zeros(n, dtype=bool),
        )
    max_gap_s = gap_factor * median_period_s(t) if t.size > 1 else np.inf
    uncovered = (query < t[0]) | (query > t[-1])
    gap = gap_mask(t, query, max_gap_s)
    if quaternion:
        v = continuous_quaternions(normalise(v))
    if method is Method.HOLD:
        out = hold_latest(t, v, query)
        return Resampled(values=out, uncovered=uncovered, gap=gap)
    if cutoff_hz is not None:
        v = lowpass(t, v, cutoff_hz, max_gap_s)
    out = slerp(t, v, query) if quaternion else interp_linear(t, v, query)
    return Resampled(values=out, uncovered=uncovered, gap=gap)
