"""Samplers over a split's rows: a per-epoch seeded shuffle that keeps a training batch's
images in a few row groups (or clips) at a time, split order for evaluation, and the shard of
one rank in distributed training."""

from __future__ import annotations

import itertools
from collections.abc import Iterator

import numpy as np
from numpy.typing import NDArray
from torch.utils.data import Sampler

from estimators.data import SHUFFLE_CLIPS, SHUFFLE_ROW_GROUPS, SplitRows


class _EpochSampler(Sampler[int]):
    """What both samplers share: ``n`` rows, a per-epoch seeded shuffle, split order when
    ``shuffle`` is off. Subclasses give the shuffled order in ``_shuffled``.

    Sharded by :meth:`shard` for distributed training: every rank draws the same permutation
    (it depends only on the seed and the epoch) and keeps every ``world``-th row from position
    ``rank``, so the ranks' rows are disjoint and batch k of all ranks together is batch k of
    one process with the global batch. ``even=True`` (training) first trims the order to a
    multiple of ``world`` (at most ``world - 1`` rows an epoch, different ones each epoch), so
    every rank runs the same number of steps; ``even=False`` (validation) keeps every row once.
    """

    def __init__(self, n: int, *, shuffle: bool, seed: int) -> None:
        self.n = n
        self.shuffle = shuffle
        self.seed = seed
        self.epoch = 0
        self.rank, self.world, self.even = 0, 1, False

    def set_epoch(self, epoch: int) -> None:
        """Change the shuffle (call once per epoch)."""
        self.epoch = epoch

    def shard(self, rank: int, world: int, *, even: bool) -> None:
        """Keep only rank ``rank``'s share of ``world``; see the class docstring."""
        if world < 1 or not 0 <= rank < world:
            raise ValueError(f"rank {rank} of world size {world}")
        self.rank, self.world, self.even = rank, world, even

    def _kept(self) -> int:
        return self.n - self.n % self.world if self.even else self.n

    def __len__(self) -> int:
        kept = self._kept()
        return max(0, -(-(kept - self.rank) // self.world))

    def __iter__(self) -> Iterator[int]:
        if not self.shuffle:
            order: Iterator[int] = iter(range(self.n))
        else:
            order = self._shuffled(np.random.default_rng((self.seed, self.epoch)))
        if self.world == 1:
            return order
        return itertools.islice(order, self.rank, self._kept(), self.world)

    def _shuffled(self, rng: np.random.Generator) -> Iterator[int]:
        raise NotImplementedError


class RowGroupSampler(_EpochSampler):
    """A shuffle that stays local enough for the image cache: row groups in random order, rows
    shuffled within windows of ``window`` row groups. ``window=None`` shuffles the whole split
    (for S, which reads no images). With ``shuffle=False`` rows come in split order.

    A row group holds consecutive frames of one clip, so the window also sets how many clips a
    batch mixes. It has to be wide: with one or two clips per batch, BatchNorm trains on each
    clip's own statistics and evaluates on the split's, and the networks generalise badly.
    """

    def __init__(
        self, rows: SplitRows, *, shuffle: bool, seed: int, window: int | None = SHUFFLE_ROW_GROUPS
    ) -> None:
        super().__init__(len(rows), shuffle=shuffle, seed=seed)
        key = rows.shard * (int(rows.row_group.max(initial=0)) + 1) + rows.row_group
        _, inverse = np.unique(key, return_inverse=True)
        self.groups = [
            np.flatnonzero(inverse == g) for g in range(int(inverse.max(initial=-1)) + 1)
        ]
        self.window = len(self.groups) if window is None else max(1, window)

    def _shuffled(self, rng: np.random.Generator) -> Iterator[int]:
        order = rng.permutation(len(self.groups))
        for start in range(0, len(order), self.window):
            block = np.concatenate([self.groups[g] for g in order[start : start + self.window]])
            yield from (int(i) for i in rng.permutation(block))


class ClipSampler(_EpochSampler):
    """Clips in random order, ``window`` clips at a time, their rows shuffled together (keeps
    :class:`SequenceDataset`'s clip cache, which should hold ``window`` clips, warm while each
    batch mixes several clips). With ``shuffle=False`` rows come in split order."""

    def __init__(
        self,
        by_clip: dict[str, NDArray[np.int64]],
        *,
        shuffle: bool,
        seed: int,
        window: int = SHUFFLE_CLIPS,
    ) -> None:
        super().__init__(sum(len(v) for v in by_clip.values()), shuffle=shuffle, seed=seed)
        self.by_clip = by_clip
        self.window = max(1, window)

    def _shuffled(self, rng: np.random.Generator) -> Iterator[int]:
        names = sorted(self.by_clip)
        order = rng.permutation(len(names))
        for start in range(0, len(order), self.window):
            block = np.concatenate(
                [self.by_clip[names[c]] for c in order[start : start + self.window]]
            )
            yield from (int(i) for i in rng.permutation(block))
