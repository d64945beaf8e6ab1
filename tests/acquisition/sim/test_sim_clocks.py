"""Device clocks: device time against truth, sample grids, delivery delays."""

from __future__ import annotations

import numpy as np
import pytest

from acquisition.sim.clocks import DeviceClock, draw_clocks, ticks


def test_device_and_true_time_are_inverse() -> None:
    clock = DeviceClock(offset_s=1234.5, drift_ppm=40.0, delay_mean_s=3e-4, spike_probability=0.0)
    t = np.linspace(0.0, 120.0, 50)
    np.testing.assert_allclose(clock.true_time(clock.device_time(t)), t, atol=1e-9)
    # 40 ppm over two minutes is 4.8 ms of drift.
    assert clock.device_time(np.array([120.0]))[0] - 1234.5 - 120.0 == pytest.approx(4.8e-3)


def test_ticks_fall_on_the_device_grid() -> None:
    clock = DeviceClock(offset_s=17.0004, drift_ppm=-25.0, delay_mean_s=3e-4, spike_probability=0.0)
    k, t = ticks(clock, 200.0, 10.0)
    np.testing.assert_allclose(clock.device_time(t), k / 200.0, atol=1e-9)
    assert np.all(np.diff(k) == 1)
    assert t[0] >= 0.0 and t[-1] < 10.0
    assert abs(k.shape[0] - 2000) <= 1


def test_delays_are_non_negative_ordered_and_spiky() -> None:
    rng = np.random.default_rng(4)
    t = np.arange(20000) / 1000.0
    calm = DeviceClock(offset_s=0.0, drift_ppm=0.0, delay_mean_s=4e-4, spike_probability=0.0)
    received = calm.receive_times(rng, t)
    assert np.all(received >= t) and np.all(np.diff(received) >= 0.0)
    assert np.median(received - t) == pytest.approx(4e-4 * np.log(2), rel=0.3)
    spiky = DeviceClock(offset_s=0.0, drift_ppm=0.0, delay_mean_s=4e-4, spike_probability=0.01)
    late = spiky.receive_times(rng, t) - t
    assert late.max() > 2e-3
    camera = DeviceClock(0.5, 10.0, 1e-3, 0.0, fixed_delay_s=0.02)
    assert np.all(camera.receive_times(rng, t) - t >= 0.02)
    assert camera.truth().delay_mean_s == pytest.approx(0.021)


def test_drawn_clocks_are_in_the_documented_ranges() -> None:
    clocks = draw_clocks(np.random.default_rng(9), 1000.0)
    truths = clocks.truths()
    assert set(truths) == {"force_sensor", "psm", "camera"}
    for truth in truths.values():
        assert abs(truth.drift_ppm) <= 50.0
        assert truth.offset_s > 0.0
    assert truths["force_sensor"].offset_s == clocks.force_first_sequence / 1000.0
