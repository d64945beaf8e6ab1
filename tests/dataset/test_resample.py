"""The resampler on signals whose answers are known."""

from __future__ import annotations

import numpy as np
import pytest

from dataset.resample import (
    Method,
    continuous_quaternions,
    default_cutoff_hz,
    hold_latest,
    lowpass,
    resample,
    slerp,
)

FPS = 30.0
T_FORCE = np.arange(0.0, 10.0, 0.001)  # 1 kHz
FRAMES = np.arange(1.0, 9.0, 1 / FPS) + 0.0123  # off the sample grid


def _interp(values: np.ndarray, t: np.ndarray = T_FORCE) -> np.ndarray:
    return resample(
        t, values, FRAMES, method=Method.INTERP, cutoff_hz=default_cutoff_hz(FPS)
    ).values[:, 0]


def test_sine_below_the_cutoff_passes_unchanged_and_in_phase() -> None:
    f_hz = 2.0
    out = _interp(np.sin(2 * np.pi * f_hz * T_FORCE))
    assert np.abs(out - np.sin(2 * np.pi * f_hz * FRAMES)).max() < 0.01


def test_sine_above_half_the_frame_rate_is_removed_not_aliased() -> None:
    f_hz = 41.0  # aliases to 11 Hz if sampled at 30 Hz unfiltered
    x = np.sin(2 * np.pi * f_hz * T_FORCE)
    assert np.abs(np.interp(FRAMES, T_FORCE, x)).max() > 0.5  # what no filter would give
    assert np.abs(_interp(x)).max() < 0.01


def test_step_stays_centred_zero_phase() -> None:
    step_s = 5.0
    x = (step_s <= T_FORCE).astype(float)
    frames = np.array([step_s - 0.5, step_s, step_s + 0.5])
    out = resample(T_FORCE, x, frames, method=Method.INTERP, cutoff_hz=12.0).values[:, 0]
    assert out[0] == pytest.approx(0.0, abs=1e-3)
    assert out[1] == pytest.approx(0.5, abs=0.02)  # a causal filter would still be near 0
    assert out[2] == pytest.approx(1.0, abs=1e-3)


def test_hold_gives_the_latest_sample_at_or_before_each_frame() -> None:
    t = np.array([0.0, 1.0, 2.0, 3.0])
    v = np.array([[10.0], [11.0], [12.0], [13.0]])
    q = np.array([0.5, 1.0, 1.999, 3.5])
    assert hold_latest(t, v, q)[:, 0].tolist() == [10.0, 11.0, 11.0, 13.0]
    res = resample(t, v, q, method=Method.HOLD, cutoff_hz=1.0)
    assert res.values[:, 0].tolist() == [10.0, 11.0, 11.0, 13.0]
    assert res.uncovered.tolist() == [False, False, False, True]


def test_frames_outside_the_span_are_flagged_and_held_not_extrapolated() -> None:
    t = np.arange(1.0, 2.0, 0.005)
    x = 3.0 * t  # a ramp: extrapolation would give 0 and 7.5
    res = resample(t, x, np.array([0.0, 1.5, 2.5]), method=Method.INTERP, cutoff_hz=None)
    assert res.uncovered.tolist() == [True, False, True]
    assert res.values[:, 0] == pytest.approx([3.0, 4.5, t[-1] * 3.0])


def test_gaps_are_flagged_and_not_filtered_across() -> None:
    t = np.concatenate([np.arange(0.0, 2.0, 0.001), np.arange(2.5, 4.0, 0.001)])
    x = np.where(t < 2.25, 1.0, -1.0)
    frames = np.array([1.0, 2.2, 3.0])
    res = resample(t, x, frames, method=Method.INTERP, cutoff_hz=12.0)
    assert res.gap.tolist() == [False, True, False]
    assert res.values[[0, 2], 0] == pytest.approx([1.0, -1.0], abs=1e-3)


def test_lowpass_leaves_streams_slower_than_the_cutoff() -> None:
    t = np.arange(0.0, 1.0, 0.1)  # 10 Hz: Nyquist 5 Hz < 12 Hz cut-off
    x = np.random.default_rng(0).normal(size=(t.size, 2))
    assert np.array_equal(lowpass(t, x, 12.0, 1.0), x)


def _quat_z(angle_rad: float) -> np.ndarray:
    return np.array([0.0, 0.0, np.sin(angle_rad / 2), np.cos(angle_rad / 2)])


def test_slerp_takes_the_short_way_across_the_sign_flip() -> None:
    a = _quat_z(np.deg2rad(170.0))
    b = _quat_z(np.deg2rad(-170.0))  # 20° further on; a·b < 0, the naive midpoint is 0°
    assert np.dot(a, b) < 0
    q = slerp(np.array([0.0, 1.0]), np.stack([a, b]), np.array([0.5]))[0]
    angle = 2 * np.arctan2(np.linalg.norm(q[:3]), abs(q[3]))
    assert np.rad2deg(angle) == pytest.approx(180.0, abs=1e-6)
    assert np.linalg.norm(q) == pytest.approx(1.0)


def test_slerp_quarter_points_follow_constant_angular_rate() -> None:
    a, b = _quat_z(0.0), _quat_z(np.deg2rad(80.0))
    q = slerp(np.array([0.0, 1.0]), np.stack([a, b]), np.array([0.25, 0.75]))
    expected = np.stack([_quat_z(np.deg2rad(20.0)), _quat_z(np.deg2rad(60.0))])
    assert q == pytest.approx(expected, abs=1e-12)


def test_quaternion_stream_through_the_filter_stays_unit_and_continuous() -> None:
    t = np.arange(0.0, 4.0, 0.005)
    angles = np.deg2rad(150.0) + np.deg2rad(60.0) * np.sin(2 * np.pi * 0.25 * t)
    q = np.stack([_quat_z(a) for a in angles])
    q[q[:, 3] < 0.3] *= -1.0  # the source flips sign on part of the path
    frames = np.arange(0.5, 3.5, 1 / FPS)
    out = resample(t, q, frames, method=Method.INTERP, cutoff_hz=12.0, quaternion=True).values
    expected = np.stack(
        [
            _quat_z(np.deg2rad(150.0) + np.deg2rad(60.0) * np.sin(2 * np.pi * 0.25 * f))
            for f in frames
        ]
    )
    dots = np.abs(np.einsum("ij,ij->i", out, expected))
    assert dots.min() > 1 - 1e-6  # same rotations
    assert np.linalg.norm(out, axis=1) == pytest.approx(1.0)
    cont = continuous_quaternions(q)
    assert np.einsum("ij,ij->i", cont[1:], cont[:-1]).min() > 0
