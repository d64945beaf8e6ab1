"""Statistics that merge exactly."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from dataset.stats import RunningStats, merge_all


def test_merged_parts_equal_the_direct_computation() -> None:
    rng = np.random.default_rng(0)
    x = rng.normal(5.0, 3.0, (1000, 4)) * [1, 10, 1e-3, 1e3]
    cuts = [0, 7, 300, 301, 650, 1000]
    parts = [RunningStats.of(x[a:b]) for a, b in itertools.pairwise(cuts)]
    merged = merge_all(parts, 4)
    assert merged.count == 1000
    assert merged.mean == pytest.approx(x.mean(axis=0), rel=1e-12)
    assert merged.std == pytest.approx(x.std(axis=0), rel=1e-10)
    assert merged.min.tolist() == x.min(axis=0).tolist()
    assert merged.max.tolist() == x.max(axis=0).tolist()


def test_empty_parts_do_not_change_a_merge() -> None:
    x = np.arange(12.0).reshape(4, 3)
    s = RunningStats.of(x)
    assert merge_all([RunningStats.empty(3), s, RunningStats.of(np.zeros((0, 3)))], 3) is s


def test_feature_stats_round_trip_keeps_m2() -> None:
    s = RunningStats.of(np.random.default_rng(1).normal(size=(50, 2)))
    fs = s.to_feature_stats()
    assert fs.std == pytest.approx(np.sqrt(np.asarray(fs.m2) / 50).tolist())
    back = RunningStats.from_feature_stats(fs)
    assert back.count == s.count
    assert back.m2 == pytest.approx(s.m2)


def test_no_rows_reports_zeros() -> None:
    fs = RunningStats.empty(2).to_feature_stats()
    assert fs.count == 0
    assert fs.min == [0.0, 0.0]
    assert fs.std == [0.0, 0.0]
