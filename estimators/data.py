"""Torch datasets over a curated dataset directory (contract 4).

:class:`FrameDataset` gives one sample per row (camera frame): the decoded uint8 image (normalised
per batch on the network's device by ``estimators.imageinput.prepare_images``), the
z-scored state (54 features, contract 2) and the z-scored sensor force, with the row's clip,
condition and frame index. :class:`SequenceDataset` gives the RNN's samples: for each row, the 60
steps of the same clip that end at it, each with its space-time image.

Reading: the small columns (clip, condition, frame index, state, force) of a split are read
once into memory with ``dataset.shards.iter_split_batches``; images are read one memory-mapped
Parquet row group at a time (each image a zero-copy view of the group's buffers) and decoded
per sample, with a small per-process cache, so DataLoader workers each open their own files
lazily (after a fork or spawn nothing is shared). Loader workers run one intra-op torch thread
(:func:`loader_worker_init`).
:class:`RowGroupSampler` shuffles in a row-group-friendly order so random access rarely
re-reads a row group, while each batch still mixes many clips (``SHUFFLE_ROW_GROUPS``).

Normalisation uses the training statistics of ``info.json`` (a run keeps its own copy so it
scores other datasets with the statistics it was trained on). A standard deviation below
``MIN_STD`` (a constant feature) is replaced by 1 so its z-score is 0, not inf.
"""

from __future__ import annotations

import os
from collections import OrderedDict
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import torch
from numpy.typing import NDArray
from torch.utils.data import Dataset

from dataset.errors import DatasetError
from dataset.shards import iter_split_batches, split_shard_paths
from estimators.errors import DataError
from estimators.imageinput import prepare_images
from estimators.info import load_info
from estimators.shard_images import ShardImages, decode_bgr
from schemas.dataset import INFO_FILE, DatasetInfo
from schemas.features import ABLATION_INDICES, N_STATE, Ablation
from schemas.manifest import Split

#: A feature whose training std is below this is treated as constant (std taken as 1).
MIN_STD = 1e-8

#: The RNN's sequence length (steps) and the space-time image's frame offsets (t-20, t-10, t).
SEQ_LEN = 60
SPACE_TIME_OFFSETS: tuple[int, int, int] = (20, 10, 0)

#: Row groups (256 consecutive frames of one clip each) a training shuffle mixes at a time, and
#: the image cache that keeps them: a batch then draws from up to this many clips. At the
#: curated 224 px, about 25 MB of PNG per row group.
SHUFFLE_ROW_GROUPS = 16
#: Clips the RNN's shuffle mixes at a time, and the decoded grey clips its cache keeps.
SHUFFLE_CLIPS = 4

_META_COLUMNS = ["clip", "condition", "frame_index", "state", "force"]

Sample = dict[str, Any]
"""One sample: ``image``, ``state``, ``force`` tensors; ``clip``, ``condition`` (str);
``frame_index`` (int); ``row`` (int, the row's position in the split)."""


def _safe_std(std: NDArray[np.float32]) -> NDArray[np.float32]:
    out = std.astype(np.float32).copy()
    out[~np.isfinite(out) | (out < MIN_STD)] = 1.0
    return out


@dataclass(frozen=True)
class Normalisation:
    """z-score statistics of state (54) and force (3), from a dataset's training split."""

    state_mean: NDArray[np.float32]
    state_std: NDArray[np.float32]
    force_mean: NDArray[np.float32]
    force_std: NDArray[np.float32]

    @classmethod
    def from_info(cls, info: DatasetInfo, source: str = INFO_FILE) -> Normalisation:
        """Take ``stats['state']`` and ``stats['force']`` of ``info.json``."""
        try:
            state, force = info.stats["state"], info.stats["force"]
        except KeyError as exc:
            raise DataError(f"{source}: stats has no {exc.args[0]!r} entry") from exc
        if len(state.mean) != N_STATE or len(force.mean) != 3:
            raise DataError(
                f"{source}: stats sizes state {len(state.mean)} force {len(force.mean)}, "
                f"expected {N_STATE} and 3"
            )
        return cls(
            np.asarray(state.mean, np.float32),
            _safe_std(np.asarray(state.std, np.float32)),
            np.asarray(force.mean, np.float32),
            _safe_std(np.asarray(force.std, np.float32)),
        )

    def to_dict(self) -> dict[str, list[float]]:
        """Plain lists, for ``config.json`` and checkpoints."""
        return {
            "state_mean": self.state_mean.tolist(),
            "state_std": self.state_std.tolist(),
            "force_mean": self.force_mean.tolist(),
            "force_std": self.force_std.tolist(),
        }

    @classmethod
    def from_dict(cls, raw: dict[str, list[float]]) -> Normalisation:
        """Inverse of :meth:`to_dict`."""
        try:
            return cls(
                np.asarray(raw["state_mean"], np.float32),
                _safe_std(np.asarray(raw["state_std"], np.float32)),
                np.asarray(raw["force_mean"], np.float32),
                _safe_std(np.asarray(raw["force_std"], np.float32)),
            )
        except KeyError as exc:
            raise DataError(f"normalisation lacks {exc.args[0]!r}") from exc

    def state(self, x: NDArray[np.float32]) -> NDArray[np.float32]:
        """z-score raw state rows (..., 54)."""
        return ((x - self.state_mean) / self.state_std).astype(np.float32)

    def force(self, f_n: NDArray[np.float32]) -> NDArray[np.float32]:
        """z-score sensor force (..., 3) in N."""
        return ((f_n - self.force_mean) / self.force_std).astype(np.float32)

    def force_n(self, z: NDArray[np.float32]) -> NDArray[np.float32]:
        """Back from z-scores to force in N (sensor frame)."""
        return (z * self.force_std + self.force_mean).astype(np.float32)


def ablate_state(z: NDArray[np.float32], ablate: Ablation | None) -> NDArray[np.float32]:
    """Zero the ablated features of a *normalised* state (..., 54): the feature then carries no
    information (it sits at its training mean). Returns ``z`` itself when ``ablate`` is None."""
    if ablate is None:
        return z
    out = z.copy()
    out[..., list(ABLATION_INDICES[Ablation(ablate)])] = 0.0
    return out


def decode_png(data: bytes, where: str, grey: bool = False) -> NDArray[np.uint8]:
    """Decode PNG (or any cv2 format) bytes to RGB (H, W, 3) or grey (H, W) uint8."""
    buf = np.frombuffer(data, dtype=np.uint8)
    flag = cv2.IMREAD_GRAYSCALE if grey else cv2.IMREAD_COLOR
    img = cv2.imdecode(buf, flag) if buf.size else None
    if img is None:
        raise DataError(f"{where}: image bytes do not decode ({len(data)} bytes)")
    if grey:
        return np.asarray(img, dtype=np.uint8)
    return np.asarray(cv2.cvtColor(img, cv2.COLOR_BGR2RGB), dtype=np.uint8)


def _resize(img: NDArray[np.uint8], size: int | None) -> NDArray[np.uint8]:
    if size is None or (img.shape[0] == size and img.shape[1] == size):
        return img
    interp = cv2.INTER_AREA if img.shape[0] > size else cv2.INTER_LINEAR
    return np.asarray(cv2.resize(img, (size, size), interpolation=interp), dtype=np.uint8)


def _fixed_list(col: pa.ChunkedArray | pa.Array, width: int, name: str, where: str) -> NDArray[Any]:
    arr = col.combine_chunks() if isinstance(col, pa.ChunkedArray) else col
    if arr.null_count:
        raise DataError(f"{where}: column {name!r} has {arr.null_count} null rows")
    flat = np.asarray(arr.flatten().to_numpy(zero_copy_only=False), dtype=np.float32)
    if flat.size != len(arr) * width:
        raise DataError(f"{where}: column {name!r} rows are not {width} values long")
    return flat.reshape(len(arr), width)


@dataclass(frozen=True)
class SplitRows:
    """The small columns of one split, in shard order, plus where each row's image lives."""

    clip: list[str]
    condition: list[str]
    frame_index: NDArray[np.int64]
    state: NDArray[np.float32]
    """Raw state (n, 54), SI units."""
    force_n: NDArray[np.float32]
    """Raw sensor force (n, 3), N, sensor frame."""
    shard: NDArray[np.int64]
    row_group: NDArray[np.int64]
    offset: NDArray[np.int64]
    shard_paths: list[Path]

    def __len__(self) -> int:
        return len(self.clip)


def read_split_rows(root: Path, split: Split | str) -> SplitRows:
    """Read a split's small columns (through ``dataset.shards.iter_split_batches``, one row
    group at a time, shards in ``info.json``'s order) and where each row's image lives."""
    split = Split(split)
    try:
        paths = split_shard_paths(root, split)
    except DatasetError as exc:
        raise DataError(str(exc)) from exc
    if not paths:
        raise DataError(f"{root / INFO_FILE}: split {split} has no shards")
    layout: list[tuple[int, int, int]] = []  # (shard, row group, rows) of non-empty row groups
    for si, path in enumerate(paths):
        try:
            pf = pq.ParquetFile(path)
        except (OSError, pa.ArrowException) as exc:
            raise DataError(f"{path}: cannot open shard: {exc}") from exc
        with pf:
            missing = [c for c in (*_META_COLUMNS, "image") if c not in pf.schema_arrow.names]
            if missing:
                raise DataError(f"{path}: shard lacks column(s) {missing}")
            for rg in range(pf.num_row_groups):
                n = pf.metadata.row_group(rg).num_rows
                if n:
                    layout.append((si, rg, n))
    clips: list[str] = []
    conds: list[str] = []
    frames: list[NDArray[np.int64]] = []
    states: list[NDArray[np.float32]] = []
    forces: list[NDArray[np.float32]] = []
    loc: list[NDArray[np.int64]] = []
    try:
        batches = iter_split_batches(root, split, columns=_META_COLUMNS)
        for k, batch in enumerate(batches):
            if k >= len(layout) or batch.num_rows != layout[k][2]:
                raise DataError(f"{root}: split {split}: shard row groups changed while reading")
            si, rg, n = layout[k]
            where = f"{paths[si]} row group {rg}"
            clips.extend(str(x) for x in batch.column("clip").to_pylist())
            conds.extend(str(x) for x in batch.column("condition").to_pylist())
            frames.append(np.asarray(batch.column("frame_index").to_numpy(), dtype=np.int64))
            states.append(_fixed_list(batch.column("state"), N_STATE, "state", where))
            forces.append(_fixed_list(batch.column("force"), 3, "force", where))
            loc.append(
                np.stack([np.full(n, si), np.full(n, rg), np.arange(n)], axis=1).astype(np.int64)
            )
    except DatasetError as exc:
        raise DataError(str(exc)) from exc
    if len(loc) != len(layout):
        raise DataError(f"{root}: split {split}: fewer row groups read than the shards hold")
    where_all = np.concatenate(loc)
    return SplitRows(
        clip=clips,
        condition=conds,
        frame_index=np.concatenate(frames),
        state=np.concatenate(states),
        force_n=np.concatenate(forces),
        shard=where_all[:, 0],
        row_group=where_all[:, 1],
        offset=where_all[:, 2],
        shard_paths=paths,
    )


def loader_worker_init(worker_id: int) -> None:
    """A DataLoader worker's set-up: one intra-op torch thread. A worker decodes one sample at
    a time; more threads only contend with the training process and the other workers (two
    threads per worker beside a training job halve the loader's rate). OpenCV's pool is left
    alone: reconfiguring it in a forked child whose parent had used it deadlocks, and PNG
    decoding runs on one thread anyway."""
    del worker_id
    torch.set_num_threads(1)


def collate_samples(samples: Sequence[Sample]) -> Sample:
    """A batch of samples, as ``torch``'s default collate makes it (tensors stacked, ints as an
    int64 tensor, strings as lists), but stacked by NumPy in the calling thread: ``torch.stack``
    fans out to the intra-op pool, whose threads spin and stall on a loaded machine (tens of ms
    for one batch of images) while a copy needs no parallelism."""
    out: Sample = {}
    for key, first in samples[0].items():
        values = [s[key] for s in samples]
        if isinstance(first, torch.Tensor):
            out[key] = torch.from_numpy(np.stack([v.numpy() for v in values]))
        elif isinstance(first, int):
            out[key] = torch.tensor(values, dtype=torch.int64)
        else:
            out[key] = values
    return out


class FrameDataset(Dataset[Sample]):
    """One sample per row of ``split``: image (S, S, 3) uint8 in OpenCV's BGR order, as
    decoded (or an empty tensor when ``load_images`` is False, for S), state (54,) z-scored
    then ablated, force (3,) z-scored.

    The image is normalised per batch where the network runs:
    ``estimators.imageinput.prepare_images(batch["image"], device)`` gives the ImageNet-
    normalised RGB (N, 3, S, S) float32 batch (the colour flip folded into that op). So a
    sample costs one PNG decode over a zero-copy view of the memory-mapped shard, and nothing
    else on the loader's CPU.

    ``image_size``: the network's input side; images of another size are resized (area
    interpolation when shrinking); None keeps the curated size. ``normalisation``: None takes
    the dataset's own training statistics.
    """

    def __init__(
        self,
        root: Path,
        split: Split | str,
        *,
        image_size: int | None = 224,
        ablate: Ablation | None = None,
        normalisation: Normalisation | None = None,
        load_images: bool = True,
        cache_row_groups: int = SHUFFLE_ROW_GROUPS,
    ) -> None:
        self.root = Path(root)
        self.split = Split(split)
        self.info = load_info(self.root)
        self.norm = normalisation or Normalisation.from_info(self.info, str(self.root / INFO_FILE))
        self.rows = read_split_rows(self.root, self.split)
        self.image_size = image_size
        self.ablate = Ablation(ablate) if ablate is not None else None
        self.load_images = load_images
        self.state_z = ablate_state(self.norm.state(self.rows.state), self.ablate)
        self.force_z = self.norm.force(self.rows.force_n)
        self._images = ShardImages(self.root, self.rows, cache_row_groups)

    def __len__(self) -> int:
        return len(self.rows)

    def encoded_image(self, row: int) -> bytes:
        """One row's image as stored (PNG bytes)."""
        return self._images.image_bytes(row)[0]

    def bgr(self, row: int) -> NDArray[np.uint8]:
        """One row's frame at the network's size, (S, S, 3) uint8 BGR (the sample's image)."""
        raw, where = self._images.image_buffer(row)
        return _resize(decode_bgr(raw, where), self.image_size)

    def image(self, row: int) -> NDArray[np.float32]:
        """The network input of one row, (3, S, S) float32 ImageNet-normalised RGB."""
        batch = torch.from_numpy(self.bgr(row))[None]
        return np.asarray(prepare_images(batch, torch.device("cpu"))[0].numpy(), np.float32)

    def grey(self, row: int, size: int | None) -> NDArray[np.uint8]:
        """One row's frame in grey (S, S) uint8, for space-time images."""
        raw, where = self._images.image_buffer(row)
        return _resize(decode_bgr(raw, where, grey=True), size)

    def __getitem__(self, row: int) -> Sample:
        if not 0 <= row < len(self):
            raise IndexError(row)
        image = torch.from_numpy(self.bgr(row)) if self.load_images else torch.empty(0)
        return {
            "image": image,
            "state": torch.from_numpy(self.state_z[row]),
            "force": torch.from_numpy(self.force_z[row]),
            "clip": self.rows.clip[row],
            "condition": self.rows.condition[row],
            "frame_index": int(self.rows.frame_index[row]),
            "row": row,
        }


def clip_positions(rows: SplitRows) -> tuple[dict[str, NDArray[np.int64]], NDArray[np.int64]]:
    """Per clip, its split rows ordered by frame index; and for each row its position in it."""
    order: dict[str, list[int]] = {}
    for i, c in enumerate(rows.clip):
        order.setdefault(c, []).append(i)
    by_clip: dict[str, NDArray[np.int64]] = {}
    pos = np.zeros(len(rows), np.int64)
    for c, idx in order.items():
        arr = np.asarray(idx, np.int64)
        arr = arr[np.argsort(rows.frame_index[arr], kind="stable")]
        by_clip[c] = arr
        pos[arr] = np.arange(len(arr))
    return by_clip, pos


class SequenceDataset(Dataset[Sample]):
    """The RNN's samples: for the row at clip position p, the ``seq_len`` steps p-seq_len+1..p
    of the same clip, each with its space-time image and z-scored (ablated) state; the target
    is the force at p (the last step).

    A space-time image stacks the grey frames at clip positions p-20, p-10 and p (positions in
    the clip's kept rows, ordered by frame index), each minus the clip's mean grey image (over
    all its rows in this split), divided by 255: values in [-1, 1], no ImageNet statistics.
    Positions before the clip's first row are clamped to it (the sequence and the offsets
    repeat the first frame), so a sample never reads another clip and every row has one.
    Decoded grey clips are cached per process (``cache_clips``); :class:`ClipSampler` visits
    clips a few at a time to keep that cache warm.
    """

    def __init__(
        self,
        root: Path,
        split: Split | str,
        *,
        image_size: int | None = 224,
        ablate: Ablation | None = None,
        normalisation: Normalisation | None = None,
        seq_len: int = SEQ_LEN,
        offsets: Sequence[int] = SPACE_TIME_OFFSETS,
        cache_clips: int = SHUFFLE_CLIPS,
    ) -> None:
        if seq_len < 1 or len(offsets) != 3 or any(o < 0 for o in offsets):
            raise DataError(
                f"seq_len {seq_len} must be > 0 and offsets {offsets} three values >= 0"
            )
        self.frames = FrameDataset(
            root,
            split,
            image_size=image_size,
            ablate=ablate,
            normalisation=normalisation,
            load_images=False,
            cache_row_groups=2,
        )
        self.rows = self.frames.rows
        self.seq_len = seq_len
        self.offsets = tuple(int(o) for o in offsets)
        self.image_size = image_size
        self.by_clip, self.position = clip_positions(self.rows)
        self.cache_size = max(1, cache_clips)
        self._pid = -1
        self._clips: OrderedDict[str, tuple[NDArray[np.uint8], NDArray[np.float32]]] = OrderedDict()

    def __len__(self) -> int:
        return len(self.rows)

    def __getstate__(self) -> dict[str, Any]:
        state = self.__dict__.copy()
        state["_pid"], state["_clips"] = -1, OrderedDict()
        return state

    def steps(self, row: int) -> NDArray[np.int64]:
        """Split rows of the ``seq_len`` steps ending at ``row`` (clamped at the clip's start)."""
        clip_rows = self.by_clip[self.rows.clip[row]]
        p = int(self.position[row])
        pos = np.clip(np.arange(p - self.seq_len + 1, p + 1), 0, None)
        return clip_rows[pos]

    def _clip(self, clip: str) -> tuple[NDArray[np.uint8], NDArray[np.float32]]:
        if self._pid != os.getpid():
            self._pid, self._clips = os.getpid(), OrderedDict()
        hit = self._clips.get(clip)
        if hit is not None:
            self._clips.move_to_end(clip)
            return hit
        rows = self.by_clip[clip]
        grey = np.stack([self.frames.grey(int(r), self.image_size) for r in rows])
        mean = grey.mean(axis=0, dtype=np.float64).astype(np.float32)
        self._clips[clip] = (grey, mean)
        while len(self._clips) > self.cache_size:
            self._clips.popitem(last=False)
        return grey, mean

    def space_time(self, row: int) -> NDArray[np.float32]:
        """The space-time image (3, S, S) of one row: frames p-20, p-10, p minus the clip mean."""
        grey, mean = self._clip(self.rows.clip[row])
        p = int(self.position[row])
        chans = [grey[max(p - o, 0)].astype(np.float32) - mean for o in self.offsets]
        return np.asarray(np.stack(chans) / np.float32(255.0), dtype=np.float32)

    def __getitem__(self, row: int) -> Sample:
        if not 0 <= row < len(self):
            raise IndexError(row)
        steps = self.steps(row)
        grey, mean = self._clip(self.rows.clip[row])
        pos = self.position[steps]
        idx = np.clip(pos[:, None] - np.asarray(self.offsets)[None, :], 0, None)
        images = (grey[idx].astype(np.float32) - mean) / np.float32(255.0)
        return {
            "image": torch.from_numpy(np.ascontiguousarray(images)),
            "state": torch.from_numpy(self.frames.state_z[steps]),
            "force": torch.from_numpy(self.frames.force_z[row]),
            "clip": self.rows.clip[row],
            "condition": self.rows.condition[row],
            "frame_index": int(self.rows.frame_index[row]),
            "row": row,
        }
