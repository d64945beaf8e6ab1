"""Fault injection shared by the device fakes: what to break (``FaultPlan``) and a per-stream
helper that decides, datagram by datagram, what breaks now (``FaultInjector``).

Times are seconds of the fake's own stream clock (``t_s`` since the fake started). A fake asks
the injector, for each outgoing datagram, whether it is silent and what to send instead
(``outgoing``), and which extra bad datagrams are due (``extras``); what each fake sends for
"garbage" or "a wrong header" is its own protocol's business (``FaultKind`` names the fault).
The injector counts what it injected, so a test can compare with the driver's counters.
"""

from __future__ import annotations

import random
import threading
from dataclasses import dataclass, field
from enum import Enum

from pydantic import BaseModel, ConfigDict, Field


class FaultWindow(BaseModel):
    """A time window of the fake's stream clock, seconds."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    start_s: float = Field(ge=0.0)
    duration_s: float = Field(gt=0.0)
    drop_stream: bool = Field(
        default=False,
        description=(
            "Silence only: the device forgets it was streaming (as after a reboot), so data "
            "resumes only when a client sends a new start; otherwise streaming resumes alone."
        ),
    )

    def contains(self, t_s: float) -> bool:
        """Whether ``t_s`` falls inside the window."""
        return self.start_s <= t_s < self.start_s + self.duration_s


class FaultPlan(BaseModel):
    """Faults a fake injects, for tests and for an operator rehearsing. Empty = a healthy device."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    silences: tuple[FaultWindow, ...] = Field(
        default=(), description="The device sends nothing and hears nothing in these windows."
    )
    error_windows: tuple[FaultWindow, ...] = Field(
        default=(),
        description="The device reports an error in these windows (Net F/T status bit 31; "
        "dVRK Valid = false).",
    )
    garbage_rate_hz: float = Field(default=0.0, ge=0.0, description="Random-byte datagrams/s.")
    wrong_header_rate_hz: float = Field(
        default=0.0, ge=0.0, description="Datagrams/s with the protocol's framing wrong."
    )
    truncate_probability: float = Field(
        default=0.0, ge=0.0, le=1.0, description="Chance a data datagram is cut short."
    )
    duplicate_probability: float = Field(
        default=0.0, ge=0.0, le=1.0, description="Chance a data datagram is sent twice."
    )
    seed: int = 0

    @property
    def empty(self) -> bool:
        """Whether this plan injects nothing."""
        return self == FaultPlan(seed=self.seed)


class FaultKind(Enum):
    """An extra bad datagram due now."""

    GARBAGE = "garbage"
    WRONG_HEADER = "wrong_header"


@dataclass
class FaultCounts:
    """What an injector injected so far."""

    garbage: int = 0
    wrong_header: int = 0
    truncated: int = 0
    duplicated: int = 0
    silenced: int = 0
    """Data datagrams not sent because of a silence."""
    error_flagged: int = 0
    """Data datagrams sent with the error status."""


@dataclass
class FaultInjector:
    """Applies a ``FaultPlan`` to one outgoing stream; thread-safe."""

    plan: FaultPlan
    counts: FaultCounts = field(default_factory=FaultCounts)
    _rng: random.Random = field(init=False, repr=False)
    _garbage_due_s: float = field(init=False, repr=False)
    _wrong_due_s: float = field(init=False, repr=False)
    _lock: threading.Lock = field(default_factory=threading.Lock, repr=False)

    def __post_init__(self) -> None:
        self._rng = random.Random(self.plan.seed)
        self._garbage_due_s = _first_due(self.plan.garbage_rate_hz)
        self._wrong_due_s = _first_due(self.plan.wrong_header_rate_hz)

    def silence_at(self, t_s: float) -> FaultWindow | None:
        """The silence window covering ``t_s``, if any."""
        for window in self.plan.silences:
            if window.contains(t_s):
                return window
        return None

    def error_at(self, t_s: float) -> bool:
        """Whether the device reports an error at ``t_s``."""
        return any(w.contains(t_s) for w in self.plan.error_windows)

    def extras(self, t_s: float) -> list[FaultKind]:
        """Extra bad datagrams due by ``t_s`` (at the plan's rates), none while silent."""
        out: list[FaultKind] = []
        if self.silence_at(t_s) is not None:
            return out
        with self._lock:
            while self._garbage_due_s <= t_s:
                out.append(FaultKind.GARBAGE)
                self.counts.garbage += 1
                self._garbage_due_s += 1.0 / self.plan.garbage_rate_hz
            while self._wrong_due_s <= t_s:
                out.append(FaultKind.WRONG_HEADER)
                self.counts.wrong_header += 1
                self._wrong_due_s += 1.0 / self.plan.wrong_header_rate_hz
        return out

    def outgoing(
        self, payload: bytes, t_s: float, *, min_keep: int = 1, avoid_multiple_of: int | None = None
    ) -> list[bytes]:
        """What to send in place of one data datagram: nothing (silent), itself, a truncated
        copy (``min_keep`` to ``len - 1`` bytes kept, never a multiple of
        ``avoid_multiple_of``, so a cut record cannot pass for whole ones), or itself twice."""
        if self.silence_at(t_s) is not None:
            with self._lock:
                self.counts.silenced += 1
            return []
        with self._lock:
            p_cut = self.plan.truncate_probability
            if p_cut and len(payload) > min_keep and self._rng.random() < p_cut:
                keep = self._rng.randint(min_keep, len(payload) - 1)
                while avoid_multiple_of and keep % avoid_multiple_of == 0:
                    keep = self._rng.randint(min_keep, len(payload) - 1)
                self.counts.truncated += 1
                return [payload[:keep]]
            if self.plan.duplicate_probability and self._rng.random() < (
                self.plan.duplicate_probability
            ):
                self.counts.duplicated += 1
                return [payload, payload]
        return [payload]

    def note_error_flagged(self) -> None:
        """Count a datagram the fake sent with its error status."""
        with self._lock:
            self.counts.error_flagged += 1

    def garbage(self, *, max_size: int = 512, avoid_multiple_of: int | None = None) -> bytes:
        """Random bytes, 1..``max_size`` long, never a length that is a multiple of
        ``avoid_multiple_of`` (so garbage cannot pass for whole fixed-size records)."""
        with self._lock:
            while True:
                n = self._rng.randint(1, max_size)
                if avoid_multiple_of is None or n % avoid_multiple_of:
                    return self._rng.randbytes(n)

    def randint(self, lo: int, hi: int) -> int:
        """A number from the injector's seeded generator (for fakes shaping their faults)."""
        with self._lock:
            return self._rng.randint(lo, hi)


def _first_due(rate_hz: float) -> float:
    return 1.0 / rate_hz if rate_hz > 0 else float("inf")
