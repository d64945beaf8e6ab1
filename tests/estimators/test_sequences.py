"""The RNN's sequences and space-time images stay inside one clip."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import cv2
import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from estimators.data import SequenceDataset

SEQ = 12


@pytest.fixture(scope="module")
def seq_ds(tiny_dataset: Path) -> SequenceDataset:
    return SequenceDataset(tiny_dataset, "train", image_size=16, seq_len=SEQ, offsets=(6, 3, 0))


def test_every_sequence_stays_in_its_clip_and_ends_at_its_row(seq_ds: SequenceDataset) -> None:
    rows = seq_ds.rows
    clips = np.array(rows.clip)
    for row in range(len(seq_ds)):
        steps = seq_ds.steps(row)
        assert len(steps) == SEQ and steps[-1] == row
        assert np.all(clips[steps] == clips[row])
        frames = rows.frame_index[steps]
        want = np.clip(np.arange(frames[-1] - SEQ + 1, frames[-1] + 1), 0, None)
        np.testing.assert_array_equal(frames, want)  # clamped at the clip's first frame


def _grey_clip(root: Path, clip: str, size: int) -> np.ndarray:
    info = json.loads((root / "info.json").read_text())
    frames: dict[int, np.ndarray] = {}
    for shard in info["shards"]:
        t = pq.read_table(root / shard["path"]).to_pylist()
        for r in t:
            if r["clip"] == clip:
                g = cv2.imdecode(np.frombuffer(r["image"]["bytes"], np.uint8), cv2.IMREAD_GRAYSCALE)
                frames[r["frame_index"]] = cv2.resize(g, (size, size), interpolation=cv2.INTER_AREA)
    return np.stack([frames[k] for k in sorted(frames)]).astype(np.float64)


def test_space_time_images_equal_a_direct_computation(
    tiny_dataset: Path, seq_ds: SequenceDataset
) -> None:
    rows = seq_ds.rows
    for clip in ("L2_M1_T1_00", "R2_M1_T1_00"):
        grey = _grey_clip(tiny_dataset, clip, 16)
        mean = grey.mean(axis=0)
        for frame in (0, 4, 40):
            row = next(
                i for i in range(len(rows)) if rows.clip[i] == clip and rows.frame_index[i] == frame
            )
            want = np.stack([grey[max(frame - o, 0)] - mean for o in (6, 3, 0)]) / 255.0
            np.testing.assert_allclose(seq_ds.space_time(row), want, atol=1e-5)
            sample = seq_ds[row]
            assert sample["image"].shape == (SEQ, 3, 16, 16)
            np.testing.assert_allclose(sample["image"][-1].numpy(), want, atol=1e-5)
            np.testing.assert_array_equal(
                sample["state"].numpy(), seq_ds.frames.state_z[seq_ds.steps(row)]
            )


def test_rows_interleaved_across_clips_give_the_same_samples(
    tiny_dataset: Path, seq_ds: SequenceDataset, tmp_path: Path
) -> None:
    root = tmp_path / "shuffled"
    shutil.copytree(tiny_dataset, root)
    path = root / "data/train/shard-00000.parquet"  # holds two clips
    t = pq.read_table(path)
    perm = np.random.default_rng(0).permutation(t.num_rows)
    pq.write_table(t.take(pa.array(perm)), path, row_group_size=24)
    other = SequenceDataset(root, "train", image_size=16, seq_len=SEQ, offsets=(6, 3, 0))
    key = {
        (c, int(f)): i
        for i, (c, f) in enumerate(zip(seq_ds.rows.clip, seq_ds.rows.frame_index, strict=True))
    }
    for row in range(0, len(other), 7):
        a = other[row]
        b = seq_ds[key[(a["clip"], a["frame_index"])]]
        np.testing.assert_array_equal(a["image"].numpy(), b["image"].numpy())
        np.testing.assert_array_equal(a["state"].numpy(), b["state"].numpy())
        np.testing.assert_array_equal(a["force"].numpy(), b["force"].numpy())
