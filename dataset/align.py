"""Mapping a device's clock onto the host clock (``docs/design.md``, "Alignment").

Each sample gives a pair (device time, host receive time). The host receives a sample at its
true instant plus a non-negative delivery delay, so every pair lies on or above the line
``host = a + b · device`` that maps the device clock to host time. The fit is that line's lower
envelope: the supporting line of the pairs' lower convex hull that minimises the total delay
(the linear programme ``min Σ (host_i − a − b·device_i)`` subject to all delays ≥ 0). Delay
spikes lie above the envelope and cannot pull it; the fit is biased only by the smallest delays.

Host times here are seconds since the session start (``SessionInfo.start_time_ns``).

``align_clip`` applies the fits to one clip: every stream mapped onto the host clock (device
times where a stream has them, receive times otherwise), resampled at the camera frames'
instants, with the quality flags of contract 4.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np
import numpy.typing as npt

from dataset.errors import DatasetError
from dataset.features import assemble_state, flatten_jacobian, joints_with_jaw
from dataset.resample import Method, Resampled, default_cutoff_hz, median_period_s, resample
from schemas import topics
from schemas.ati import RDT_STATUS_ERROR_BIT
from schemas.dataset import CurationParameters, QualityFlag
from schemas.filters import butter_sos, sosfiltfilt
from schemas.session import SessionInfo
from sessions.arrays import JointArrays, SessionArrays

F64 = npt.NDArray[np.float64]
I64 = npt.NDArray[np.int64]

#: Low-pass applied to both force magnitudes before cross-correlating them, Hz.
REFINE_CUTOFF_HZ = 20.0
#: Fewest pairs a clock fit accepts.
MIN_FIT_SAMPLES = 3
#: Least correlation between sensor and robot force for ``--refine-offset`` to move the clock.
MIN_REFINE_CORRELATION = 0.9
#: Joints each joint-state topic carries (the dVRK's order, ``schemas.topics``).
JOINT_COUNTS: dict[str, int] = {
    topics.PSM_MEASURED_JS: len(topics.PSM_JOINT_NAMES),
    topics.PSM_SETPOINT_JS: len(topics.PSM_JOINT_NAMES),
    topics.JAW_MEASURED_JS: len(topics.JAW_JOINT_NAMES),
    topics.JAW_SETPOINT_JS: len(topics.JAW_JOINT_NAMES),
}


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
    """Indices of the lower convex hull's vertices, left to right (strict: points on an edge
    are not vertices; of points sharing the least or greatest x, the lowest ends the hull).

    Quickhull on the lower side, vectorised per edge: the points below the chord of an edge
    are the only ones that can still be vertices, and the furthest below it is one. Clock
    pairs lie almost all above the first chord, so the work is a few passes over few points.
    Collinear pairs (a perfect clock) give the two ends.
    """
    order = np.lexsort((y, x))
    xs, ys = x[order], y[order]
    last = int(np.searchsorted(xs, xs[-1], side="left"))
    vertices = [0]
    # Edges still to split, right to left on the stack so vertices come out left to right:
    # (left end, right end, indices of the points strictly below their chord).
    stack = [(0, last, np.arange(1, last))]
    while stack:
        i, j, candidates = stack.pop()
        dx, dy = xs[j] - xs[i], ys[j] - ys[i]
        cross = dx * (ys[candidates] - ys[i]) - dy * (xs[candidates] - xs[i])
        below = candidates[cross < 0]
        if below.size == 0:
            vertices.append(j)
            continue
        k = int(below[np.argmin(cross[cross < 0])])
        stack.append((k, j, below))
        stack.append((i, k, below))
    return np.asarray(order[vertices], dtype=np.intp)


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


def _correlate_valid(a: F64, v: F64) -> F64:
    """``c[m] = Σ_n a[m + n]·v[n]`` for every m where ``v`` lies within ``a`` (numpy's and
    scipy's "valid" correlation), by FFT: len(a) − len(v) + 1 values."""
    nfft = 1 << (a.size + v.size - 2).bit_length()  # ≥ the full correlation's length
    full = np.fft.irfft(np.fft.rfft(a, nfft) * np.fft.rfft(v[::-1], nfft), nfft)
    return np.asarray(full[v.size - 1 : a.size], dtype=np.float64)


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
    sos = butter_sos(4, REFINE_CUTOFF_HZ / (grid_hz / 2))
    s = sosfiltfilt(sos, s)
    r = sosfiltfilt(sos, r)
    s = s - s.mean()
    r = r - r.mean()
    # Every lag compares the same stretch of the robot's signal (no shrinking overlap, which
    # would pull the peak towards zero lag).
    max_lag = round(max_lag_s * grid_hz)
    inner = r[max_lag : r.size - max_lag]
    # Offset m of the sensor's window is lag max_lag − m (FFT correlation; window energies
    # from a running sum).
    num = _correlate_valid(s, inner)[::-1]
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


# -- one clip ---------------------------------------------------------------------------------


@dataclass(frozen=True)
class StreamTimes:
    """One stream's sample instants on the host clock (s since the session start)."""

    host_s: F64
    source: Literal["device", "receive"]


def _receive_s(log_time_ns: I64, start_ns: int) -> F64:
    return np.asarray((log_time_ns - start_ns) / 1e9, dtype=np.float64)


def _fit_device(
    device: str, device_time_s: F64, log_time_ns: I64, start_ns: int
) -> ClockFit | None:
    # Samples without a device time (an imported bag's zero stamps) are left out of the fit;
    # a stream with none at all is timed by its receive times.
    if not np.any(np.isfinite(device_time_s)):
        return None
    try:
        return fit_clock(device, device_time_s, _receive_s(log_time_ns, start_ns))
    except ClockFitError:
        return None


def _times(
    fit: ClockFit | None, device_time_s: F64, log_time_ns: I64, start_ns: int
) -> StreamTimes:
    """Mapped device times where the stream has any (NaN for a sample without one: curation
    leaves it out), else receive times."""
    if fit is not None and np.any(np.isfinite(device_time_s)):
        return StreamTimes(fit.to_host_s(device_time_s), "device")
    return StreamTimes(_receive_s(log_time_ns, start_ns), "receive")


@dataclass(frozen=True)
class AlignedClip:
    """A clip's streams read at each camera frame (all frames, before trimming)."""

    frame_host_s: F64
    state: npt.NDArray[np.float32]
    force: npt.NDArray[np.float32]
    torque: npt.NDArray[np.float32]
    jacobian: npt.NDArray[np.float32]
    flags: npt.NDArray[np.int32]
    clock_fit: dict[str, dict[str, float]]
    fps: float


def _device_fits(
    arrays: SessionArrays, info: SessionInfo, camera_latency_s: float | None
) -> tuple[dict[str, ClockFit | None], dict[str, float]]:
    """Each device's clock fit (None: it sends no device times), less its constant latency,
    and that latency (s) per device."""
    start_ns = info.start_time_ns
    cam = arrays.camera
    latency = {d: float(info.latency_s.get(d, 0.0)) for d in ("force_sensor", "psm", "camera")}
    if camera_latency_s is not None:
        latency["camera"] = camera_latency_s
    raw_fits: dict[str, ClockFit | None] = {
        "force_sensor": _fit_device(
            "force_sensor", arrays.force.device_time_s, arrays.force.log_time_ns, start_ns
        ),
        "psm": _fit_device(
            "psm", arrays.measured_js.device_time_s, arrays.measured_js.log_time_ns, start_ns
        ),
        "camera": _fit_device("camera", cam.device_time_s, cam.log_time_ns, start_ns),
    }
    fits = {d: None if f is None else f.shifted(-latency[d]) for d, f in raw_fits.items()}
    return fits, latency


def _frame_times(
    arrays: SessionArrays, cam_fit: ClockFit | None, latency_s: float, start_ns: int
) -> F64:
    """The camera frames' host instants (s since the session start): mapped device times, a
    frame without one placed by its receive time less the camera's latency."""
    cam = arrays.camera
    receive_t = _receive_s(cam.log_time_ns, start_ns) - latency_s
    if cam_fit is None:
        return receive_t
    frame_t = cam_fit.to_host_s(cam.device_time_s)
    out: F64 = np.where(np.isfinite(frame_t), frame_t, receive_t)
    return out


def _refined_force_fit(
    arrays: SessionArrays, force_fit: ClockFit, psm_fit: ClockFit | None, start_ns: int
) -> tuple[ClockFit, dict[str, float]]:
    """The force sensor's fit moved by the cross-correlation of its force with the dVRK's
    wrench estimate (not moved where they correlate too little), and what was found."""
    f, pw = arrays.force, arrays.psm_wrench
    ft = _times(force_fit, f.device_time_s, f.log_time_ns, start_ns).host_s
    pt = _times(psm_fit, pw.device_time_s, pw.log_time_ns, start_ns).host_s
    fok, pok = np.isfinite(ft), np.isfinite(pt)
    shift, corr = refine_offset_s(ft[fok], f.force_n[fok], pt[pok], pw.force_n[pok])
    if corr < MIN_REFINE_CORRELATION:
        shift = 0.0  # the robot's estimate does not follow the sensor well enough to trust
    refined = force_fit.shifted(shift)
    return refined, {**refined.summary(), "refined_shift_s": shift, "refine_correlation": corr}


@dataclass(frozen=True)
class _FrameReader:
    """Reads streams at the camera frames' host instants ``frame_t`` (s since ``start_ns``)."""

    start_ns: int
    frame_t: F64
    method: Method
    cutoff_hz: float | None

    def at(
        self,
        fit: ClockFit | None,
        arr_times: tuple[F64, I64],
        values: F64,
        valid: npt.NDArray[np.bool_] | None = None,
        *,
        quaternion: bool = False,
    ) -> Resampled:
        """``values`` (device times, receive times) read at the frames, leaving out samples
        that are invalid or not finite (a field the source never sends reads as zero)."""
        t = _times(fit, arr_times[0], arr_times[1], self.start_ns).host_s
        v = np.array(values, dtype=np.float64).reshape(t.size, -1)
        v[:, ~np.any(np.isfinite(v), axis=0)] = 0.0  # a field the source never sends
        keep = np.all(np.isfinite(v), axis=1) & np.isfinite(t)
        if valid is not None:
            keep &= valid
        return resample(
            t[keep],
            v[keep],
            self.frame_t,
            method=self.method,
            cutoff_hz=self.cutoff_hz,
            quaternion=quaternion,
        )

    def joints(
        self, fit: ClockFit | None, js: JointArrays, topic: str
    ) -> tuple[Resampled, Resampled, Resampled]:
        """One joint-state topic's position, velocity and effort read at the frames."""
        tt = (js.device_time_s, js.log_time_ns)
        width = JOINT_COUNTS[topic]
        return (
            self.at(fit, tt, _width(js.position, width), js.valid),
            self.at(fit, tt, _width(js.velocity, width), js.valid),
            self.at(fit, tt, _width(js.effort, width), js.valid),
        )


def _read_psm(
    reader: _FrameReader, psm_fit: ClockFit | None, arrays: SessionArrays, clip: str
) -> tuple[npt.NDArray[np.float32], Resampled, list[Resampled]]:
    """The dVRK's streams at the frames: the state vector, the Jacobian, and every stream read
    (for the quality flags)."""
    at = reader.at
    mq, mv, me = reader.joints(psm_fit, arrays.measured_js, topics.PSM_MEASURED_JS)
    sq, _sv, se = reader.joints(psm_fit, arrays.setpoint_js, topics.PSM_SETPOINT_JS)
    jq, jv, je = reader.joints(psm_fit, arrays.jaw_measured_js, topics.JAW_MEASURED_JS)
    jsq, _jsv, jse = reader.joints(psm_fit, arrays.jaw_setpoint_js, topics.JAW_SETPOINT_JS)
    pose = arrays.pose
    ptimes = (pose.device_time_s, pose.log_time_ns)
    pos = at(psm_fit, ptimes, pose.position_m, pose.valid)
    quat = at(psm_fit, ptimes, pose.orientation_xyzw, pose.valid, quaternion=True)
    tw = arrays.twist
    ttimes = (tw.device_time_s, tw.log_time_ns)
    lin = at(psm_fit, ttimes, tw.linear_mps, tw.valid)
    ang = at(psm_fit, ttimes, tw.angular_radps, tw.valid)
    pw = arrays.psm_wrench
    wtimes = (pw.device_time_s, pw.log_time_ns)
    psm_f = at(psm_fit, wtimes, pw.force_n)
    psm_t = at(psm_fit, wtimes, pw.torque_nm)
    jac = arrays.jacobian
    jacobian = at(psm_fit, (jac.device_time_s, jac.log_time_ns), jac.data, jac.valid)
    state = assemble_state(
        {
            "position": pos.values,
            "orientation": quat.values,
            "linear_velocity": lin.values,
            "angular_velocity": ang.values,
            "joint_position": joints_with_jaw(mq.values, jq.values),
            "joint_velocity": joints_with_jaw(mv.values, jv.values),
            "joint_effort": joints_with_jaw(me.values, je.values),
            "joint_position_desired": joints_with_jaw(sq.values, jsq.values),
            "joint_effort_desired": joints_with_jaw(se.values, jse.values),
            "psm_force": psm_f.values,
            "psm_torque": psm_t.values,
        },
        clip=clip,
    )
    parts = [mq, mv, me, sq, se, jq, jv, je, jsq, jse, pos, quat, lin, ang, psm_f, psm_t]
    return state, jacobian, [*parts, jacobian]


def _quality_flags(
    arrays: SessionArrays, force: Resampled, torque: Resampled, psm_parts: list[Resampled]
) -> npt.NDArray[np.int32]:
    """Contract 4's flags per frame: force or dVRK gaps and uncovered frames, camera drops."""
    cam = arrays.camera
    flags = np.zeros(force.values.shape[0], dtype=np.int32)
    flags[force.gap | torque.gap] |= QualityFlag.FORCE_GAP
    flags[force.uncovered | torque.uncovered] |= QualityFlag.FORCE_UNCOVERED
    flags[np.logical_or.reduce([p.gap for p in psm_parts])] |= QualityFlag.PSM_GAP
    flags[np.logical_or.reduce([p.uncovered for p in psm_parts])] |= QualityFlag.PSM_UNCOVERED
    jumps = np.concatenate([[False], np.diff(cam.frame_index) > 1])
    flags[(cam.dropped_before > 0) | jumps] |= QualityFlag.CAMERA_DROP
    return flags


def align_clip(
    arrays: SessionArrays,
    info: SessionInfo,
    params: CurationParameters,
    camera_latency_s: float | None = None,
) -> AlignedClip:
    """Fit the clocks, then resample every stream at the camera frames' host instants.

    Each device's known constant latency (``SessionInfo.latency_s``, e.g. the camera's exposure
    and read-out before transfer, measured once per rig) is subtracted from its mapped times:
    no receive-time fit can tell a constant delay from a clock offset. ``camera_latency_s``
    overrides the session's value for the camera.
    """
    start_ns = info.start_time_ns
    fits, latency = _device_fits(arrays, info, camera_latency_s)
    frame_t = _frame_times(arrays, fits["camera"], latency["camera"], start_ns)
    fps = 1.0 / median_period_s(np.sort(frame_t)) if frame_t.size > 1 else 30.0
    cutoff = params.cutoff_hz if params.cutoff_hz is not None else default_cutoff_hz(fps)
    reader = _FrameReader(start_ns, frame_t, Method(params.method), cutoff)
    force_fit = fits["force_sensor"]
    psm_fit = fits["psm"]
    summary = {
        d: {**(f.summary() if f is not None else {}), "latency_s": latency[d]}
        for d, f in fits.items()
    }
    if params.refine_force_offset and force_fit is not None:
        force_fit, refined = _refined_force_fit(arrays, force_fit, psm_fit, start_ns)
        summary["force_sensor"] = {**summary["force_sensor"], **refined}
    f = arrays.force
    sensor_ok = (f.status < 0) | ((f.status & RDT_STATUS_ERROR_BIT) == 0)  # -1: no status word
    force = reader.at(force_fit, (f.device_time_s, f.log_time_ns), f.force_n, sensor_ok)
    torque = reader.at(force_fit, (f.device_time_s, f.log_time_ns), f.torque_nm, sensor_ok)
    state, jacobian, psm_parts = _read_psm(reader, psm_fit, arrays, info.clip.name)
    jac_values = jacobian.values.reshape(-1, 6, 6)
    return AlignedClip(
        frame_host_s=frame_t,
        state=np.nan_to_num(state),
        force=np.nan_to_num(force.values).astype(np.float32),
        torque=np.nan_to_num(torque.values).astype(np.float32),
        jacobian=np.nan_to_num(flatten_jacobian(jac_values)),
        flags=_quality_flags(arrays, force, torque, psm_parts),
        clock_fit=summary,
        fps=float(fps),
    )


def _width(values: F64, width: int) -> F64:
    """Values as (n, width): missing columns (an empty field) become NaN, extras are cut."""
    v = np.asarray(values, dtype=np.float64)
    v = v.reshape(v.shape[0], -1)
    if v.shape[1] >= width:
        return v[:, :width]
    out = np.full((v.shape[0], width), np.nan)
    out[:, : v.shape[1]] = v
    return out
