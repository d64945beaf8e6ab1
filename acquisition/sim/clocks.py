"""Device clocks, sample instants and delivery delays against true host time.

Each device has its own clock (``schemas.session.ClockTruth``)::

    device_time_s = offset_s + (1 + drift_ppm·1e-6)·t        (t: true host time since start)

- The force sensor samples on its own oscillator: sample ``k`` is taken when its clock reads
  ``ft_sequence_k / rate``, so its device time *is* its sample counter over its rate.
- The dVRK stamps each 200 Hz sample with seconds since it started (hundreds to thousands of
  seconds at session start); its servo loop ticks on its own clock with a little jitter.
- The camera exposes at 30 Hz on its own clock with jitter; it stamps the exposure's middle,
  and the frame reaches the host after the exposure and read-out delay plus transfer.

Delivery delay: a base delay (exponential, mean 0.1-1 ms) plus, with a small probability per
sample, a spike of 2-10 ms; queues keep order, so a late sample delays those behind it
(``receive_k = max(t_k + delay_k, receive_{k-1})``). All delays are ≥ 0.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from schemas.session import ClockTruth

F64 = npt.NDArray[np.float64]
I64 = npt.NDArray[np.int64]


@dataclass(frozen=True)
class DeviceClock:
    """One device's clock and delivery path."""

    offset_s: float
    drift_ppm: float
    delay_mean_s: float
    """Mean of the exponential base delay (transfer only)."""
    spike_probability: float
    fixed_delay_s: float = 0.0
    """A constant delay before transfer (the camera's exposure and read-out), s."""

    @property
    def rate_factor(self) -> float:
        """Device seconds per true second."""
        return 1.0 + self.drift_ppm * 1e-6

    def device_time(self, t_s: F64) -> F64:
        """Device clock reading at true times ``t_s`` (s since session start)."""
        return self.offset_s + self.rate_factor * np.asarray(t_s, dtype=np.float64)

    def true_time(self, device_s: F64) -> F64:
        """True time at which the device clock reads ``device_s``."""
        return (np.asarray(device_s, dtype=np.float64) - self.offset_s) / self.rate_factor

    def truth(self) -> ClockTruth:
        """The clock for ``SimulationTruth.clocks`` (delay mean includes the fixed delay)."""
        return ClockTruth(
            offset_s=self.offset_s,
            drift_ppm=self.drift_ppm,
            delay_mean_s=self.fixed_delay_s + self.delay_mean_s,
            delay_spike_probability=self.spike_probability,
        )

    def receive_times(self, rng: np.random.Generator, t_s: F64) -> F64:
        """True host times (s) at which samples taken at ``t_s`` reach the host."""
        n = t_s.shape[0]
        delay = np.asarray(rng.exponential(self.delay_mean_s, size=n), dtype=np.float64)
        delay += self.fixed_delay_s
        spikes = rng.random(n) < self.spike_probability
        delay[spikes] += rng.uniform(0.002, 0.010, size=int(np.count_nonzero(spikes)))
        received: F64 = np.maximum.accumulate(t_s + delay)
        return received


@dataclass(frozen=True)
class ClockSet:
    """The three device clocks of one clip."""

    force_sensor: DeviceClock
    psm: DeviceClock
    camera: DeviceClock
    force_first_sequence: int
    """The force sensor's sample counter at the session start."""

    def truths(self) -> dict[str, ClockTruth]:
        """``SimulationTruth.clocks``."""
        return {
            "force_sensor": self.force_sensor.truth(),
            "psm": self.psm.truth(),
            "camera": self.camera.truth(),
        }


def draw_clocks(rng: np.random.Generator, force_rate_hz: float) -> ClockSet:
    """One clip's clocks: offsets from ms to thousands of s, drifts of tens of ppm."""
    first_sequence = int(rng.integers(10_000, 50_000_000))
    return ClockSet(
        force_sensor=DeviceClock(
            offset_s=first_sequence / force_rate_hz,
            drift_ppm=float(rng.uniform(-50.0, 50.0)),
            delay_mean_s=float(rng.uniform(1e-4, 5e-4)),
            spike_probability=float(rng.uniform(5e-4, 2e-3)),
        ),
        psm=DeviceClock(
            offset_s=float(rng.uniform(30.0, 3000.0)),
            drift_ppm=float(rng.uniform(-30.0, 30.0)),
            delay_mean_s=float(rng.uniform(2e-4, 1e-3)),
            spike_probability=float(rng.uniform(1e-3, 5e-3)),
        ),
        camera=DeviceClock(
            offset_s=float(rng.uniform(0.005, 20.0)),
            drift_ppm=float(rng.uniform(-40.0, 40.0)),
            delay_mean_s=float(rng.uniform(5e-4, 2e-3)),
            spike_probability=float(rng.uniform(2e-3, 1e-2)),
            fixed_delay_s=float(rng.uniform(0.010, 0.025)),
        ),
        force_first_sequence=first_sequence,
    )


def ticks(
    clock: DeviceClock,
    rate_hz: float,
    clip_seconds: float,
    rng: np.random.Generator | None = None,
    jitter_s: float = 0.0,
) -> tuple[I64, F64]:
    """Sample indices on the device's own grid and their true times within ``[0, clip_seconds)``.

    Index ``k`` is the number of periods on the device clock (``device_time ≈ k / rate_hz``);
    with ``jitter_s`` > 0 each instant moves by Gaussian jitter (device time follows it).
    """
    first = int(np.ceil(clock.device_time(np.zeros(1))[0] * rate_hz - 1e-9))
    last = int(np.floor(clock.device_time(np.array([clip_seconds]))[0] * rate_hz))
    k = np.arange(first, last + 1, dtype=np.int64)
    t = clock.true_time(k / rate_hz)
    if rng is not None and jitter_s > 0.0:
        t = t + rng.normal(0.0, jitter_s, size=t.shape[0])
    keep = (t >= 0.0) & (t < clip_seconds)
    return k[keep], t[keep]
