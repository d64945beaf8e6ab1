"""The frame dataset: normalisation as a direct computation, ablations, workers, bad input."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import cv2
import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest
import torch
from torch.utils.data import DataLoader

from estimators.data import (
    FrameDataset,
    Normalisation,
    SequenceDataset,
    loader_worker_init,
)
from estimators.errors import DataError
from estimators.imageinput import IMAGENET_MEAN, IMAGENET_STD, prepare_images
from estimators.samplers import ClipSampler, RowGroupSampler
from estimators.shard_images import _ImageGroup
from schemas.features import ABLATION_INDICES, N_STATE, STATE_FEATURES, Ablation


def _direct(root: Path, split: str) -> dict[str, np.ndarray]:
    """The split's rows read with pyarrow and normalised by hand, in info.json's shard order."""
    info = json.loads((root / "info.json").read_text())
    tables = [pq.read_table(root / s["path"]) for s in info["shards"] if s["split"] == split]
    t = pa.concat_tables(tables)
    state = np.array(t.column("state").to_pylist(), np.float64)
    force = np.array(t.column("force").to_pylist(), np.float64)
    st, fo = info["stats"]["state"], info["stats"]["force"]
    s_std = np.where(np.array(st["std"]) < 1e-8, 1.0, st["std"])
    images = []
    for cell in t.column("image").to_pylist():
        bgr = cv2.imdecode(np.frombuffer(cell["bytes"], np.uint8), cv2.IMREAD_COLOR)
        rgb = bgr[:, :, ::-1].astype(np.float64) / 255.0
        images.append(((rgb - IMAGENET_MEAN) / IMAGENET_STD).transpose(2, 0, 1))
    return {
        "state": (state - st["mean"]) / s_std,
        "force": (force - fo["mean"]) / np.array(fo["std"]),
        "image": np.stack(images),
        "clip": np.array(t.column("clip").to_pylist()),
        "frame_index": np.array(t.column("frame_index").to_pylist()),
    }


def test_samples_equal_a_direct_normalisation(tiny_dataset: Path) -> None:
    want = _direct(tiny_dataset, "val")
    ds = FrameDataset(tiny_dataset, "val", image_size=None)
    assert len(ds) == len(want["state"])
    for row in (0, 17, len(ds) - 1):
        s = ds[row]
        assert s["image"].dtype == torch.uint8 and s["image"].shape[-1] == 3
        net_input = prepare_images(s["image"][None], torch.device("cpu"))[0]
        np.testing.assert_allclose(net_input.numpy(), want["image"][row], atol=1e-5)
        np.testing.assert_allclose(ds.image(row), want["image"][row], atol=1e-5)
        np.testing.assert_allclose(s["state"].numpy(), want["state"][row], atol=1e-4)
        np.testing.assert_allclose(s["force"].numpy(), want["force"][row], atol=1e-5)
        assert s["clip"] == want["clip"][row]
        assert s["frame_index"] == want["frame_index"][row]
        assert s["condition"] == "C"


def test_constant_feature_normalises_to_zero(tiny_dataset: Path) -> None:
    ds = FrameDataset(tiny_dataset, "train", load_images=False)
    qw = STATE_FEATURES.index("qw")
    assert ds.norm.state_std[qw] == 1.0
    assert np.all(ds.state_z[:, qw] == 0.0)
    assert np.all(np.isfinite(ds.state_z))


@pytest.mark.parametrize("ablation", list(Ablation))
def test_ablation_zeroes_exactly_its_group(tiny_dataset: Path, ablation: Ablation) -> None:
    full = FrameDataset(tiny_dataset, "val", load_images=False)
    cut = FrameDataset(tiny_dataset, "val", load_images=False, ablate=ablation)
    zeroed = np.array(ABLATION_INDICES[ablation])
    kept = np.setdiff1d(np.arange(N_STATE), zeroed)
    assert np.all(cut.state_z[:, zeroed] == 0.0)
    np.testing.assert_array_equal(cut.state_z[:, kept], full.state_z[:, kept])
    # The ablated features did carry information (apart from the constant qw).
    informative = zeroed[zeroed != STATE_FEATURES.index("qw")]
    assert np.all(np.abs(full.state_z[:, informative]).max(axis=0) > 0.1)
    np.testing.assert_array_equal(cut[5]["state"].numpy(), cut.state_z[5])


def test_workers_yield_the_same_batches_as_the_main_process(tiny_dataset: Path) -> None:
    ds = FrameDataset(tiny_dataset, "train", image_size=16)
    ds[0]  # opens files in the parent: workers must not reuse them
    sampler = RowGroupSampler(ds.rows, shuffle=True, seed=3)
    main = list(DataLoader(ds, batch_size=16, sampler=sampler))
    pool = list(
        DataLoader(
            ds, batch_size=16, sampler=sampler, num_workers=2, worker_init_fn=loader_worker_init
        )
    )
    assert len(main) == len(pool) == 12
    for a, b in zip(main, pool, strict=True):
        assert a["image"].shape == (16, 16, 16, 3)
        assert torch.equal(a["image"], b["image"])
        assert torch.equal(a["row"], b["row"])


def test_row_group_sampler_is_a_permutation_that_changes_per_epoch(tiny_dataset: Path) -> None:
    rows = FrameDataset(tiny_dataset, "train", load_images=False).rows
    sampler = RowGroupSampler(rows, shuffle=True, seed=0)
    first = list(sampler)
    sampler.set_epoch(1)
    second = list(sampler)
    assert sorted(first) == sorted(second) == list(range(len(rows)))
    assert first != second
    assert list(RowGroupSampler(rows, shuffle=False, seed=0)) == list(range(len(rows)))


def _groups_of(sampler: RowGroupSampler) -> dict[int, int]:
    return {int(r): g for g, rows in enumerate(sampler.groups) for r in rows}


def test_row_group_sampler_mixes_its_window_of_row_groups(tiny_dataset: Path) -> None:
    rows = FrameDataset(tiny_dataset, "train", load_images=False).rows
    narrow = RowGroupSampler(rows, shuffle=True, seed=0, window=1)
    group = _groups_of(narrow)
    assert len(narrow.groups) >= 4
    # window 1: each row group's rows come out together, so a group never reappears later
    order = [group[i] for i in narrow]
    runs = [g for k, g in enumerate(order) if k == 0 or order[k - 1] != g]
    assert len(runs) == len(narrow.groups)
    # window 2: the first 2 groups' rows are interleaved, not one after the other
    pair = RowGroupSampler(rows, shuffle=True, seed=0, window=2)
    head = [group[i] for i in list(pair)[: sum(len(g) for g in pair.groups[:2])]]
    assert len(set(head[: len(head) // 2])) == 2


def test_whole_split_shuffle_reaches_every_row_group_early(tiny_dataset: Path) -> None:
    rows = FrameDataset(tiny_dataset, "train", load_images=False).rows
    sampler = RowGroupSampler(rows, shuffle=True, seed=1, window=None)
    group = _groups_of(sampler)
    first = list(sampler)[: len(rows) // 3]
    assert {group[i] for i in first} == set(range(len(sampler.groups)))
    assert sorted(sampler) == list(range(len(rows)))


def test_clip_sampler_mixes_clips_within_its_window(tiny_dataset: Path) -> None:
    by_clip = SequenceDataset(tiny_dataset, "train", image_size=16, seq_len=4).by_clip
    clip_of = {int(r): c for c, rows in by_clip.items() for r in rows}
    one = [clip_of[i] for i in ClipSampler(by_clip, shuffle=True, seed=0, window=1)]
    assert sum(1 for k in range(1, len(one)) if one[k] != one[k - 1]) == len(by_clip) - 1
    mixed = list(ClipSampler(by_clip, shuffle=True, seed=0, window=len(by_clip)))
    assert sorted(mixed) == sorted(clip_of)
    assert {clip_of[i] for i in mixed[:16]} == set(by_clip)


def test_normalisation_round_trips_through_plain_dicts(tiny_dataset: Path) -> None:
    norm = FrameDataset(tiny_dataset, "val", load_images=False).norm
    back = Normalisation.from_dict(json.loads(json.dumps(norm.to_dict())))
    f = np.array([[0.1, -0.2, -1.5]], np.float32)
    np.testing.assert_allclose(back.force_n(back.force(f)), f, atol=1e-6)
    np.testing.assert_array_equal(back.state_std, norm.state_std)


def test_bad_image_bytes_name_the_shard_and_row(tiny_dataset: Path, tmp_path: Path) -> None:
    root = tmp_path / "ds"
    shutil.copytree(tiny_dataset, root)
    path = root / "data/val/shard-00000.parquet"
    t = pq.read_table(path)
    cells = t.column("image").to_pylist()
    cells[3] = {"bytes": b"\x89PNG broken", "path": None}
    t = t.set_column(
        t.schema.get_field_index("image"), "image", pa.array(cells, t.schema.field("image").type)
    )
    pq.write_table(t, path, row_group_size=24)
    ds = FrameDataset(root, "val")
    ds[2]
    with pytest.raises(DataError, match=r"shard-00000\.parquet row group 0 row 3 \(C_M1_T1_01\)"):
        ds[3]


def test_images_come_from_several_chunks_and_paths(tiny_dataset: Path, tmp_path: Path) -> None:
    """A row group read back in several chunks, or with an image stored as a path, still gives
    each row its own image."""
    root = tmp_path / "ds"
    shutil.copytree(tiny_dataset, root)
    path = root / "data/val/shard-00000.parquet"
    t = pq.read_table(path)
    want = [cell["bytes"] for cell in t.column("image").to_pylist()]
    cells = t.column("image").to_pylist()
    (root / "frame5.png").write_bytes(want[5])
    cells[5] = {"bytes": None, "path": "frame5.png"}
    t = t.set_column(
        t.schema.get_field_index("image"), "image", pa.array(cells, t.schema.field("image").type)
    )
    pq.write_table(t, path, row_group_size=24, write_batch_size=7)
    ds = FrameDataset(root, "val", image_size=None)
    for row in range(len(want)):
        assert ds.encoded_image(row) == want[row]
    # Sliced chunks (non-zero Arrow offsets) map each row to its own bytes.
    col = pq.read_table(tiny_dataset / "data/val/shard-00000.parquet").column("image")
    flat = col.combine_chunks()
    group = _ImageGroup(pa.chunked_array([flat[:5], flat[5:9], flat[9:]]), "test")
    for row in range(len(want)):
        raw, _, _ = group.get(row)
        assert raw is not None and raw.tobytes() == want[row]


def test_missing_shard_is_a_data_error(tiny_dataset: Path, tmp_path: Path) -> None:
    root = tmp_path / "ds"
    shutil.copytree(tiny_dataset, root)
    (root / "data/train/shard-00001.parquet").unlink()
    with pytest.raises(DataError, match=r"shard-00001\.parquet"):
        FrameDataset(root, "train")
    with pytest.raises(DataError, match="test_unseen has no shards"):
        FrameDataset(root, "test_unseen")


def test_batch_normalisation_on_cpu_equals_the_graph_op() -> None:
    """The CPU path (per-channel table look-ups) and the in-graph module give the same batch,
    for a contiguous batch and for a view of one."""
    from estimators.imageinput import ImageInput

    rng = np.random.default_rng(2)
    bgr = torch.from_numpy(rng.integers(0, 256, (3, 8, 8, 3), dtype=np.uint8))
    got = prepare_images(bgr, torch.device("cpu"))
    want = ImageInput()(bgr)
    assert got.shape == (3, 3, 8, 8) and got.dtype == torch.float32
    torch.testing.assert_close(got, want, atol=1e-5, rtol=1e-5)
    rgb = bgr.numpy()[..., ::-1].astype(np.float64) / 255.0
    direct = ((rgb - IMAGENET_MEAN) / IMAGENET_STD).transpose(0, 3, 1, 2)
    np.testing.assert_allclose(got.numpy(), direct, atol=1e-5)
    view = bgr[:, 1:7, 2:5]
    torch.testing.assert_close(
        prepare_images(view, torch.device("cpu")), ImageInput()(view), atol=1e-5, rtol=1e-5
    )
