"""Curation of streams whose device clock is missing on some samples or on all of them (an
imported bag's zero header stamps)."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np

from dataset.curate import align_clip
from schemas.dataset import CurationParameters
from sessions.arrays import SessionArrays
from sessions.reader import SessionReader

SESSION = Path(__file__).resolve().parents[1] / "fixtures" / "sessions" / "C_M1_T1_02.mcap"
PARAMS = CurationParameters(size=32)


def _load() -> tuple[SessionArrays, object]:
    with SessionReader(SESSION) as r:
        return r.read_arrays(images=False), r.info


def test_samples_without_device_time_are_left_out_and_the_clock_still_fitted() -> None:
    arrays, info = _load()
    base = align_clip(arrays, info, PARAMS)  # type: ignore[arg-type]
    js = arrays.measured_js
    dt = js.device_time_s.copy()
    dt[::7] = np.nan  # every 7th sample without a stamp
    edited = dataclasses.replace(arrays, measured_js=dataclasses.replace(js, device_time_s=dt))
    got = align_clip(edited, info, PARAMS)  # type: ignore[arg-type]
    assert got.clock_fit["psm"]["samples"] == np.count_nonzero(np.isfinite(dt))
    assert np.all(np.isfinite(got.state))
    np.testing.assert_allclose(
        got.clock_fit["psm"]["offset_s"], base.clock_fit["psm"]["offset_s"], atol=1e-3
    )
    # Leaving out one sample in seven barely moves the low-passed, interpolated joints (the
    # filter sees a slightly uneven rate: a few 1e-4 rad).
    np.testing.assert_allclose(got.state[:, 13:19], base.state[:, 13:19], atol=1e-3)


def test_a_stream_without_any_device_time_uses_receive_times() -> None:
    arrays, info = _load()
    f = arrays.force
    edited = dataclasses.replace(
        arrays, force=dataclasses.replace(f, device_time_s=np.full_like(f.device_time_s, np.nan))
    )
    base = align_clip(arrays, info, PARAMS)  # type: ignore[arg-type]
    got = align_clip(edited, info, PARAMS)  # type: ignore[arg-type]
    assert "offset_s" not in got.clock_fit["force_sensor"]
    np.testing.assert_allclose(got.force, base.force, atol=0.02)
