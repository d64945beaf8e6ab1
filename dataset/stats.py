"""Per-feature statistics that merge exactly: count, mean, M2 (sum of squared deviations), min,
max. Per-clip results are merged in a fixed order (Chan et al.'s pairwise update), so the
statistics of a split equal a direct computation over all its rows up to rounding.

``std`` is the population standard deviation, ``sqrt(M2 / count)``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from schemas.dataset import FeatureStats

F64 = npt.NDArray[np.float64]


@dataclass(frozen=True)
class RunningStats:
    """Statistics of ``count`` rows of ``width`` features (float64 throughout)."""

    count: int
    mean: F64
    m2: F64
    min: F64
    max: F64

    @classmethod
    def empty(cls, width: int) -> RunningStats:
        """No rows yet."""
        return cls(
            count=0,
            mean=np.zeros(width),
            m2=np.zeros(width),
            min=np.full(width, np.inf),
            max=np.full(width, -np.inf),
        )

    @classmethod
    def of(cls, rows: npt.ArrayLike) -> RunningStats:
        """Statistics of a (n, width) array, computed directly."""
        x = np.asarray(rows, dtype=np.float64)
        if x.ndim != 2:
            raise ValueError(f"statistics need a 2-D array, got shape {x.shape}")
        if x.shape[0] == 0:
            return cls.empty(x.shape[1])
        mean = x.mean(axis=0)
        return cls(
            count=int(x.shape[0]),
            mean=mean,
            m2=((x - mean) ** 2).sum(axis=0),
            min=x.min(axis=0),
            max=x.max(axis=0),
        )

    def merge(self, other: RunningStats) -> RunningStats:
        """The statistics of both sets of rows together."""
        if other.count == 0:
            return self
        if self.count == 0:
            return other
        n = self.count + other.count
        delta = other.mean - self.mean
        return RunningStats(
            count=n,
            mean=self.mean + delta * (other.count / n),
            m2=self.m2 + other.m2 + delta**2 * (self.count * other.count / n),
            min=np.minimum(self.min, other.min),
            max=np.maximum(self.max, other.max),
        )

    @property
    def std(self) -> F64:
        """Population standard deviation per feature (0 with no rows)."""
        if self.count == 0:
            return np.zeros_like(self.mean)
        return np.asarray(np.sqrt(self.m2 / self.count), dtype=np.float64)

    def to_feature_stats(self) -> FeatureStats:
        """``info.json``'s form; with no rows min and max are reported as 0."""
        empty = self.count == 0
        return FeatureStats(
            count=self.count,
            mean=self.mean.tolist(),
            std=self.std.tolist(),
            min=(np.zeros_like(self.min) if empty else self.min).tolist(),
            max=(np.zeros_like(self.max) if empty else self.max).tolist(),
            m2=self.m2.tolist(),
        )

    @classmethod
    def from_feature_stats(cls, stats: FeatureStats) -> RunningStats:
        """Back from ``info.json``'s form (to merge datasets)."""
        width = len(stats.mean)
        if stats.count == 0:
            return cls.empty(width)
        return cls(
            count=stats.count,
            mean=np.asarray(stats.mean, dtype=np.float64),
            m2=np.asarray(stats.m2, dtype=np.float64),
            min=np.asarray(stats.min, dtype=np.float64),
            max=np.asarray(stats.max, dtype=np.float64),
        )


def merge_all(parts: list[RunningStats], width: int) -> RunningStats:
    """Merge in the given order (the caller fixes it, for reproducible rounding)."""
    total = RunningStats.empty(width)
    for part in parts:
        total = total.merge(part)
    return total
