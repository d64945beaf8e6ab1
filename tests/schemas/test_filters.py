"""The numpy Butterworth design and zero-phase filter give scipy's numbers (scipy is the
reference here only): coefficients, steady states, and outputs on random, step and short
inputs along any axis, across block boundaries."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import signal

from schemas import filters

ORDERS = range(1, 9)
CUTOFFS = (0.002, 0.024, 0.1, 0.3, 0.5, 0.8, 0.97)


@pytest.mark.parametrize("order", ORDERS)
@pytest.mark.parametrize("cutoff", CUTOFFS)
def test_design_equals_scipy(order: int, cutoff: float) -> None:
    expected = signal.butter(order, cutoff, btype="low", output="sos")
    got = filters.butter_sos(order, cutoff)
    assert got.shape == expected.shape
    np.testing.assert_allclose(got, expected, rtol=0, atol=1e-12)
    np.testing.assert_allclose(filters.sosfilt_zi(got), signal.sosfilt_zi(expected), rtol=1e-10)


def test_design_with_a_sample_rate_and_unity_dc_gain() -> None:
    got = filters.butter_sos(4, 5.0, fs=173.0)
    np.testing.assert_allclose(
        got, signal.butter(4, 5.0, fs=173.0, output="sos"), rtol=0, atol=1e-12
    )
    gain = np.prod(got[:, :3].sum(axis=1) / got[:, 3:].sum(axis=1))
    assert gain == pytest.approx(1.0, abs=1e-12)


@pytest.mark.parametrize(("order", "cutoff"), [(0, 0.1), (4, 0.0), (4, 1.0), (2, -0.3)])
def test_design_refuses_impossible_filters(order: int, cutoff: float) -> None:
    with pytest.raises(ValueError, match=r"order|cut-off"):
        filters.butter_sos(order, cutoff)


def _close(got: np.ndarray, expected: np.ndarray) -> None:
    assert got.shape == expected.shape
    scale = float(np.abs(expected).max())
    assert float(np.abs(got - expected).max()) <= 1e-10 * scale


@pytest.mark.parametrize(("order", "cutoff"), [(4, 0.024), (4, 0.3), (3, 0.1), (1, 0.2)])
@pytest.mark.parametrize("n", [300, filters.BLOCK * 5 - 54, filters.BLOCK * 5 - 53, 20_011])
def test_random_inputs_equal_scipy_along_each_axis(order: int, cutoff: float, n: int) -> None:
    sos = signal.butter(order, cutoff, output="sos")
    rng = np.random.default_rng(n + order)
    one = rng.standard_normal(n)
    _close(filters.sosfiltfilt(sos, one), signal.sosfiltfilt(sos, one))
    columns = rng.standard_normal((n, 6))
    _close(
        filters.sosfiltfilt(sos, columns, axis=0, padlen=27),
        signal.sosfiltfilt(sos, columns, axis=0, padtype="odd", padlen=27),
    )
    cube = rng.standard_normal((2, n, 3))
    _close(filters.sosfiltfilt(sos, cube, axis=1), signal.sosfiltfilt(sos, cube, axis=1))


def test_a_step_settles_to_its_level_and_equals_scipy() -> None:
    sos = filters.butter_sos(4, 0.05)
    step = np.where(np.arange(2000) < 1000, -3.0, 5.0)
    got = filters.sosfiltfilt(sos, step)
    _close(got, signal.sosfiltfilt(sos, step))
    # Zero phase: symmetric about the step; the steady-state start leaves the ends flat.
    assert got[0] == pytest.approx(-3.0, abs=1e-9)
    assert got[-1] == pytest.approx(5.0, abs=1e-9)
    assert got[999] + got[1000] == pytest.approx(2.0, abs=1e-9)


@pytest.mark.parametrize(("order", "padlen"), [(4, None), (3, None), (4, 27), (4, 0), (2, 5)])
def test_inputs_just_longer_than_the_padding_equal_scipy(order: int, padlen: int | None) -> None:
    sos = signal.butter(order, 0.2, output="sos")
    edge = filters.default_padlen(sos) if padlen is None else padlen
    x = np.random.default_rng(order).standard_normal((edge + 1, 2))
    _close(
        filters.sosfiltfilt(sos, x, axis=0, padlen=padlen),
        signal.sosfiltfilt(sos, x, axis=0, padlen=padlen),
    )


def test_default_padding_is_scipys() -> None:
    assert filters.default_padlen(filters.butter_sos(4, 0.1)) == 15
    # An odd order's first-order section has no third tap.
    assert filters.default_padlen(filters.butter_sos(3, 0.1)) == 12
    x = np.ones(12)
    with pytest.raises(ValueError, match="greater than padlen, which is 12"):
        filters.sosfiltfilt(filters.butter_sos(3, 0.1), x)
    with pytest.raises(ValueError):
        signal.sosfiltfilt(signal.butter(3, 0.1, output="sos"), x)


def test_two_minutes_at_1khz_equal_scipy() -> None:
    sos = filters.butter_sos(4, 12.0, fs=1000.0)
    x = np.cumsum(np.random.default_rng(7).standard_normal((120_000, 6)), axis=0)
    _close(
        filters.sosfiltfilt(sos, x, axis=0, padlen=27),
        signal.sosfiltfilt(sos, x, axis=0, padlen=27),
    )
