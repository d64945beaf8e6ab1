"""The images of a split's shards, read as a training loader needs them: row groups
memory-mapped, each image a zero-copy view of the Parquet binary column's buffers, a small
cache of row groups per process, PNG decoded straight to uint8 BGR."""

from __future__ import annotations

import os
from collections import OrderedDict
from pathlib import Path
from typing import TYPE_CHECKING, Any

import cv2
import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
from numpy.typing import NDArray

from estimators.errors import DataError

if TYPE_CHECKING:
    from estimators.data import SplitRows


class _Binary:
    """One Arrow binary column chunk as NumPy views: value i is ``data[offsets[i]:offsets[i+1]]``
    (no copy), ``None`` where the row is null."""

    def __init__(self, arr: pa.Array) -> None:
        if not (pa.types.is_binary(arr.type) or pa.types.is_large_binary(arr.type)):
            raise TypeError(f"{arr.type} is not binary")
        width = np.int64 if pa.types.is_large_binary(arr.type) else np.int32
        _, off_buf, data_buf = arr.buffers()
        n = len(arr)
        self.offsets = np.frombuffer(off_buf, dtype=width)[arr.offset : arr.offset + n + 1]
        self.data: NDArray[np.uint8] = (
            np.frombuffer(data_buf, dtype=np.uint8)
            if data_buf is not None
            else np.zeros(0, np.uint8)
        )
        self.valid: NDArray[np.bool_] | None = (
            np.asarray(arr.is_valid().to_numpy(zero_copy_only=False), dtype=bool)
            if arr.null_count
            else None
        )

    def get(self, i: int) -> NDArray[np.uint8] | None:
        if self.valid is not None and not self.valid[i]:
            return None
        return self.data[int(self.offsets[i]) : int(self.offsets[i + 1])]


class _ImageGroup:
    """The image column of one row group, memory-mapped: per chunk, the ``bytes`` and ``path``
    fields as zero-copy views of Arrow's offset and data buffers."""

    def __init__(self, col: pa.ChunkedArray, where: str) -> None:
        if not pa.types.is_struct(col.type):
            raise DataError(f"{where}: column 'image' is {col.type}, expected struct<bytes, path>")
        names = [col.type.field(i).name for i in range(col.type.num_fields)]
        if "bytes" not in names or "path" not in names:
            raise DataError(f"{where}: column 'image' is {col.type}, expected struct<bytes, path>")
        self.chunks: list[tuple[_Binary, pa.Array]] = []
        for chunk in col.chunks:
            fields = chunk.flatten()  # child arrays with the struct's offset and nulls applied
            raw = fields[names.index("bytes")]
            try:
                self.chunks.append((_Binary(raw), fields[names.index("path")]))
            except TypeError as exc:
                raise DataError(f"{where}: image bytes field is {raw.type}: {exc}") from exc
        self.starts = np.cumsum([0] + [len(c) for c in col.chunks])

    def get(self, row: int) -> tuple[NDArray[np.uint8] | None, pa.Array, int]:
        k = int(np.searchsorted(self.starts, row, side="right")) - 1
        i = row - int(self.starts[k])
        data, paths = self.chunks[k]
        return data.get(i), paths, i


class ShardImages:
    """Reads image bytes by row, a row group at a time, with an LRU of row groups. Shards are
    memory-mapped and opened lazily, and forgotten when the process changes (DataLoader
    workers); an image is a view of the mapped row group, not a copy."""

    def __init__(self, root: Path, rows: SplitRows, cache_row_groups: int) -> None:
        self.root = root
        self.rows = rows
        self.cache_size = max(1, cache_row_groups)
        self._pid = -1
        self._files: dict[int, pq.ParquetFile] = {}
        self._cache: OrderedDict[tuple[int, int], _ImageGroup] = OrderedDict()

    def __getstate__(self) -> dict[str, Any]:
        state = self.__dict__.copy()
        state["_pid"], state["_files"], state["_cache"] = -1, {}, OrderedDict()
        return state

    def _group(self, shard: int, rg: int) -> _ImageGroup:
        if self._pid != os.getpid():
            self._pid, self._files, self._cache = os.getpid(), {}, OrderedDict()
        key = (shard, rg)
        hit = self._cache.get(key)
        if hit is not None:
            self._cache.move_to_end(key)
            return hit
        path = self.rows.shard_paths[shard]
        try:
            pf = self._files.get(shard)
            if pf is None:
                pf = self._files[shard] = pq.ParquetFile(path, memory_map=True)
            col = pf.read_row_group(rg, columns=["image"]).column("image")
        except (OSError, pa.ArrowException) as exc:
            raise DataError(f"{path} row group {rg}: cannot read images: {exc}") from exc
        got = _ImageGroup(col, f"{path} row group {rg}")
        self._cache[key] = got
        while len(self._cache) > self.cache_size:
            self._cache.popitem(last=False)
        return got

    def image_buffer(self, row: int) -> tuple[NDArray[np.uint8], str]:
        """The encoded image of a split row (a read-only view) and where it came from."""
        r = self.rows
        shard, rg, off = int(r.shard[row]), int(r.row_group[row]), int(r.offset[row])
        raw, paths, i = self._group(shard, rg).get(off)
        where = f"{r.shard_paths[shard]} row group {rg} row {off} ({r.clip[row]})"
        if raw is None:
            rel = paths[i].as_py()
            if not rel:
                raise DataError(f"{where}: image has neither bytes nor path")
            try:
                raw = np.frombuffer((self.root / rel).read_bytes(), dtype=np.uint8)
            except OSError as exc:
                raise DataError(f"{where}: image file {rel}: {exc.strerror}") from exc
        return raw, where

    def image_bytes(self, row: int) -> tuple[bytes, str]:
        """The encoded image of a split row as ``bytes`` (a copy) and where it came from."""
        raw, where = self.image_buffer(row)
        return raw.tobytes(), where


def decode_bgr(buf: NDArray[np.uint8], where: str, grey: bool = False) -> NDArray[np.uint8]:
    """Decode encoded image bytes (a NumPy view) to BGR (H, W, 3) or grey (H, W) uint8."""
    flag = cv2.IMREAD_GRAYSCALE if grey else cv2.IMREAD_COLOR
    img = cv2.imdecode(buf, flag) if buf.size else None
    if img is None:
        raise DataError(f"{where}: image bytes do not decode ({buf.size} bytes)")
    return np.asarray(img, dtype=np.uint8)
