"""Session-file sections of ``bench/faults.py``: SIGKILLed recordings, truncations, bit flips.

- ``sigkill``: N runs of ``acq record --simulated`` killed with SIGKILL at a random time, each
  followed by ``acq recover``: seconds recorded before the kill, seconds kept, and seconds lost
  (the kill's wall time less the last kept message's log time; log times are host UNIX ns).
- ``truncations``: N cuts of one simulated session at random offsets: intact chunks present
  (whole before the cut) against intact chunks the salvage scan kept.
- ``bitflips``: N single-bit flips anywhere in the same session: intact chunks present (not
  touched by the flip) against those kept by the reader (``SessionReader``: summary and chunk
  loader, or the scan if the summary broke) and by the salvage scan without the summary
  (``acq recover``'s path), and how many files the reader could not open at all.
"""

from __future__ import annotations

import argparse
import os
import random
import signal
import subprocess
import sys
import tempfile
import time
import warnings
from pathlib import Path

from mcap.reader import make_reader

from sessions.errors import SessionError
from sessions.reader import SessionReader
from sessions.recover import recover_session
from sessions.salvage import SalvageScan, WholeChunk

ROOT = Path(__file__).resolve().parents[1]


# -- SIGKILL and recover -----------------------------------------------------------------------
def _one_kill(folder: Path, rng: random.Random) -> tuple[float, float, float] | str:
    """(recorded, kept, lost) seconds of one killed recording, or why nothing was kept."""
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    cmd = [sys.executable, "-c", "from cli.app import main; main()", "record", "--simulated"]
    cmd += ["--clip", "C_M1_T1_01", "--out", str(folder), "--quiet", "--size", "160x90"]
    cmd += ["--duration", "10"]  # the kill comes 0.5-4 s after the file appears
    partial = folder / "C_M1_T1_01.mcap.partial"
    proc = subprocess.Popen(cmd, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        deadline = time.monotonic() + 60
        while not partial.exists() and time.monotonic() < deadline and proc.poll() is None:
            time.sleep(0.02)
        time.sleep(rng.uniform(0.5, 4.0))
        killed_ns = time.time_ns()
        proc.send_signal(signal.SIGKILL)
    finally:
        proc.wait(30)
    if not partial.exists():
        return "killed before the file was opened"
    try:
        report = recover_session(partial, folder / "R.mcap")
    except SessionError as exc:
        return str(exc).replace(str(partial), "the .partial")
    if report.first_log_time_ns is None or report.last_log_time_ns is None:
        return "no message kept"
    recorded = (killed_ns - report.first_log_time_ns) / 1e9
    lost = (killed_ns - report.last_log_time_ns) / 1e9
    return recorded, report.kept_s, lost


def sigkill_section(args: argparse.Namespace) -> list[str]:
    """SIGKILL-and-recover trials: kept vs lost seconds."""
    rng = random.Random(args.seed)
    t0 = time.perf_counter()
    results = []
    why: list[str] = []
    for i in range(args.kills):
        with tempfile.TemporaryDirectory(prefix="faults-kill-") as tmp:
            got = _one_kill(Path(tmp) / f"k{i}", rng)
        if isinstance(got, str):
            why.append(got)
        else:
            results.append(got)
    failed = len(why)
    lines = [f"== SIGKILL and recover: {args.kills} kills of acq record --simulated =="]
    if results:
        recorded = sum(r[0] for r in results)
        kept = sum(r[1] for r in results)
        lost = [r[2] for r in results]
        lines += [
            f"recovered {len(results)}/{args.kills} (not recoverable: {failed}); recorded "
            f"{recorded:.1f} s, kept {kept:.1f} s, lost {sum(lost):.1f} s",
            f"lost per kill: mean {sum(lost) / len(lost):.2f} s, worst {max(lost):.2f} s "
            f"(a chunk is flushed every 0.5 s of wall time; encoders and queues add their "
            f"latency)",
        ]
    else:
        lines.append(f"no kill left a recoverable file ({failed} failed)")
    lines += [f"not recoverable: {w}" for w in why]
    lines.append(f"wall time {time.perf_counter() - t0:.1f} s")
    return lines


# -- one simulated session, its chunks ---------------------------------------------------------
def _session(folder: Path, seconds: float) -> Path:
    from acquisition.sim import simulate_clip
    from acquisition.simulate import write_simulated_session
    from schemas.conditions import ClipName

    path = folder / "C_M1_T1_01.mcap"
    if not path.exists():
        name = ClipName.parse("C_M1_T1_01")
        clip = simulate_clip(name, seed=0, clip_seconds=seconds, image_size=(160, 90))
        write_simulated_session(clip, path)
    return path


def _chunks(path: Path) -> list[tuple[int, int]]:
    with path.open("rb") as f:
        summary = make_reader(f).get_summary()
    if summary is None:
        raise SystemExit(f"{path}: no summary")
    return [(ci.chunk_start_offset, ci.chunk_length) for ci in summary.chunk_indexes]


def _scan_kept(data: bytes) -> set[int]:
    scan = SalvageScan(data, len(data), payloads=False)
    return {r.offset for r in scan if isinstance(r, WholeChunk)}


def truncation_section(args: argparse.Namespace) -> list[str]:
    """Truncations: intact chunks kept vs intact chunks present."""
    rng = random.Random(args.seed + 1)
    t0 = time.perf_counter()
    with tempfile.TemporaryDirectory(prefix="faults-cut-") as tmp:
        path = _session(Path(tmp), args.session_seconds)
        data = path.read_bytes()
        chunks = _chunks(path)
    present = kept = short = foreign = 0
    genuine = {o for o, _ in chunks}
    for _ in range(args.cuts):
        cut = rng.randrange(8, len(data))
        whole = {o for o, n in chunks if o + n <= cut}
        got = _scan_kept(data[:cut])
        present += len(whole)
        kept += len(whole & got)
        short += whole > got
        foreign += len(got - genuine)
    return [
        f"== truncations: {args.cuts} cuts of a {args.session_seconds:.0f} s session "
        f"({len(data)} bytes, {len(chunks)} chunks), seed {args.seed} ==",
        f"intact chunks kept {kept} of {present} present ({_pct(kept, present)}); cuts that "
        f"lost an intact chunk: {short}; chunks kept that are not the file's: {foreign}",
        f"wall time {time.perf_counter() - t0:.1f} s",
    ]


def _reader_kept(path: Path, chunks: int) -> int | None:
    """Chunks the reader kept reading every message (None: it could not open the file)."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        try:
            with SessionReader(path) as r:
                for _ in r.iter_raw():
                    pass
                return chunks if r.salvage is None else r.salvage.kept_chunks
        except SessionError:
            return None


def bitflip_section(args: argparse.Namespace) -> list[str]:
    """Bit flips: intact chunks kept vs present, by the reader and by the summary-less scan."""
    rng = random.Random(args.seed + 2)
    t0 = time.perf_counter()
    with tempfile.TemporaryDirectory(prefix="faults-flip-") as tmp:
        path = _session(Path(tmp), args.session_seconds)
        data = path.read_bytes()
        chunks = _chunks(path)
        summary_start = chunks[-1][0] + chunks[-1][1]
        present = kept_reader = kept_scan = unreadable = 0
        in_chunk = 0
        flipped = Path(tmp) / "flipped.mcap"
        for _ in range(args.flips):
            at = rng.randrange(8, len(data) - 8)
            bad = bytearray(data)
            bad[at] ^= 1 << rng.randrange(8)
            intact = {o for o, n in chunks if not o <= at < o + n}
            in_chunk += len(intact) < len(chunks)
            present += len(intact)
            kept_scan += len(intact & _scan_kept(bytes(bad[:summary_start])))
            flipped.write_bytes(bytes(bad))
            got = _reader_kept(flipped, len(chunks))
            if got is None:
                unreadable += 1
            else:
                kept_reader += min(got, len(intact))
    return [
        f"== bit flips: {args.flips} single-bit flips of a {args.session_seconds:.0f} s session "
        f"({len(data)} bytes, {len(chunks)} chunks; {in_chunk} flips hit a chunk), "
        f"seed {args.seed} ==",
        f"reader (summary, or scan): intact chunks kept {kept_reader} of {present} present "
        f"({_pct(kept_reader, present)}); files it could not open: {unreadable}",
        f"salvage scan without the summary (acq recover): intact chunks kept {kept_scan} of "
        f"{present} ({_pct(kept_scan, present)})",
        f"wall time {time.perf_counter() - t0:.1f} s",
    ]


def _pct(a: int, b: int) -> str:
    return f"{100 * a / b:.1f}%" if b else "-"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """The counts of these sections."""
    parser.add_argument(
        "--kills", type=int, default=8, help="SIGKILLed recordings (about 20 s each when loaded)."
    )
    parser.add_argument("--cuts", type=int, default=100, help="Truncations of a session.")
    parser.add_argument("--flips", type=int, default=28, help="Single-bit flips of a session.")
    parser.add_argument(
        "--session-seconds", type=float, default=10.0, help="Length of the cut/flipped session."
    )
