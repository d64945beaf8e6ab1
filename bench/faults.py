"""Fault benchmark: what adversarial input costs each parser and each stream.

Sections (each a function that returns its printed lines; ``main`` prints the chosen ones):

- ``mutated``: per parser, N mutations of genuine input (1-8 edits each: a flipped bit, an
  overwritten, inserted or deleted byte). For each: did the parser **crash** (raise anything
  but its own decode error), **reject** it (a decode error or a counted rejection), or
  **accept** samples from it (and how many of those differ from every genuine record). For the
  two streaming parsers (Net F/T RDT through the driver, dVRK streamer JSON) the poison is
  sent *in* a genuine stream, just before the genuine datagram it was made from, and the
  table reports how many of the ``AFTER`` genuine records following each poison were kept.

- ``sigkill``, ``truncations``, ``bitflips``: session files killed, cut and flipped
  (``bench/faults_files.py``): seconds kept and lost after ``acq recover``, intact chunks kept
  against intact chunks present.

Run: ``.venv/bin/python bench/faults.py`` (``--mutations 10000``, ``--kills 8``, ``--cuts 100``,
``--flips 28`` by default; ``--kills 20`` for the full trial set; ``--seed``; ``--sections
mutated sigkill``). Figures are counts, not timings, so a loaded machine changes only the wall
time printed beside them (and, for the SIGKILL trials, how much a killed recorder had queued).
"""

from __future__ import annotations

import argparse
import json
import logging
import random
import sys
import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from acquisition.clock import HostClock
from acquisition.drivers.dvrk_codec import StreamerParser
from acquisition.drivers.netcan import (
    CanDecodeError,
    CountsAnswer,
    FirmwareAnswer,
    GaugeAnswer,
    MatrixRowAnswer,
    SerialAnswer,
    UnitsAnswer,
)
from acquisition.drivers.netft import NetFTDriver
from acquisition.drivers.rdt import (
    CalInfoResponse,
    NetFTConfig,
    RdtDecodeError,
    RdtRecord,
    pack_datagram,
    unpack_datagram,
)
from schemas.rig import NetFTSettings

sys.path.insert(0, str(Path(__file__).resolve().parent))  # bench/ modules, run as a script
import faults_files

AFTER = 20
"""Genuine datagrams sent after each poison and checked for being kept."""


# -- mutations ---------------------------------------------------------------------------------
def mutate(data: bytes, rng: random.Random) -> bytes:
    """``data`` with 1-8 random edits: flip a bit, overwrite, insert or delete a byte."""
    out = bytearray(data)
    for _ in range(rng.randint(1, 8)):
        kind = rng.randrange(4)
        at = rng.randrange(len(out)) if out else 0
        if kind == 0 and out:
            out[at] ^= 1 << rng.randrange(8)
        elif kind == 1 and out:
            out[at] = rng.randrange(256)
        elif kind == 2 or not out:
            out.insert(at, rng.randrange(256))
        else:
            del out[at]
    return bytes(out)


@dataclass
class Row:
    """One parser's figures."""

    parser: str
    trials: int
    crashes: int = 0
    rejected: int = 0
    accepted: int = 0
    """Trials from which at least one sample or decoded value came out."""
    differing: int = 0
    """Of those, trials whose output differs from every genuine record."""
    kept_after: int | None = None
    after_total: int | None = None
    worst_after: int | None = None
    """Fewest genuine records kept after one poison."""
    seconds: float = 0.0


# -- stateless codecs --------------------------------------------------------------------------
def codec_row(
    name: str,
    genuine: bytes,
    decode: Callable[[bytes], Any],
    error: type[Exception],
    n: int,
    rng: random.Random,
) -> Row:
    """Mutations of one genuine input through a decoder that may raise only ``error``."""
    row = Row(name, n)
    reference = decode(genuine)
    t0 = time.perf_counter()
    for _ in range(n):
        data = mutate(genuine, rng)
        try:
            value = decode(data)
        except error:
            row.rejected += 1
            continue
        except Exception:
            row.crashes += 1
            continue
        row.accepted += 1
        row.differing += value != reference
    row.seconds = time.perf_counter() - t0
    return row


def _gauges(data: bytes) -> GaugeAnswer:
    """Both gauge frames, mutated together and cut back at the first frame's 8 bytes."""
    return GaugeAnswer.unpack(data[:8], data[8:])


def _matrix_row(data: bytes) -> MatrixRowAnswer:
    return MatrixRowAnswer.unpack((data[:8], data[8:16], data[16:]))


def codec_rows(n: int, rng: random.Random) -> list[Row]:
    """The stateless parsers: Net F/T settings page and READCALINFO, Net CANbus answers."""
    config = NetFTConfig(1_000_000, 1_000_000, 1000, 4, product="Net F/T", serial="FT1").pack()
    gauges = b"".join(GaugeAnswer(0, (1, -2, 3, -4, 5, -6)).pack())
    row = b"".join(MatrixRowAnswer((0.5, -1.0, 2.0, 0.0, 1e-3, 7.0)).pack())
    cases: list[tuple[str, bytes, Callable[[bytes], Any], type[Exception]]] = [
        ("rdt record", RdtRecord(1, 2, 0, (1, 2, 3, 4, 5, 6)).pack(), RdtRecord.unpack,
         RdtDecodeError),
        ("rdt datagram codec", pack_datagram([RdtRecord(i, i, 0, (i,) * 6) for i in range(4)]),
         unpack_datagram, RdtDecodeError),
        ("netft netftapi2.xml", config, NetFTConfig.unpack, RdtDecodeError),
        ("netft READCALINFO", CalInfoResponse(2, 3, 1_000_000, 1_000_000).pack(),
         CalInfoResponse.unpack, RdtDecodeError),
        ("netcan gauge answer", gauges, _gauges, CanDecodeError),
        ("netcan matrix row", row, _matrix_row, CanDecodeError),
        ("netcan serial", SerialAnswer("FT12345").pack(), SerialAnswer.unpack, CanDecodeError),
        ("netcan counts", CountsAnswer(1_000_000, 1_000_000).pack(), CountsAnswer.unpack,
         CanDecodeError),
        ("netcan units", UnitsAnswer().pack(), UnitsAnswer.unpack, CanDecodeError),
        ("netcan firmware", FirmwareAnswer(1, 2, 3).pack(), FirmwareAnswer.unpack,
         CanDecodeError),
    ]  # fmt: skip
    return [codec_row(name, g, dec, err, n, rng) for name, g, dec, err in cases]


# -- streaming parsers -------------------------------------------------------------------------
def netft_stream_row(n: int, rng: random.Random) -> Row:
    """RDT datagrams (buffer size 4) through the Net F/T driver, one poison every AFTER + 1."""
    row = Row("netft rdt stream (driver)", n, kept_after=0, after_total=0)
    driver = NetFTDriver(
        NetFTSettings(driver="netft", host="127.0.0.1", buffer_size=4), HostClock()
    )
    per = 4
    seq = 1

    def genuine_datagram() -> tuple[bytes, set[tuple[int, int]]]:
        nonlocal seq
        records = [RdtRecord(seq + i, 10_000 + seq + i, 0, (seq + i,) * 6) for i in range(per)]
        seq += per
        return pack_datagram(records), {(r.rdt_sequence, r.ft_sequence) for r in records}

    def keys(samples: Iterable[Any]) -> list[tuple[int, int, float]]:
        return [
            (s.message.rdt_sequence, s.message.ft_sequence, round(s.message.force_n[0], 9))
            for s in samples
        ]

    genuine_keys: set[tuple[int, int, float]] = set()
    worst = AFTER * per

    def expect(ids: set[tuple[int, int]]) -> None:
        for rdt, ft in ids:
            genuine_keys.add((rdt, ft, round(rdt * driver._force_scale, 9)))

    t0 = time.perf_counter()
    for _ in range(5):  # a stream to poison
        data, ids = genuine_datagram()
        expect(ids)
        driver.parse_datagram(data, 0)
    for _ in range(n):
        data, ids = genuine_datagram()
        expect(ids)
        poison = mutate(data, rng)
        _, rejected_before, _ = driver.counters.snapshot()
        try:
            out = keys(driver.parse_datagram(poison, 0))
        except Exception:
            row.crashes += 1
            out = []
        out += keys(driver.parse_datagram(data, 0))
        wanted: set[tuple[int, int]] = set()
        kept = 0
        for _ in range(AFTER):
            later, later_ids = genuine_datagram()
            expect(later_ids)
            wanted |= later_ids
            got = keys(driver.parse_datagram(later, 0))
            kept += sum((k[0], k[1]) in wanted for k in got if k in genuine_keys)
            out += got
        strange = [k for k in out if k not in genuine_keys]
        _, rejected_after, _ = driver.counters.snapshot()
        if strange:
            row.accepted += 1
            row.differing += 1
        elif rejected_after > rejected_before:
            row.rejected += 1
        else:
            row.accepted += 1  # decoded into exactly genuine records (a no-op mutation, or stale)
        row.kept_after = (row.kept_after or 0) + kept
        row.after_total = (row.after_total or 0) + AFTER * per
        worst = min(worst, kept)
    row.worst_after = worst
    row.seconds = time.perf_counter() - t0
    return row


def dvrk_stream_row(n: int, rng: random.Random) -> Row:
    """sawSocketStreamer ``measured_js`` datagrams at 200 Hz, one poison every AFTER + 1."""
    row = Row("dvrk streamer json", n, kept_after=0, after_total=0)
    parser = StreamerParser(rate_hz=200.0)
    tick = 0

    def genuine_datagram() -> tuple[bytes, tuple[float, float]]:
        nonlocal tick
        tick += 1
        stamp = round(100.0 + tick / 200.0, 6)
        position = [round(0.001 * tick + j, 6) for j in range(6)]
        payload = {
            "Name": [f"j{j}" for j in range(6)],
            "Position": position,
            "Velocity": [0.0] * 6,
            "Effort": [0.1] * 6,
            "Timestamp": stamp,
            "Valid": True,
        }
        return json.dumps({"measured_js": payload}).encode() + b"\n", (stamp, position[0])

    def keys(result: Any) -> list[tuple[float, float]]:
        return [
            (m.device_time_s, m.position[0]) for _, m in result.messages if hasattr(m, "position")
        ]

    genuine_keys: set[tuple[float, float]] = set()
    worst = AFTER
    t0 = time.perf_counter()
    for _ in range(5):
        data, key = genuine_datagram()
        genuine_keys.add(key)
        parser.parse(data)
    for _ in range(n):
        data, key = genuine_datagram()
        genuine_keys.add(key)
        poison = mutate(data, rng)
        result = parser.parse(poison)
        out = keys(result)
        crashed = result.failed > 0
        rejected = result.rejected > 0
        out += keys(parser.parse(data))
        wanted: set[tuple[float, float]] = set()
        kept = 0
        for _ in range(AFTER):
            later, later_key = genuine_datagram()
            genuine_keys.add(later_key)
            wanted.add(later_key)
            got = keys(parser.parse(later))
            kept += sum(k in wanted for k in got)
            out += got
        strange = [k for k in out if k not in genuine_keys]
        if crashed:
            row.crashes += 1
        elif strange:
            row.accepted += 1
            row.differing += 1
        elif rejected or not result.messages:
            row.rejected += 1
        else:
            row.accepted += 1
        row.kept_after = (row.kept_after or 0) + kept
        row.after_total = (row.after_total or 0) + AFTER
        worst = min(worst, kept)
    row.worst_after = worst
    row.seconds = time.perf_counter() - t0
    return row


# -- sections ----------------------------------------------------------------------------------
def mutated_section(args: argparse.Namespace) -> list[str]:
    """Mutated inputs per parser: crashes, rejected, accepted, genuine kept after poison."""
    rng = random.Random(args.seed)
    n = args.mutations
    rows = [netft_stream_row(n, rng), dvrk_stream_row(n, rng), *codec_rows(n, rng)]
    lines = [
        f"== mutated inputs: {n} per parser (1-8 byte edits each), seed {args.seed} ==",
        f"{'parser':28} {'crashes':>7} {'rejected':>8} {'accepted':>8} {'of them new':>11} "
        f"{'genuine kept after poison':>26} {'worst':>6} {'s':>6}",
    ]
    for r in rows:
        if r.kept_after is not None and r.after_total:
            after = f"{r.kept_after}/{r.after_total} ({100 * r.kept_after / r.after_total:.2f}%)"
            worst = f"{r.worst_after}/{AFTER * (4 if r.parser.startswith('netft rdt') else 1)}"
        else:
            after, worst = "-", "-"
        lines.append(
            f"{r.parser:28} {r.crashes:>7} {r.rejected:>8} {r.accepted:>8} {r.differing:>11} "
            f"{after:>26} {worst:>6} {r.seconds:>6.1f}"
        )
    lines.append(
        "accepted: a sample or decoded value came out; of them new: it matches no genuine "
        "record (the mutation passed every check)."
    )
    return lines


SECTIONS: dict[str, Callable[[argparse.Namespace], list[str]]] = {
    "mutated": mutated_section,
    "sigkill": faults_files.sigkill_section,
    "truncations": faults_files.truncation_section,
    "bitflips": faults_files.bitflip_section,
}
"""Section name → function printing it, in the order they run."""


def main() -> None:
    """Run the chosen sections and print each."""
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--mutations", type=int, default=10_000, help="Inputs per parser.")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--sections", nargs="+", choices=list(SECTIONS), default=list(SECTIONS))
    faults_files.add_arguments(parser)
    args = parser.parse_args()
    logging.disable(logging.WARNING)  # confirmed restarts log one line each; not wanted here
    for name in args.sections:
        for line in SECTIONS[name](args):
            print(line, flush=True)
        print()


if __name__ == "__main__":
    main()
