"""A read's datagrams decoded as one run (``rdt.unpack_run``) give the samples, counters and
sequence state that decoding them one at a time gives, whatever the stream does."""

from __future__ import annotations

import random

import pytest

from acquisition.clock import HostClock
from acquisition.drivers.base import Sample
from acquisition.drivers.netft import NetFTDriver
from acquisition.drivers.rdt import (
    STATUS_ERROR_BIT,
    RdtRecord,
    RecordRun,
    pack_datagram,
    unpack_run,
)
from schemas.messages import message_json
from schemas.rig import NetFTSettings

UINT32 = 1 << 32


def _driver(per: int) -> NetFTDriver:
    settings = NetFTSettings(driver="netft", host="127.0.0.1", rate_hz=1000, buffer_size=per)
    driver = NetFTDriver(settings, HostClock())
    driver._force_scale = 1.0 / 1_000_000  # as a calibration sets them
    driver._torque_scale = 1.0 / 7_000_000
    return driver


def _stream(rng: random.Random, per: int, n: int) -> list[tuple[bytes, int]]:
    """Datagrams of ``per`` records with every kind of event a stream has: runs, a wrap of
    both counters, lost datagrams, duplicates, a garbage datagram, an error status, a restart
    of the RDT stream and a jump of the sensor's counter."""
    rdt, ft = UINT32 - 30, UINT32 - 50  # both wrap within the first runs
    out: list[tuple[bytes, int]] = []
    ns = 1_000_000_000
    for _ in range(n):
        event = rng.random()
        if event < 0.004:
            rdt += per * rng.randint(1, 3)  # datagrams lost
            ft += per * rng.randint(1, 3)
        elif event < 0.006 and out:
            out.append(out[-1])  # a duplicate
            continue
        elif event < 0.007:
            out.append((b"\x00" * (36 * per - 1), ns))  # garbage
            continue
        elif event < 0.0075:
            rdt = 1  # the stream was started again
        elif event < 0.008:
            ft += 5000  # the sensor's counter jumped (an outlier or a restart)
        records = []
        for _ in range(per):
            rdt, ft = (rdt + 1) % UINT32, (ft + 1) % UINT32
            status = STATUS_ERROR_BIT if rng.random() < 0.002 else 0
            counts = tuple(rng.randint(-(2**31), 2**31 - 1) for _ in range(6))
            records.append(RdtRecord(rdt, ft, status, counts))  # type: ignore[arg-type]
        ns += 1_000_000 * per
        out.append((pack_datagram(records), ns))
    return out


def _view(samples: list[Sample]) -> list[tuple[str, bytes, int, int]]:
    return [(s.topic, message_json(s.message), s.host_time_ns, s.sequence) for s in samples]


@pytest.mark.parametrize("per", [1, 4, 40])
@pytest.mark.parametrize("seed", range(4))
def test_batches_decode_as_datagram_by_datagram(per: int, seed: int) -> None:
    rng = random.Random(seed)
    stream = _stream(rng, per, 2000 if per < 40 else 1000)
    one, batched = _driver(per), _driver(per)
    expected: list[Sample] = []
    for data, ns in stream:
        expected.extend(one.parse_datagram(data, ns))
    in_runs = []
    take = batched._samples_of_run

    def counted(run: RecordRun, stamps: list[int], out: list[Sample]) -> None:
        in_runs.append(len(stamps))
        take(run, stamps, out)

    batched._samples_of_run = counted  # type: ignore[method-assign]
    got: list[Sample] = []
    i = 0
    while i < len(stream):
        size = rng.choice([1, 2, 5, 20, 36, 64])
        got.extend(batched.parse_datagrams(stream[i : i + size]))
        i += size
    assert _view(got) == _view(expected)
    assert batched.counters.snapshot() == one.counters.snapshot()
    assert batched.error_records == one.error_records > 0
    for a, b in ((batched._ft_track, one._ft_track), (batched._rdt_track, one._rdt_track)):
        assert (a.last, a.pending, a.stats) == (b.last, b.pending, b.stats)
        assert list(a._recent) == list(b._recent)
    rejected, dropped = one.counters.snapshot()[1:]
    assert rejected > 0 and dropped > 0  # the stream did exercise the slow path
    assert sum(in_runs) > len(stream) / 2  # and mostly the run


def test_a_run_is_only_one_of_consecutive_valid_datagrams() -> None:
    def datagram(rdt: int, ft: int) -> bytes:
        return RdtRecord(rdt, ft, 0, (1, 2, 3, 4, 5, 6)).pack()

    run = unpack_run([datagram(UINT32 - 1, 7), datagram(0, 8), datagram(1, 9)])
    assert run is not None
    assert run.rdt_sequence == [UINT32 - 1, 0, 1] and run.ft_sequence == [7, 8, 9]
    assert [r[3:] for r in run.records] == [(1, 2, 3, 4, 5, 6)] * 3 and run.per_datagram == 1
    assert unpack_run([datagram(1, 7), datagram(3, 8)]) is None  # a lost record
    assert unpack_run([datagram(1, 7), datagram(2, 7)]) is None  # ft_sequence repeated
    assert unpack_run([datagram(1, 7), datagram(2, 8) + b"\x00"]) is None  # sizes differ
    assert unpack_run([b"\x00" * 35]) is None
    assert unpack_run([b"\x00" * (36 * 41)]) is None  # more records than a datagram holds
    assert unpack_run([]) is None
