"""The rows ``acq score`` scores: the sensor force of the test splits, with their trims.

Trims (frames dropped at the head and tail of every clip of a split): ``acq curate`` applies
the manifest's trims when it writes the shards and records them in ``info.json``'s ``trims``
(the ``manifest.json`` beside it says the same). A split listed there is therefore scored as
it is; a test split listed in neither (a dataset curated without trims, or by another tool)
gets the study's trim here, by position in each clip's frame order: the first 80 and the last
10 frames.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import numpy.typing as npt

from estimators.errors import EstimatorError
from estimators.info import load_info
from estimators.physics import read_split
from schemas.dataset import MANIFEST_FILE, DatasetInfo
from schemas.errors import SchemaError
from schemas.manifest import Split, load_manifest

F64 = npt.NDArray[np.float64]

#: The study's trim of test clips: first 80 and last 10 frames.
DEFAULT_TEST_TRIM: tuple[int, int] = (80, 10)
TEST_SPLITS: tuple[str, ...] = (Split.TEST_SEEN.value, Split.TEST_UNSEEN.value)


@dataclass(frozen=True)
class Labels:
    """Sensor force (N) of the scored rows, sorted by clip then frame, with the trim applied."""

    clip: npt.NDArray[np.str_]
    condition: npt.NDArray[np.str_]
    frame_index: npt.NDArray[np.int64]
    timestamp_s: F64
    force_n: F64
    kept: npt.NDArray[np.bool_]
    """Rows inside the trim (the ones scored)."""


def curation_trims(dataset_root: Path, info: DatasetInfo | None) -> dict[str, tuple[int, int]]:
    """(head, tail) frames already dropped per split at curation: info.json, else manifest.json."""
    if info is not None and info.trims:
        return {str(k): (int(v[0]), int(v[1])) for k, v in info.trims.items()}
    manifest_path = dataset_root / MANIFEST_FILE
    if manifest_path.is_file():
        try:
            manifest = load_manifest(manifest_path)
        except SchemaError as exc:
            raise EstimatorError(str(exc)) from exc
        return {str(k): (t.head_frames, t.tail_frames) for k, t in manifest.trims.items()}
    return {}


def split_trims(dataset_root: Path, info: DatasetInfo | None) -> dict[str, tuple[int, int]]:
    """(head, tail) frames that scoring still drops per test split.

    None for a split curation already trimmed; the study's 80/10 for a test split it did not.
    """
    applied = curation_trims(dataset_root, info)
    return {s: (0, 0) if s in applied else DEFAULT_TEST_TRIM for s in TEST_SPLITS}


def trim_mask(clip: npt.NDArray[np.str_], head: int, tail: int) -> npt.NDArray[np.bool_]:
    """Rows kept after dropping ``head`` and ``tail`` rows of each clip (rows sorted by clip)."""
    kept = np.zeros(len(clip), dtype=bool)
    if len(clip) == 0:
        return kept
    starts = np.flatnonzero(np.r_[True, clip[1:] != clip[:-1]])
    ends = np.r_[starts[1:], len(clip)]
    for s, e in zip(starts, ends, strict=True):
        lo, hi = s + head, e - tail
        if hi > lo:
            kept[lo:hi] = True
    return kept


def load_labels(dataset_root: Path, split: str, trim: tuple[int, int]) -> Labels:
    """A split's sensor force per row, sorted by clip and frame, with ``trim`` marked."""
    table = read_split(
        dataset_root, split, ("clip", "condition", "frame_index", "timestamp", "force")
    )
    clip = np.asarray(table.column("clip").to_pylist(), dtype=np.str_)
    frame = np.asarray(table.column("frame_index").to_numpy(), dtype=np.int64)
    order = np.lexsort((frame, clip))
    force = np.asarray(
        table.column("force").combine_chunks().flatten().to_numpy(zero_copy_only=False),
        dtype=np.float64,
    ).reshape(-1, 3)
    clip = clip[order]
    return Labels(
        clip=clip,
        condition=np.asarray(table.column("condition").to_pylist(), dtype=np.str_)[order],
        frame_index=frame[order],
        timestamp_s=np.asarray(table.column("timestamp").to_numpy(), dtype=np.float64)[order],
        force_n=force[order],
        kept=trim_mask(clip, *trim),
    )


def concat_labels(parts: Sequence[Labels]) -> Labels:
    """Labels of several splits together (their clips are disjoint)."""
    return Labels(
        clip=np.concatenate([p.clip for p in parts]),
        condition=np.concatenate([p.condition for p in parts]),
        frame_index=np.concatenate([p.frame_index for p in parts]),
        timestamp_s=np.concatenate([p.timestamp_s for p in parts]),
        force_n=np.concatenate([p.force_n for p in parts]),
        kept=np.concatenate([p.kept for p in parts]),
    )


def load_test_labels(
    dataset_root: Path, splits: Sequence[str] = TEST_SPLITS
) -> tuple[Labels, dict[str, tuple[int, int]]]:
    """Labels of the scored splits present in the dataset, and the trims used."""
    info = load_info(dataset_root)
    trims = split_trims(dataset_root, info)
    present = [
        s for s in splits if s in {k.value for k in info.splits} and info.shards_of(Split(s))
    ]
    if not present:
        raise EstimatorError(f"{dataset_root}: none of the splits {list(splits)} has rows")
    parts = [load_labels(dataset_root, s, trims.get(s, (0, 0))) for s in present]
    return concat_labels(parts), {s: trims.get(s, (0, 0)) for s in present}
