"""Benchmark of the session reader: ``read_arrays(images=False)`` against a floor.

The floor is the MCAP library's own reader (``mcap.reader.make_reader(...).iter_messages``)
iterating the same file's messages, raw: decompressing the chunks and framing the records,
nothing decoded. The reader adds its JSON validation (``sessions.decode``: one
``validate_json`` per topic against the model's fields) and stacking into arrays. The decoding
line compares the two ways of validating the same JSON in the same run: into a typed dict
derived from each model (what the reader does) and into the model instances.

Run: ``.venv/bin/python bench/read.py`` (simulates a 20 s 160×90 session into a temporary
folder; ``--session FILE`` reads that one instead; ``--repeat N`` best of N). The machine may
be shared: the figures of one run compare with each other, not with another run's.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

from mcap.reader import make_reader

from schemas import topics as tp
from schemas.messages import MESSAGE_TYPES
from sessions.decode import decode_columns, decode_messages
from sessions.reader import SessionReader
from sessions.records import ChunkMessage


def _best(fn: Callable[[], object], repeat: int) -> float:
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return min(times)


def _simulate(folder: Path, seconds: float) -> Path:
    from acquisition.sim import simulate_clip
    from acquisition.simulate import write_simulated_session
    from schemas.conditions import ClipName

    path = folder / "C_M1_T1_01.mcap"
    clip = simulate_clip(
        ClipName.parse("C_M1_T1_01"), seed=0, clip_seconds=seconds, image_size=(160, 90)
    )
    write_simulated_session(clip, path)
    return path


def _raw_floor(path: Path) -> int:
    n = 0
    with path.open("rb") as f:
        for _schema, _channel, _message in make_reader(f).iter_messages():
            n += 1
    return n


def _read_arrays(path: Path) -> None:
    with SessionReader(path) as r:
        r.read_arrays(images=False)


def main() -> None:
    """Time the reader and its floor; print both and their ratio."""
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--session", type=Path, default=None)
    parser.add_argument("--seconds", type=float, default=20.0)
    parser.add_argument("--repeat", type=int, default=5)
    args = parser.parse_args()
    with tempfile.TemporaryDirectory(prefix="bench-read-") as tmp:
        path = args.session or _simulate(Path(tmp), args.seconds)
        messages = _raw_floor(path)
        floor = _best(lambda: _raw_floor(path), args.repeat)
        reader = _best(lambda: _read_arrays(path), args.repeat)
        with SessionReader(path) as r:
            json_topics = {
                t: s.schema_name for t, s in r.topics.items() if s.schema_name in MESSAGE_TYPES
            }
            by_topic: dict[str, list[ChunkMessage]] = {
                t: [ChunkMessage(m.log_time_ns, 0, m.sequence, 0, m.data) for m in r.iter_raw([t])]
                for t in json_topics
                if t != tp.DIAGNOSTICS
            }

        def decode(fn: Callable[..., object]) -> None:
            for topic, items in by_topic.items():
                fn(path, topic, MESSAGE_TYPES[json_topics[topic]], items)

        rows = _best(lambda: decode(decode_columns), args.repeat)
        models = _best(lambda: decode(decode_messages), args.repeat)
    print(f"session {path.name}: {messages} messages, best of {args.repeat}")
    print(f"floor (mcap iter_messages, raw)      {floor:6.3f} s")
    print(f"read_arrays(images=False)            {reader:6.3f} s  ({reader / floor:.2f}x floor)")
    print(f"decode JSON topics: into field dicts {rows:6.3f} s; into models {models:6.3f} s "
          f"({models / rows:.2f}x)")  # fmt: skip


if __name__ == "__main__":
    main()
