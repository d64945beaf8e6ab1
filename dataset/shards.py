"""Parquet shards of a curated dataset (contract 4): their schema, writing, and reading.

One row per camera frame, columns as ``schemas.dataset.ROW_COLUMNS``. Every shard carries the
Hugging Face ``huggingface`` schema metadata, so ``datasets.load_dataset("parquet")`` decodes
``image`` (a struct of PNG ``bytes`` and ``path``) as an image; pyarrow, polars and DuckDB read
the shards as they are. Writing is deterministic (fixed row groups, compression and metadata,
no timestamps), and a shard appears under its final name only when whole.
"""

from __future__ import annotations

import hashlib
import json
import queue
import threading
from collections.abc import Iterator
from dataclasses import dataclass
from functools import cache
from pathlib import Path
from typing import BinaryIO

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from dataset.errors import DatasetError
from schemas.dataset import DATA_DIR, INFO_FILE, ROW_COLUMNS, ShardInfo, load_dataset_info
from schemas.errors import SchemaError
from schemas.files import atomic_path
from schemas.manifest import Split

#: A shard's file name under ``data/{split}/``.
SHARD_PATTERN = "shard-{index:05d}.parquet"
#: Rows per Parquet row group (the unit ``iter_split_batches`` yields).
ROW_GROUP_ROWS = 256
#: Compression of every column but the (already compressed) PNG bytes.
COMPRESSION = "zstd"
COMPRESSION_LEVEL = 3
#: Columns stored with dictionary encoding (few distinct values).
DICTIONARY_COLUMNS = ("clip", "condition", "configuration", "material", "tool")
#: Bytes a row costs besides its image (arrays, strings, overhead), for sizing shards.
ROW_OVERHEAD_BYTES = 512

_SCALAR_TYPES: dict[str, pa.DataType] = {
    "string": pa.string(),
    "int32": pa.int32(),
    "float64": pa.float64(),
    "float32": pa.float32(),
}
_HF_DTYPES = {"string": "string", "int32": "int32", "float64": "float64", "float32": "float32"}


class ShardError(DatasetError):
    """A shard cannot be written or read, or a split has none."""


IMAGE_TYPE = pa.struct([pa.field("bytes", pa.binary()), pa.field("path", pa.string())])


def _arrow_type(kind: str, length: int | None) -> pa.DataType:
    if kind == "image":
        return IMAGE_TYPE
    scalar = _SCALAR_TYPES[kind]
    if length is None:
        return scalar
    return pa.list_(scalar, length)


def _hf_feature(kind: str, length: int | None) -> dict[str, object]:
    if kind == "image":
        return {"_type": "Image"}
    value: dict[str, object] = {"dtype": _HF_DTYPES[kind], "_type": "Value"}
    if length is None:
        return value
    # "Sequence" with a length: read by datasets 2.x to 5.x alike (5.x maps it to List).
    return {"feature": value, "length": length, "_type": "Sequence"}


def huggingface_metadata() -> bytes:
    """The ``huggingface`` schema metadata: the ``datasets`` Features of a row."""
    features = {name: _hf_feature(kind, n) for name, (kind, n) in ROW_COLUMNS.items()}
    return json.dumps({"info": {"features": features}}, sort_keys=False).encode()


@cache
def shard_schema() -> pa.Schema:
    """The Arrow schema of every shard, with its ``huggingface`` metadata."""
    fields = [
        pa.field(name, _arrow_type(kind, n), nullable=(kind == "image"))
        for name, (kind, n) in ROW_COLUMNS.items()
    ]
    return pa.schema(fields, metadata={b"huggingface": huggingface_metadata()})


def _column_compression() -> dict[str, str]:
    out = {name: COMPRESSION for name in ROW_COLUMNS if name != "image"}
    out["image.bytes"] = "none"
    out["image.path"] = COMPRESSION
    return out


class _HashedFile:
    """A binary file that Parquet writes into while a second thread hashes what was written
    (hashlib releases the GIL), so the shard's sha256 costs no pass over the file after it."""

    closed = False

    def __init__(self, f: BinaryIO) -> None:
        self._f = f
        self._size = 0
        self._digest = hashlib.sha256()
        self._blocks: queue.SimpleQueue[bytes | None] = queue.SimpleQueue()
        self._thread = threading.Thread(target=self._hash, name="shard-sha256", daemon=True)
        self._thread.start()

    def _hash(self) -> None:
        while (block := self._blocks.get()) is not None:
            self._digest.update(block)

    def write(self, data: bytes) -> int:
        block = data if isinstance(data, bytes) else bytes(data)  # queued: must not change
        self._blocks.put(block)
        self._size += len(block)
        return self._f.write(block)

    def tell(self) -> int:
        return self._size

    def flush(self) -> None:
        self._f.flush()

    def writable(self) -> bool:
        return True

    def seekable(self) -> bool:
        return False

    def close(self) -> None:
        self.closed = True

    def finish(self) -> tuple[str, int]:
        """Wait for the hash: (sha256 of every byte written, their count)."""
        self._blocks.put(None)
        self._thread.join()
        return self._digest.hexdigest(), self._size


def write_table_atomic(table: pa.Table, path: Path) -> tuple[str, int]:
    """Write ``table`` to ``path`` via a temporary name; returns (sha256, size in bytes)."""
    codecs = _column_compression()
    try:
        with atomic_path(path) as tmp, open(tmp, "wb") as f:
            sink = _HashedFile(f)
            try:
                pq.write_table(
                    table,
                    sink,
                    row_group_size=ROW_GROUP_ROWS,
                    compression=codecs,
                    compression_level={
                        name: COMPRESSION_LEVEL
                        for name, codec in codecs.items()
                        if codec == COMPRESSION
                    },
                    use_dictionary=list(DICTIONARY_COLUMNS),
                    write_statistics=True,
                    version="2.6",
                )
            finally:
                sha, size = sink.finish()
    except OSError as exc:
        raise ShardError(f"{path}: cannot write shard: {exc.strerror or exc}") from exc
    return sha, size


def row_bytes(table: pa.Table) -> list[int]:
    """An estimate of each row's share of a shard's size, bytes."""
    images = table.column("image").combine_chunks()
    data = images.field("bytes")
    if data.null_count:  # never in curated rows; pyarrow's null handling imports pandas
        import pyarrow.compute as pc  # here: its import costs every curation worker 40 ms

        lengths = pc.binary_length(data).fill_null(0).to_pylist()
    else:  # the steps of its int32 offsets buffer
        offsets = np.frombuffer(data.buffers()[1], dtype=np.int32)
        lengths = np.diff(offsets[data.offset : data.offset + len(data) + 1]).tolist()
    return [int(v) + ROW_OVERHEAD_BYTES for v in lengths]


@dataclass
class _Pending:
    tables: list[pa.Table]
    rows: int
    size_bytes: int
    clips: list[str]


class SplitShardWriter:
    """Cuts one split's rows (added clip by clip, in order) into shards of at most
    ``max_rows`` rows and about ``max_bytes`` bytes, numbered from 0."""

    def __init__(self, root: Path, split: Split, max_rows: int, max_bytes: int) -> None:
        self.root = root
        self.split = split
        self.max_rows = max_rows
        self.max_bytes = max_bytes
        self.shards: list[ShardInfo] = []
        self._pending = _Pending([], 0, 0, [])

    def add(self, clip: str, table: pa.Table) -> None:
        """Append one clip's rows (a table of ``shard_schema()``), cutting shards as needed."""
        sizes = row_bytes(table)
        start, run_bytes = 0, 0
        for i, size in enumerate(sizes):
            rows = self._pending.rows + (i - start)
            if rows > 0 and (
                rows + 1 > self.max_rows
                or self._pending.size_bytes + run_bytes + size > self.max_bytes
            ):
                self._take(clip, table, start, i, run_bytes)
                self._flush()
                start, run_bytes = i, 0
            run_bytes += size
        self._take(clip, table, start, table.num_rows, run_bytes)

    def _take(self, clip: str, table: pa.Table, start: int, stop: int, size_bytes: int) -> None:
        if stop <= start:
            return
        self._pending.tables.append(table.slice(start, stop - start))
        self._pending.rows += stop - start
        self._pending.size_bytes += size_bytes
        if not self._pending.clips or self._pending.clips[-1] != clip:
            self._pending.clips.append(clip)

    def _flush(self) -> None:
        if self._pending.rows == 0:
            return
        index = len(self.shards)
        rel = f"{DATA_DIR}/{self.split.value}/{SHARD_PATTERN.format(index=index)}"
        # Written as the clips' chunks lie (combining them would copy every image once more):
        # the row groups are the same, and the chunks follow from the inputs alone.
        table = pa.concat_tables(self._pending.tables)
        sha, size = write_table_atomic(table.cast(shard_schema()), self.root / rel)
        self.shards.append(
            ShardInfo(
                path=rel,
                split=self.split,
                rows=table.num_rows,
                sha256=sha,
                size_bytes=size,
                clips=list(self._pending.clips),
            )
        )
        self._pending = _Pending([], 0, 0, [])

    def close(self) -> list[ShardInfo]:
        """Write the last shard; the list of every shard written."""
        self._flush()
        return self.shards


# -- reading -----------------------------------------------------------------------------


def split_shard_paths(root: Path, split: Split) -> list[Path]:
    """The shard files of ``split`` in order: from ``info.json`` when present, else the files
    under ``data/{split}/``."""
    root = Path(root)
    info_path = root / INFO_FILE
    if info_path.exists():
        try:
            info = load_dataset_info(info_path)
        except SchemaError as exc:
            raise ShardError(str(exc)) from exc
        return [root / s.path for s in info.shards_of(Split(split))]
    return sorted((root / DATA_DIR / Split(split).value).glob("shard-*.parquet"))


def _check_columns(columns: list[str] | None) -> list[str] | None:
    if columns is None:
        return None
    unknown = [c for c in columns if c not in ROW_COLUMNS]
    if unknown:
        raise ShardError(f"unknown shard columns {unknown}; known: {list(ROW_COLUMNS)}")
    return list(columns)


def _empty_table(columns: list[str] | None) -> pa.Table:
    schema = shard_schema()
    if columns is not None:
        schema = pa.schema([schema.field(c) for c in columns], metadata=schema.metadata)
    return schema.empty_table()


def read_split(root: Path, split: Split, columns: list[str] | None = None) -> pa.Table:
    """Every row of ``split`` as one table (only ``columns`` if given), shards in order."""
    cols = _check_columns(columns)
    paths = split_shard_paths(root, split)
    tables: list[pa.Table] = []
    for path in paths:
        try:
            tables.append(pq.read_table(path, columns=cols))
        except (OSError, pa.ArrowInvalid) as exc:
            raise ShardError(f"{path}: cannot read shard: {exc}") from exc
    if not tables:
        return _empty_table(cols)
    return pa.concat_tables(tables)


def iter_split_batches(
    root: Path, split: Split, columns: list[str] | None = None
) -> Iterator[pa.RecordBatch]:
    """The rows of ``split`` one Parquet row group at a time (bounded memory)."""
    cols = _check_columns(columns)
    for path in split_shard_paths(root, split):
        try:
            pf = pq.ParquetFile(path)
            for i in range(pf.num_row_groups):
                table = pf.read_row_group(i, columns=cols).combine_chunks()
                yield from table.to_batches(max_chunksize=table.num_rows or None)
        except (OSError, pa.ArrowInvalid) as exc:
            raise ShardError(f"{path}: cannot read shard: {exc}") from exc
