"""One bogus record must not poison a stream: outliers are rejected, confirmed restarts are
followed, device counters wrap as the device's do (``acquisition.drivers.sequence``)."""

from __future__ import annotations

import json

from acquisition.clock import HostClock
from acquisition.drivers.dvrk_codec import StreamerParser
from acquisition.drivers.netft import NetFTDriver
from acquisition.drivers.rdt import RdtRecord, pack_datagram
from acquisition.drivers.sequence import UINT32, SequenceTracker
from schemas.messages import WrenchSample
from schemas.rig import NetFTSettings

COUNTS = (1, 2, 3, 4, 5, 6)


def tracker(confirm: int = 3) -> SequenceTracker[int]:
    return SequenceTracker(step=1, max_jump=100, confirm=confirm, modulus=UINT32)


def feed(t: SequenceTracker[int], positions: list[int]) -> list[int]:
    return [a.item for p in positions for a in t.push(p, p)]


# -- the tracker ----------------------------------------------------------------------------------
def test_an_unconfirmed_jump_is_an_outlier_and_the_line_goes_on() -> None:
    t = tracker()
    assert feed(t, [1, 2, 3, 10**9, 4, 5, 6]) == [1, 2, 3, 4, 5, 6]
    assert (t.stats.outliers, t.stats.restarts, t.stats.stale) == (1, 0, 0)


def test_a_confirmed_jump_is_a_restart_and_no_record_of_it_is_lost() -> None:
    t = tracker()
    assert feed(t, [50, 51, 52, 1, 2]) == [50, 51, 52]
    assert t.pending == 2 and t.held == [1, 2]  # the recorder's floor waits for these
    assert feed(t, [3, 4]) == [1, 2, 3, 4]
    assert (t.stats.outliers, t.stats.restarts, t.pending, t.held) == (0, 1, 0, [])


def test_a_uint32_counter_wraps_without_a_jump() -> None:
    t = tracker()
    near = UINT32 - 2
    assert feed(t, [near, near + 1, 0, 1, 3]) == [near, near + 1, 0, 1, 3]
    assert (t.stats.outliers, t.stats.restarts, t.stats.stale) == (0, 0, 0)
    assert [a.missed for a in t.push(5, 5)] == [1]


def test_follow_takes_only_the_common_next_record_and_leaves_the_rest_to_push() -> None:
    t = tracker()
    assert t.follow(1) is None and t.last is None  # the first record: push decides
    feed(t, [1])
    assert t.follow(2) == 0 and t.follow(5) == 2 and t.last == 5  # 3 and 4 skipped
    assert t.follow(5) is None and t.follow(4) is None  # a duplicate, a late one
    assert t.follow(10**9) is None and t.follow(float("nan")) is None  # a jump, not a number
    assert t.last == 5 and t.stats.stale == t.stats.outliers == 0  # nothing decided
    assert t.push(10**9, 10**9) == []  # held now: while a jump awaits, push decides
    assert t.follow(6) is None
    assert feed(t, [6]) == [6] and t.stats.outliers == 1
    assert t.follow(7) == 0  # and on it goes


def test_duplicates_and_late_records_are_stale() -> None:
    t = tracker()
    assert feed(t, [1, 2, 2, 1, 3]) == [1, 2, 3]
    assert t.stats.stale == 2


def test_two_different_jumps_refute_each_other() -> None:
    t = tracker()
    assert feed(t, [1, 2, 5000, 9000, 3]) == [1, 2, 3]
    assert t.stats.outliers == 2 and t.stats.restarts == 0


def test_a_non_finite_timestamp_is_an_outlier() -> None:
    t: SequenceTracker[str] = SequenceTracker(step=0.005, max_jump=1.0)
    assert [a.item for a in t.push(1.0, "a")] == ["a"]
    assert t.push(float("inf"), "b") == [] and t.push(float("nan"), "c") == []
    assert [a.item for a in t.push(1.005, "d")] == ["d"]
    assert t.stats.outliers == 2


# -- Net F/T --------------------------------------------------------------------------------------
def driver(buffer_size: int = 1) -> NetFTDriver:
    s = NetFTSettings(driver="netft", host="127.0.0.1", buffer_size=buffer_size)
    return NetFTDriver(s, HostClock())


def genuine(n: int, start: int = 1) -> list[RdtRecord]:
    return [RdtRecord(i, 5000 + i, 0, COUNTS) for i in range(start, start + n)]


def test_netft_one_far_ahead_record_does_not_poison_the_stream() -> None:
    d = driver()
    kept = [s for r in genuine(500) for s in d.parse_datagram(r.pack(), 0)]
    assert d.parse_datagram(RdtRecord(7, 5000 + 10**9, 0, (0,) * 6).pack(), 0) == []
    after = [s for r in genuine(1000, 501) for s in d.parse_datagram(r.pack(), 0)]
    assert len(kept) == 500 and len(after) == 1000
    received, rejected, dropped = d.counters.snapshot()
    assert (received, rejected, dropped) == (1500, 1, 0)
    assert d.outliers == 1 and d.sequence_restarts == 0


def test_netft_a_bogus_rdt_sequence_alone_is_an_outlier_too() -> None:
    d = driver()
    for r in genuine(100):
        d.parse_datagram(r.pack(), 0)
    assert d.parse_datagram(RdtRecord(10**9, 5101, 0, COUNTS).pack(), 0) == []
    after = [s for r in genuine(100, 102) for s in d.parse_datagram(r.pack(), 0)]
    assert len(after) == 100
    _, rejected, dropped = d.counters.snapshot()
    assert (rejected, dropped) == (1, 1)  # record 101 never came as itself


def test_netft_a_device_restart_is_followed() -> None:
    d = driver(buffer_size=4)
    before = [s for r in genuine(40) for s in d.parse_datagram(r.pack(), 0)]
    restarted = [RdtRecord(i, 7 + i, 0, COUNTS) for i in range(1, 41)]  # both counters anew
    assert d.held_since_ns() is None
    first = d.parse_datagram(pack_datagram(restarted[:4]), 123)
    assert first == [] and d.held_since_ns() == 123  # held for the verdict, stamped 123
    after = [
        s
        for k in range(4, 40, 4)
        for s in d.parse_datagram(pack_datagram(restarted[k : k + 4]), 200 + k)
    ]
    assert d.held_since_ns() is None and after[0].host_time_ns == 123
    assert len(before) == 40 and len(after) == 40
    assert [s.sequence for s in after] == list(range(1, 41))
    assert d.sequence_restarts >= 1 and d.outliers == 0
    assert d.counters.snapshot()[1] == 0


def test_netft_one_bogus_datagram_of_consistent_records_cannot_confirm_itself() -> None:
    d = driver(buffer_size=4)
    for k in range(1, 41, 4):
        d.parse_datagram(pack_datagram(genuine(4, k)), 0)
    bogus = [RdtRecord(9_000_000 + i, 10**9 + i, 0, COUNTS) for i in range(4)]
    assert d.parse_datagram(pack_datagram(bogus), 0) == []
    after = [s for k in range(41, 81, 4) for s in d.parse_datagram(pack_datagram(genuine(4, k)), 0)]
    assert len(after) == 40 and d.outliers == 4 and d.sequence_restarts == 0


def test_netft_counters_wrap_as_uint32() -> None:
    d = driver()
    top = UINT32 - 3
    records = [RdtRecord((top + i) % UINT32, (top + i) % UINT32, 0, COUNTS) for i in range(8)]
    samples = [s for r in records for s in d.parse_datagram(r.pack(), 0)]
    assert len(samples) == 8
    ft = [m.ft_sequence for m in (s.message for s in samples) if isinstance(m, WrenchSample)]
    assert ft == [(top + i) % UINT32 for i in range(8)]
    assert d.counters.snapshot() == (8, 0, 0)


# -- dVRK -----------------------------------------------------------------------------------------
def js(stamp: float) -> bytes:
    payload = {"Position": [0.0] * 6, "Timestamp": stamp}
    return json.dumps({"measured_js": payload}).encode() + b"\n"


def test_dvrk_one_far_ahead_timestamp_does_not_poison_measured_js() -> None:
    parser = StreamerParser(rate_hz=200.0)
    first = [parser.parse(js(10.0 + i / 200)) for i in range(100)]
    poison = parser.parse(js(1e12))
    after = [parser.parse(js(10.5 + i / 200)) for i in range(1000)]
    assert sum(len(r.messages) for r in first) == 100
    assert not poison.messages
    assert sum(len(r.messages) for r in after) == 1000
    assert sum(r.rejected for r in [poison, *after]) == 1
    assert sum(r.dropped for r in [*first, poison, *after]) == 0


def test_dvrk_a_streamer_restart_is_followed() -> None:
    parser = StreamerParser(rate_hz=200.0)
    for i in range(50):
        parser.parse(js(500.0 + i / 200))
    after = [parser.parse(js(0.5 + i / 200)) for i in range(50)]  # the dVRK clock began anew
    assert sum(len(r.messages) for r in after) == 50
    assert sum(r.rejected for r in after) == 0
    assert parser.tracker("measured_js").stats.restarts == 1


def test_dvrk_an_absurd_timestamp_is_a_counted_rejection_not_an_overflow() -> None:
    parser = StreamerParser(rate_hz=200.0)
    assert parser.parse(js(1.0)).messages
    for stamp in (1e308, -1e308, 10**400):
        result = parser.parse(js(stamp))
        assert not result.messages and result.failed == 0
    assert parser.parse(js(1.005)).messages


def test_a_small_bogus_jump_ahead_costs_no_genuine_record() -> None:
    t = tracker()
    # 20 lands on a genuine position the stream reaches later: that record is still kept.
    assert feed(t, [1, 2, 3, 20, 4, 5, 6]) == [1, 2, 3, 20, 4, 5, 6]
    assert feed(t, list(range(7, 25))) == list(range(7, 25))
    assert t.stats.stale == 0 and t.stats.restarts == 1


def test_dvrk_a_long_silence_is_followed_and_its_periods_count_as_dropped() -> None:
    parser = StreamerParser(rate_hz=200.0)
    before = [parser.parse(js(10.0 + i / 200)) for i in range(20)]
    after = [parser.parse(js(12.095 + i / 200)) for i in range(20)]  # 2 s of nothing
    assert sum(len(r.messages) for r in [*before, *after]) == 40
    assert sum(r.dropped for r in after) == 399  # 10.100 .. 12.090
    assert sum(r.rejected for r in after) == 0
