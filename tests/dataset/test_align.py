"""Clock fits against known clocks, and the whole alignment against the simulation's truth."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from dataset.align import (
    ClockFitError,
    _correlate_valid,
    _lower_hull,
    fit_clock,
    refine_offset_s,
)
from dataset.curate import curate_clip
from dataset.resample import lowpass
from schemas.dataset import CurationParameters
from schemas.features import SLICES
from schemas.manifest import Trim
from tests.dataset import fixtures_curation as fx


def _pairs(
    rng: np.random.Generator,
    *,
    offset_s: float,
    drift_ppm: float,
    n: int = 20_000,
    rate_hz: float = 1000.0,
    spike_probability: float = 0.01,
) -> tuple[np.ndarray, np.ndarray]:
    """(device time, receive time) with exponential delays and spikes, ClockTruth's model."""
    t = np.arange(n) / rate_hz
    device = offset_s + (1 + drift_ppm * 1e-6) * t
    delay = rng.exponential(4e-4, n)
    spikes = rng.random(n) < spike_probability
    delay[spikes] += rng.uniform(0.002, 0.05, int(spikes.sum()))
    return device, np.maximum.accumulate(t + delay)


@pytest.mark.parametrize(("offset_s", "drift_ppm"), [(32331.5, -13.6), (0.01, 45.0), (900.0, 0.0)])
def test_fit_recovers_offset_and_drift_despite_spikes(offset_s: float, drift_ppm: float) -> None:
    device, receive = _pairs(np.random.default_rng(1), offset_s=offset_s, drift_ppm=drift_ppm)
    fit = fit_clock("force_sensor", device, receive)
    assert fit.offset_s == pytest.approx(offset_s, abs=2e-5)
    assert fit.drift_ppm == pytest.approx(drift_ppm, abs=0.5)
    # Mapped device time lands on the true instant (the envelope leaves only the least delay).
    true_t = np.arange(device.size) / 1000.0
    assert np.abs(fit.to_host_s(device) - true_t).max() < 5e-5
    assert 0.0 < fit.residual_s < 1e-3  # the median delivery delay
    assert fit.max_residual_s > 2e-3  # a spike, which the envelope ignored


def test_least_squares_would_be_biased_by_delay_the_envelope_is_not() -> None:
    device, receive = _pairs(np.random.default_rng(2), offset_s=5.0, drift_ppm=10.0)
    ls_intercept = np.polyfit(device - device[0], receive, 1)[1]
    fit = fit_clock("psm", device, receive)
    assert abs(ls_intercept) > 3e-4  # least squares sits in the middle of the delays
    assert abs(fit.to_host_s(device[:1])[0]) < 5e-5


def test_perfect_clock_is_fitted_exactly() -> None:
    device = 100.0 + np.arange(50) * 0.005
    fit = fit_clock("psm", device, np.arange(50) * 0.005)
    assert fit.offset_s == pytest.approx(100.0, abs=1e-9)
    assert fit.drift_ppm == pytest.approx(0.0, abs=1e-6)


def test_fit_refuses_too_few_or_frozen_samples() -> None:
    with pytest.raises(ClockFitError, match="camera"):
        fit_clock("camera", np.array([1.0, 2.0]), np.array([1.0, 2.0]))
    with pytest.raises(ClockFitError, match="do not advance"):
        fit_clock("camera", np.ones(10), np.arange(10.0))


def test_refine_offset_finds_a_known_shift() -> None:
    rng = np.random.default_rng(3)
    t_sensor = np.arange(0, 20, 0.001)
    t_robot = np.arange(0, 20, 0.005)

    def force(t: np.ndarray) -> np.ndarray:
        fz = np.clip(np.sin(2 * np.pi * 0.4 * t) + 0.3 * np.sin(2 * np.pi * 1.3 * t), 0, None)
        return np.column_stack([0.1 * fz, 0.0 * fz, 2.0 * fz])

    shift = 0.0137  # the sensor's host times are 13.7 ms early
    sensor = force(t_sensor + shift) + rng.normal(0, 0.003, (t_sensor.size, 3))
    robot = 1.3 * force(t_robot) + [0.0, 0.0, 0.2] + rng.normal(0, 0.02, (t_robot.size, 3))
    found, corr = refine_offset_s(t_sensor, sensor, t_robot, robot)
    assert found == pytest.approx(shift, abs=5e-4)
    assert corr > 0.95


NAME = "C_M1_T1_01"


@pytest.fixture(scope="module")
def session6(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A 6 s simulated session (its truth: ``fx.simulated(NAME, 6.0)``)."""
    return fx.write_clip(tmp_path_factory.mktemp("align"), NAME, 6.0)


def test_curated_force_and_state_match_the_simulation_truth(session6: Path) -> None:
    """Known clocks (offsets of s to hours, drift of tens of ppm, delays with spikes): each
    curated row's instant is the frame's true exposure time, its force is the true contact
    force there and its pose the true tool pose there."""
    sim = fx.simulated(NAME, 6.0)
    path = session6
    # The camera's exposure-to-transfer latency comes from the session (the rig's calibration).
    result = curate_clip(path, CurationParameters(size=32), Trim())
    latency = float(sim.truth.parameters["camera_exposure_delay_s"])
    assert result.summary.clock_fit["camera"]["latency_s"] == pytest.approx(latency)
    table = result.table
    frame_index = np.asarray(table.column("frame_index").to_numpy())
    assert np.array_equal(frame_index, sim.camera.frame_index)
    true_t = sim.camera.t_s
    timing_error = np.asarray(table.column("timestamp").to_numpy()) - true_t
    print(
        f"frame timing error: mean {timing_error.mean() * 1e3:.3f} ms, max "
        f"{np.abs(timing_error).max() * 1e3:.3f} ms"
    )
    assert np.abs(timing_error).max() < 1e-3

    fit = result.summary.clock_fit
    for device, truth in sim.truth.clocks.items():
        assert fit[device]["offset_s"] == pytest.approx(truth.offset_s, abs=1e-3)

    # The truth through the same anti-alias filter, read at the true frame times.
    cutoff = 0.8 * 30.0 / 2
    truth_f = lowpass(sim.contact.t_s, sim.contact.force_n, cutoff, 1.0)
    expected = np.column_stack(
        [np.interp(true_t, sim.contact.t_s, truth_f[:, j]) for j in range(3)]
    )
    force = np.stack(table.column("force").to_numpy(zero_copy_only=False))
    # Sensor noise (3 mN) and its wandering bias (a few 10 mN) remain; timing errors would not:
    # 15 ms of lag costs several times this on the pressing axis.
    assert np.abs(force - expected).max() < 0.06
    lagged = np.column_stack(
        [np.interp(true_t + 0.015, sim.contact.t_s, truth_f[:, j]) for j in range(3)]
    )
    assert np.abs(force - lagged).max() > np.abs(force - expected).max()

    state = np.stack(table.column("state").to_numpy(zero_copy_only=False))
    tip = np.column_stack(
        [np.interp(true_t, sim.psm.t_s, sim.psm.tip_position_m[:, j]) for j in range(3)]
    )
    assert np.abs(state[:, SLICES["position"]] - tip).max() < 2e-4  # m


def test_without_the_camera_latency_frames_are_late_by_it(session6: Path) -> None:
    """A constant delay is invisible to any receive-time fit: it must come from calibration
    (here overridden to 0 on purpose)."""
    sim = fx.simulated(NAME, 6.0)
    path = session6
    result = curate_clip(path, CurationParameters(size=32), Trim(), camera_latency_s=0.0)
    late = np.asarray(result.table.column("timestamp").to_numpy()) - sim.camera.t_s
    latency = float(sim.truth.parameters["camera_exposure_delay_s"])
    assert np.median(late) == pytest.approx(latency, abs=1e-3)


def test_refined_force_offset_is_applied_and_recorded(session6: Path) -> None:
    path = session6  # long enough to hold a press
    plain = curate_clip(path, CurationParameters(size=16), Trim()).summary.clock_fit
    result = curate_clip(path, CurationParameters(refine_force_offset=True, size=16), Trim())
    fit = result.summary.clock_fit["force_sensor"]
    assert 0.9 <= fit["refine_correlation"] <= 1.0
    assert 0.0 < abs(fit["refined_shift_s"]) <= 0.1
    # The sensor's clock moved by the shift: its offset (device reading at host 0) changes.
    moved = (plain["force_sensor"]["offset_s"] - fit["offset_s"]) / fit["refined_shift_s"]
    assert moved == pytest.approx(1.0, rel=1e-3)


def _scipy_lower_hull(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """The lower hull as Qhull gives it (the reference the numpy hull replaced)."""
    from scipy.spatial import ConvexHull

    verts = ConvexHull(np.column_stack([x, y])).vertices  # counter-clockwise
    left = int(np.argmin(np.where(x[verts] == x[verts].min(), y[verts], np.inf)))
    right = int(np.argmin(np.where(x[verts] == x[verts].max(), y[verts], np.inf)))
    rolled = np.roll(verts, -left)
    return rolled[: int(np.nonzero(rolled == verts[right])[0][0]) + 1]


@pytest.mark.parametrize("seed", range(12))
def test_lower_hull_equals_qhulls(seed: int) -> None:
    rng = np.random.default_rng(seed)
    n = int(rng.integers(3, 3000))
    x = rng.uniform(0.0, 100.0, n)
    if seed % 2:
        x = np.sort(x)  # clock pairs arrive in device-time order
    if seed % 3 == 0:
        x = np.round(x)  # ties in x: the lowest of each end column ends the hull
    y = 1e-5 * x + rng.exponential(1e-3, n)
    got = _lower_hull(x, y)
    assert np.array_equal(got, _scipy_lower_hull(x, y))
    assert np.all(np.diff(x[got]) > 0)


def test_lower_hull_of_collinear_pairs_is_their_two_ends() -> None:
    x = np.array([3.0, 1.0, 2.0, 0.0, 4.0])
    assert _lower_hull(x, 2.0 * x + 1.0).tolist() == [3, 4]


def test_fft_correlation_equals_scipys_valid_mode() -> None:
    from scipy import signal

    rng = np.random.default_rng(4)
    for n, m in [(1000, 101), (20_000, 19_799), (7, 7)]:
        a, v = rng.standard_normal(n), rng.standard_normal(m)
        expected = signal.correlate(a, v, mode="valid", method="fft")
        got = _correlate_valid(a, v)
        assert got.shape == expected.shape
        np.testing.assert_allclose(got, expected, rtol=0, atol=1e-12 * np.abs(expected).max())
