"""Checking a curated dataset (contract 4) against its ``info.json``, without trusting either.

``verify_dataset`` reports every problem it finds rather than stopping at the first: the
``info.json`` and ``manifest.json`` beside it must parse; every listed shard must exist under
``data/``, with the listed size, sha256 and row count, the Arrow layout of ``ROW_COLUMNS`` and
the ``huggingface`` schema metadata; nothing unlisted or temporary may lie under ``data/``.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path, PurePosixPath
from typing import Any

import pyarrow as pa
import pyarrow.parquet as pq

from schemas.dataset import (
    DATA_DIR,
    INFO_FILE,
    MANIFEST_FILE,
    ROW_COLUMNS,
    DatasetInfo,
    ShardInfo,
    load_dataset_info,
)
from schemas.errors import SchemaError
from schemas.files import sha256_file
from schemas.manifest import SplitManifest, load_manifest

_TEMP_MARKERS = (".tmp", ".partial", ".part", ".incomplete")

_SCALARS: dict[str, tuple[pa.DataType, ...]] = {
    "string": (pa.string(), pa.large_string()),
    "int32": (pa.int32(),),
    "float64": (pa.float64(),),
    "float32": (pa.float32(),),
}


@dataclass(frozen=True)
class Problem:
    """One thing wrong: the file (relative to the dataset root) and what."""

    path: str
    message: str

    def __str__(self) -> str:
        return f"{self.path}: {self.message}"


@dataclass(frozen=True)
class VerifyReport:
    """What ``verify_dataset`` checked and found."""

    root: Path
    problems: list[Problem]
    shards_checked: int
    rows_checked: int

    @property
    def ok(self) -> bool:
        """No problem found."""
        return not self.problems


def expected_type(kind: str, length: int | None) -> pa.DataType:
    """The Arrow type contract 4 gives a ``ROW_COLUMNS`` entry (strings as ``string``)."""
    if kind == "image":
        return pa.struct([pa.field("bytes", pa.binary()), pa.field("path", pa.string())])
    scalar = _SCALARS[kind][0]
    return scalar if length is None else pa.list_(scalar, length)


def _type_ok(actual: pa.DataType, kind: str, length: int | None) -> bool:
    if kind == "image":
        return bool(actual.equals(expected_type(kind, length)))
    if pa.types.is_dictionary(actual):  # a reader may hand strings back dictionary-encoded
        actual = actual.value_type
    scalars = _SCALARS[kind]
    if length is None:
        return any(actual.equals(t) for t in scalars)
    return (
        pa.types.is_fixed_size_list(actual)
        and actual.list_size == length
        and any(actual.value_type.equals(t) for t in scalars)
    )


def check_schema(schema: pa.Schema) -> list[str]:
    """What is wrong with a shard's Arrow schema against ``ROW_COLUMNS`` (empty if nothing)."""
    problems: list[str] = []
    names = list(schema.names)
    expected = list(ROW_COLUMNS)
    for name in expected:
        if name not in names:
            problems.append(f"column {name!r} is missing")
    for name in names:
        if name not in ROW_COLUMNS:
            problems.append(f"column {name!r} is not in the contract")
    present = [n for n in names if n in ROW_COLUMNS]
    if not problems and present != expected:
        problems.append(f"columns in order {present}, expected {expected}")
    for name in present:
        kind, length = ROW_COLUMNS[name]
        actual = schema.field(name).type
        if not _type_ok(actual, kind, length):
            problems.append(
                f"column {name!r} has type {actual}, expected {expected_type(kind, length)}"
            )
    problems.extend(_check_hf_metadata(schema))
    return problems


def _check_hf_metadata(schema: pa.Schema) -> list[str]:
    meta = schema.metadata or {}
    raw = meta.get(b"huggingface")
    if raw is None:
        return ["no 'huggingface' schema metadata (datasets would not decode the images)"]
    try:
        data: Any = json.loads(raw)
        features = data["info"]["features"]
        if not isinstance(features, dict):
            raise TypeError("features is not an object")
    except (json.JSONDecodeError, KeyError, TypeError, UnicodeDecodeError) as exc:
        return [f"'huggingface' metadata has no info.features object ({exc})"]
    problems: list[str] = []
    missing = [n for n in ROW_COLUMNS if n not in features]
    if missing:
        problems.append(f"'huggingface' features lack {missing}")
    image = features.get("image")
    if not isinstance(image, dict) or image.get("_type") != "Image":
        problems.append("'huggingface' feature 'image' is not {'_type': 'Image'}")
    return problems


def _is_temporary(name: str) -> bool:
    return name.startswith(".") or any(m in name for m in _TEMP_MARKERS)


def _check_shard(root: Path, shard: ShardInfo, *, hash_files: bool) -> list[Problem]:
    out: list[Problem] = []

    def bad(message: str) -> None:
        out.append(Problem(shard.path, message))

    parts = PurePosixPath(shard.path).parts
    if len(parts) < 3 or parts[0] != DATA_DIR or parts[1] != shard.split.value:
        bad(f"listed for split {shard.split} but not under {DATA_DIR}/{shard.split}/")
    path = root / shard.path
    try:
        if not path.resolve().is_relative_to(root.resolve()):
            bad("resolves outside the dataset folder")
            return out
    except OSError as exc:
        bad(f"cannot resolve: {exc}")
        return out
    if not path.is_file():
        bad("listed in info.json but missing")
        return out
    size = path.stat().st_size
    if size != shard.size_bytes:
        bad(f"size is {size} bytes, info.json says {shard.size_bytes}")
    if hash_files:
        digest = sha256_file(path)
        if digest != shard.sha256:
            bad(f"sha256 is {digest}, info.json says {shard.sha256}")
    try:
        pf = pq.ParquetFile(path)
    except (pa.ArrowException, OSError) as exc:
        bad(f"not a readable Parquet file: {exc}")
        return out
    try:
        rows = pf.metadata.num_rows
        if rows != shard.rows:
            bad(f"holds {rows} rows, info.json says {shard.rows}")
        for message in check_schema(pf.schema_arrow):
            bad(message)
        if "clip" in pf.schema_arrow.names:
            clips = pf.read(columns=["clip"]).column("clip").unique().to_pylist()
            found = sorted(str(c) for c in clips)
            if found != sorted(shard.clips):
                bad(f"holds clips {found}, info.json lists {sorted(shard.clips)}")
    except (pa.ArrowException, OSError) as exc:
        bad(f"cannot be read: {exc}")
    finally:
        pf.close()
    return out


def _check_manifest(root: Path, info: DatasetInfo | None) -> list[Problem]:
    path = root / MANIFEST_FILE
    if not path.is_file():
        return [Problem(MANIFEST_FILE, "missing (the manifest the dataset was built from)")]
    try:
        manifest: SplitManifest = load_manifest(path)
    except SchemaError as exc:
        return [Problem(MANIFEST_FILE, f"invalid: {exc}")]
    if info is None:
        return []
    out: list[Problem] = []
    listed = {src.clip.name: (split, src.sha256) for split, src in manifest.sources()}
    for src in info.sources:
        entry = listed.get(src.clip.name)
        if entry is None:
            out.append(Problem(INFO_FILE, f"source {src.clip.name} is not in {MANIFEST_FILE}"))
        elif entry != (src.split, src.sha256):
            out.append(
                Problem(
                    INFO_FILE,
                    f"source {src.clip.name} is {src.split}/{src.sha256[:12]}…, "
                    f"{MANIFEST_FILE} says {entry[0]}/{entry[1][:12]}…",
                )
            )
    return out


def verify_dataset(root: Path, *, hash_files: bool = True) -> VerifyReport:
    """Check the dataset at ``root``; every problem is reported (see the module docstring).

    ``hash_files=False`` skips the sha256 of each shard (the slow part on a large dataset).
    """
    problems: list[Problem] = []
    info: DatasetInfo | None = None
    if not root.is_dir():
        return VerifyReport(root, [Problem(str(root), "not a dataset folder")], 0, 0)
    try:
        info = load_dataset_info(root / INFO_FILE)
    except SchemaError as exc:
        for line in str(exc).splitlines():
            problems.append(Problem(INFO_FILE, line.split(": ", 1)[-1]))
    problems.extend(_check_manifest(root, info))
    shards_checked = rows = 0
    listed: set[str] = set()
    if info is not None:
        if dict(info.columns) != dict(ROW_COLUMNS):
            problems.append(Problem(INFO_FILE, "columns differ from contract 4's ROW_COLUMNS"))
        for shard in info.shards:
            if shard.path in listed:
                problems.append(Problem(shard.path, "listed twice in info.json"))
                continue
            listed.add(shard.path)
            problems.extend(_check_shard(root, shard, hash_files=hash_files))
            shards_checked += 1
            rows += shard.rows
    data = root / DATA_DIR
    if data.is_dir():
        for path in sorted(p for p in data.rglob("*") if p.is_file() or p.is_symlink()):
            rel = path.relative_to(root).as_posix()
            if rel in listed:
                continue
            if _is_temporary(path.name):
                problems.append(Problem(rel, "leftover temporary file (an interrupted write?)"))
            else:
                problems.append(Problem(rel, "not listed in info.json"))
    elif info is not None and info.shards:
        problems.append(Problem(DATA_DIR, "missing"))
    return VerifyReport(root, problems, shards_checked, rows)
