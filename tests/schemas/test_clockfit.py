"""The running clock fit against curation's whole-clip fit (``dataset.align.fit_clock``)."""

from __future__ import annotations

import numpy as np
import pytest

from dataset.align import fit_clock
from schemas.clockfit import RunningClockFit


def _pairs(n: int, drift_ppm: float, offset_s: float, seed: int) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    device = np.arange(n) * 0.005 + 100.0
    true_host = (device - offset_s) / (1.0 + drift_ppm * 1e-6)
    delay = rng.exponential(0.0005, n) + np.where(rng.random(n) < 0.02, 0.02, 0.0)
    return device, true_host + delay


@pytest.mark.parametrize("drift_ppm", [-80.0, 0.0, 150.0])
def test_running_fit_ends_where_the_whole_clip_fit_is(drift_ppm: float) -> None:
    device, host = _pairs(4000, drift_ppm, 100.0, seed=1)
    running = RunningClockFit()
    for d, h in zip(device, host, strict=True):
        running.add(float(d), float(h))
    offline = fit_clock("psm", device, host)
    probe = device[[0, 2000, -1]]
    online_host = np.array([running.to_host_s(float(d)) for d in probe])
    np.testing.assert_allclose(online_host, offline.to_host_s(probe), atol=1e-9)


def test_running_fit_stays_under_every_pair_and_near_the_truth_as_it_goes() -> None:
    device, host = _pairs(2000, 120.0, 100.0, seed=2)
    running = RunningClockFit()
    true = (device - 100.0) / (1.0 + 120e-6)
    worst = 0.0
    for i, (d, h) in enumerate(zip(device, host, strict=True)):
        running.add(float(d), float(h))
        mapped = running.to_host_s(float(d))
        assert mapped <= h + 1e-12  # a lower envelope: no pair lies below it
        if i > 400:  # past the slope's minimum span
            worst = max(worst, abs(mapped - true[i]))
    assert worst < 0.001  # within a millisecond of the true instant all along


def test_pure_offset_until_the_span_is_reached_and_out_of_order_pairs_ignored() -> None:
    running = RunningClockFit(min_span_s=1.0)
    running.add(10.0, 0.5)
    running.add(10.1, 0.62)
    running.add(10.05, 0.3)  # goes backwards: ignored
    fit = running.fit()
    assert fit.slope == 1.0 and running.out_of_order == 1
    assert fit.to_host_s(10.0) == pytest.approx(0.5)
    with pytest.raises(ValueError, match="no pairs"):
        RunningClockFit().fit()
