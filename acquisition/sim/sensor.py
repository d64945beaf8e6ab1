"""The force/torque sensor under the tissue platform (an ATI Nano17 on a Net F/T box).

It measures the force the tool applies to the tissue, in the sensor frame (stage axes, origin
at the platform's centre ``SENSOR_DEPTH_M`` below the tissue's top surface), and the torque of
that force about its origin, ``r × F`` with ``r`` the contact point's offset. On top: white
noise of about 3 mN RMS per force axis (the Nano17 resolves about 1/320 N) and 20 µN·m per
torque axis, and a bias that wanders (a random walk, smoothed) by a few hundredths of a
newton over a two-minute clip, as a strain-gauge bridge does after taring. Status is 0
(healthy) throughout.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

F64 = npt.NDArray[np.float64]

FORCE_NOISE_N = 0.003
TORQUE_NOISE_NM = 2e-5
#: Bias random-walk scale: standard deviation after 120 s, N (torque: times 0.01 m).
BIAS_WANDER_N = 0.02


@dataclass(frozen=True)
class SensorReading:
    """Measured wrench at the sensor's sample instants."""

    force_n: F64
    torque_nm: F64


def contact_wrench_sensor(
    force_stage_n: F64, contact_point_stage_m: F64, sensor_origin_stage_m: F64
) -> tuple[F64, F64]:
    """True force (n, 3) and torque about the sensor origin (n, 3), sensor frame."""
    r = np.asarray(contact_point_stage_m) - np.asarray(sensor_origin_stage_m)
    force = np.asarray(force_stage_n, dtype=np.float64)
    return force.copy(), np.cross(r, force)


def moving_average(x: F64, size: int) -> F64:
    """The mean of each ``size``-sample window of ``x`` (n, k) along axis 0, centred as
    ``scipy.ndimage.uniform_filter1d(x, size, axis=0, mode="nearest")`` centres it (an even
    window reaches one sample further back), the ends padded with the first and last rows.
    By cumulative sums (equal to SciPy's to ~1e-12 relative), without importing
    ``scipy.ndimage`` (a third of a second of start-up)."""
    size = max(1, int(size))
    before, after = size // 2, size - 1 - size // 2
    padded = np.concatenate(
        [np.repeat(x[:1], before, axis=0), x, np.repeat(x[-1:], after, axis=0)], axis=0
    )
    sums = np.cumsum(padded, axis=0)
    sums = np.concatenate([np.zeros_like(sums[:1]), sums], axis=0)
    out: F64 = (sums[size:] - sums[:-size]) / size
    return out


def measure(
    rng: np.random.Generator,
    t_s: F64,
    true_force_n: F64,
    true_torque_nm: F64,
) -> SensorReading:
    """Add noise and a wandering bias to true wrenches sampled at ``t_s`` (n,)."""
    n = t_s.shape[0]
    dt = np.diff(t_s, prepend=t_s[:1])
    walk = rng.normal(0.0, 1.0, size=(n, 6)) * np.sqrt(np.maximum(dt, 0.0) / 120.0)[:, None]
    bias = np.cumsum(walk, axis=0) * BIAS_WANDER_N
    # Smooth the walk over about a second: a bridge's drift is thermal, not white.
    smooth = moving_average(bias, max(1, min(n, 1001)))
    smooth += rng.normal(0.0, 0.005, size=6) * np.array([1, 1, 1, 0.01, 0.01, 0.01])
    force = true_force_n + smooth[:, :3] + rng.normal(0.0, FORCE_NOISE_N, size=(n, 3))
    torque = true_torque_nm + smooth[:, 3:] * 0.01 + rng.normal(0.0, TORQUE_NOISE_NM, size=(n, 3))
    return SensorReading(force_n=force, torque_nm=torque)
