"""Per-chunk compression: chunks that are mostly camera images are stored uncompressed, the
rest zstd; either way one CRC per chunk, and the file reads in a conformant reader."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from mcap.reader import make_reader

from acquisition.encoding import encode_image
from schemas import topics
from sessions.reader import SessionReader
from sessions.writer import SessionWriter
from tests.dataset import fixtures_sessions as fx
from tests.sessions.writer_inputs import wrench

CLIP = "C_M1_T1_03"
#: The session's start (the header's), ns; sample ``i`` is stamped ``T0 + i`` ms.
T0 = fx.START_NS


def test_image_chunks_are_stored_uncompressed_and_the_rest_zstd(tmp_path: Path) -> None:
    rng = np.random.default_rng(3)
    frame = rng.integers(0, 256, size=(180, 320, 3), dtype=np.uint8)  # noisy: PNG stays large
    png = encode_image(frame, "png")
    with SessionWriter(tmp_path / "s.mcap", fx.session_info(CLIP), chunk_span_s=0.5) as w:
        # 0.0-1.0 s: force only; 1.0-2.0 s: force and a 30 Hz camera.
        for i in range(2000):
            t = T0 + i * 1_000_000
            w.write(topics.FORCE, wrench(i), t, sequence=i)
            if i >= 1000 and i % 33 == 0:
                w.write_image(topics.CAMERA_IMAGE, png, "png", t, sequence=i)
        path = w.finish()
    with path.open("rb") as f:
        reader = make_reader(f, validate_crcs=True)
        summary = reader.get_summary()
        assert summary is not None
        chunks = sorted(summary.chunk_indexes, key=lambda c: c.message_start_time)
        images = sum(1 for _ in reader.iter_messages(topics=[topics.CAMERA_IMAGE]))
    kinds = [(c.message_start_time < T0 + 1_000_000_000, c.compression) for c in chunks]
    assert kinds and all(comp == "zstd" for early, comp in kinds if early)
    assert any(not early for early, _ in kinds)
    assert all(comp == "" for early, comp in kinds if not early)
    assert images == sum(1 for i in range(1000, 2000) if i % 33 == 0)
    with SessionReader(path) as session:  # the project's own reader (and its CRC checks)
        raw = list(session.iter_raw([topics.CAMERA_IMAGE]))
        forces = sum(1 for _ in session.iter_raw([topics.FORCE]))
    assert len(raw) == images and forces == 2000
