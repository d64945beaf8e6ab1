"""Following a device's sequence counter or timestamp through outliers, restarts and wraps.

Every streaming driver orders its records by a number the device puts in them: the Net F/T's
``ft_sequence`` (uint32, wraps at 2³²), the dVRK streamer's ``Timestamp`` (seconds). A record
whose number did not advance past the last accepted one is stale (a duplicate or a late
datagram) and rejected. The hard case is a number that *jumps* (further than ``max_jump``):

- it may be one corrupt record, and the records after it carry on from the old line: then it
  is an **outlier**, counted and rejected, and the stream goes on as if it never came;
- or the device restarted, wrapped or skipped: then the records after it carry on from the
  jump. Once ``confirm`` records in a row agree with each other and not with the old line,
  the jump is a **restart**: counted, logged, and followed, and the held records are
  released in order (none of them is lost).

Without this, one bogus record far ahead makes every genuine record after it look stale for
the rest of the session. A record a little behind the last one (within ``stale_window``) is
held the same way: refuted by the next record of the line, it was late (counted stale);
confirmed, the device started over just behind where it was (or the last record accepted was
itself a small bogus jump ahead). A repeat of one of the last ``RECENT`` released positions is
a duplicate, rejected at once, so a replayed burst can never confirm itself. A record is held
only while a jump awaits its verdict, so at most ``confirm − 1`` records are delayed.
"""

from __future__ import annotations

import logging
import math
from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Generic, TypeVar

log = logging.getLogger(__name__)

T = TypeVar("T")

UINT32 = 1 << 32
"""Modulus of a 32-bit unsigned device counter."""

#: Released positions remembered to recognise a replayed record as a duplicate.
RECENT = 64

#: Largest number of missed records one gap may report (keeps counts sane on absurd gaps).
MAX_MISSED = 1 << 31


@dataclass(slots=True)
class Accepted(Generic[T]):
    """A record released to the stream and how many records the device skipped before it."""

    item: T
    missed: int = 0
    restart: bool = False
    """The first record of a confirmed jump (its ``missed`` is what the jump skipped where
    that is knowable: a forward jump of a wrapping counter; else 0)."""
    advance: float = 0.0
    """Signed advance from the previous released record, position units."""


@dataclass
class SequenceStats:
    """What the tracker decided so far (read by the driver into its counters)."""

    stale: int = 0
    """Records whose number did not advance (duplicates, late arrivals): rejected."""
    outliers: int = 0
    """Records that jumped and were not confirmed by the records after them: rejected."""
    restarts: int = 0
    """Jumps confirmed by the records after them: followed."""


@dataclass
class _Line(Generic[T]):
    """A candidate new line: the records after a jump, held until confirmed or refuted."""

    last: float
    held: list[tuple[T, float]] = field(default_factory=list)
    behind: int = 0
    """How many of the held records were behind the current line (late if refuted)."""


class SequenceTracker(Generic[T]):
    """Decide, record by record, which records of one stream to release.

    ``position`` is the device's number of a record (a counter or seconds); ``step`` is the
    expected advance per record (1 for a counter, the period in seconds for a timestamp), used
    to count skipped records; ``max_jump`` is the largest advance (in position units) taken
    as the same line; ``modulus`` makes a counter wrap (``UINT32`` for a uint32 counter), so
    ``2³² − 1 → 0`` is one step forward, not a jump. A held record behind the last one by at
    most ``stale_window`` (default ``max_jump``) counts as stale when refuted, any other as an
    outlier (0 for a counter that only goes back when its stream starts over). ``remember``
    released positions are kept to reject replays (0: none, for a counter that another
    tracker already guards against replays and that starts over from 1). A confirmed jump
    forward by at most ``max_gap`` counts the records it skipped as missed (the device went on
    while nothing arrived: a silence); further, or backwards, it is a restart and nothing
    knowable was missed. ``max_gap`` defaults to half the modulus of a counter, 0 otherwise.
    """

    def __init__(
        self,
        *,
        step: float,
        max_jump: float,
        confirm: int = 3,
        modulus: int | None = None,
        stale_window: float | None = None,
        remember: int = RECENT,
        max_gap: float | None = None,
        name: str = "stream",
    ) -> None:
        if step <= 0 or max_jump < step or confirm < 2:
            raise ValueError("need step > 0, max_jump ≥ step and confirm ≥ 2")
        self.step = step
        self.max_jump = max_jump
        self.stale_window = max_jump if stale_window is None else stale_window
        if max_gap is None:
            max_gap = modulus // 2 if modulus is not None else 0.0
        self.max_gap = max_gap
        self.confirm = confirm
        self.modulus = modulus
        self.name = name
        self.stats = SequenceStats()
        self._last: float | None = None
        self._line: _Line[T] | None = None
        self._recent: deque[float] = deque(maxlen=remember)

    @property
    def last(self) -> float | None:
        """Position of the last released record (None before the first)."""
        return self._last

    @property
    def pending(self) -> int:
        """Records held while a jump awaits its verdict."""
        return len(self._line.held) if self._line is not None else 0

    @property
    def held(self) -> list[T]:
        """The records held while a jump awaits its verdict, oldest first."""
        return [item for item, _ in self._line.held] if self._line is not None else []

    def _advance(self, frm: float, to: float) -> float:
        """Signed advance ``frm → to``, wrapped into ``[−modulus/2, modulus/2)`` if counting."""
        d = to - frm
        if self.modulus is not None:
            half = self.modulus // 2
            d = (int(d) + half) % self.modulus - half
        return d

    def _missed(self, advance: float) -> int:
        """Records skipped in an advance of ``advance`` position units (0 for one step)."""
        periods = advance / self.step
        if not periods > 1.5 or not math.isfinite(periods):
            return 0
        return min(MAX_MISSED, round(periods) - 1)

    def follow(self, position: float) -> int | None:
        """The common case of ``push`` without its bookkeeping: if the record continues the
        current line (nothing held, an advance of at most ``max_jump``), release its position
        and return how many records were skipped before it; otherwise change nothing and
        return None, and ``push`` decides. For a reader of thousands of records a second."""
        last = self._last
        if last is None or self._line is not None or not math.isfinite(position):
            return None
        d = self._advance(last, position)
        if not 0 < d <= self.max_jump:
            return None
        self._last = position
        self._recent.append(position)
        return self._missed(d) if d > self.step else 0

    def continues(self, position: float) -> bool:
        """Whether a record at ``position`` is exactly the next one (one ``step`` after the
        last released, nothing held): the start of a run ``take_run`` may release whole."""
        last = self._last
        if last is None or self._line is not None or not math.isfinite(position):
            return False
        return self._advance(last, position) == self.step

    def take_run(self, positions: Sequence[float]) -> None:
        """Release a run of records, as ``follow`` for each would (none missed). The caller
        has checked that ``continues(positions[0])`` and that each position is one ``step``
        after the one before it."""
        if not positions:
            return
        self._last = positions[-1]
        keep = self._recent.maxlen
        if keep:
            self._recent.extend(positions[-keep:])

    def push(self, position: float, item: T) -> list[Accepted[T]]:
        """Offer one record; return the records released by it (maybe none, maybe several).

        A position that is not a finite number is rejected as an outlier at once."""
        if not math.isfinite(position):
            self.stats.outliers += 1
            return []
        last = self._last
        if last is None:
            self._release(position)
            return [Accepted(item)]
        d = self._advance(last, position)
        if 0 < d <= self.max_jump:
            if self._line is None:  # the common case, inline: thousands of records a second
                self._last = position
                self._recent.append(position)
                return [Accepted(item, self._missed(d) if d > self.step else 0, advance=d)]
            return self._follow(position, item, d)
        if d == 0 or position in self._recent:
            self.stats.stale += 1  # a duplicate of a released record
            return []
        return self._hold(position, item, behind=-self.stale_window <= d < 0)

    def _release(self, position: float) -> None:
        self._last = position
        self._recent.append(position)

    def _refute(self, line: _Line[T]) -> None:
        """The held records were not confirmed: late ones count stale, jumps outliers."""
        self.stats.stale += line.behind
        self.stats.outliers += len(line.held) - line.behind

    def _follow(self, position: float, item: T, advance: float) -> list[Accepted[T]]:
        """The record continues the current line: what is held, if anything, is refuted."""
        if self._line is not None:
            self._refute(self._line)
            self._line = None
        self._release(position)
        return [Accepted(item, self._missed(advance), advance=advance)]

    def _hold(self, position: float, item: T, *, behind: bool) -> list[Accepted[T]]:
        """The record left the current line: hold it, and follow its line if confirmed."""
        line = self._line
        if line is not None:
            d = self._advance(line.last, position)
            if d == 0:
                self.stats.stale += 1  # a repeat within the held line
                return []
            if not 0 < d <= self.max_jump:
                # Agrees with neither line: what was held is refuted, this starts a new one.
                self._refute(line)
                line = None
        if line is None:
            line = _Line(position)
            self._line = line
        line.held.append((item, position))
        line.behind += behind
        line.last = position
        if len(line.held) < self.confirm:
            return []
        return self._restart(line)

    def _restart(self, line: _Line[T]) -> list[Accepted[T]]:
        old = self._last
        first = line.held[0][1]
        self.stats.restarts += 1
        log.warning(
            "%s: the device's sequence jumped from %s to %s and %d records confirmed it: "
            "following the new sequence",
            self.name,
            old,
            first,
            len(line.held),
        )
        if old is not None and self._advance(old, first) < 0:
            # The line was behind: what was released ahead of it was bogus, and a genuine
            # record reaching those positions later is no duplicate of it.
            self._recent = deque(
                (p for p in self._recent if self._advance(line.last, p) <= 0),
                maxlen=self._recent.maxlen,
            )
        out: list[Accepted[T]] = []
        previous = old if old is not None else first
        for i, (item, position) in enumerate(line.held):
            advance = self._advance(previous, position)
            if i:
                out.append(Accepted(item, self._missed(advance), advance=advance))
            else:
                # A forward jump within max_gap skipped that many records (a silence); a
                # longer one, or one back, is a restart: nothing knowable was missed.
                skipped = self._missed(advance) if 0 < advance <= self.max_gap else 0
                out.append(Accepted(item, skipped, restart=True, advance=advance))
            previous = position
            self._release(position)
        self._line = None
        return out
