"""A small curated dataset with all four splits (one short simulated clip each, two in train),
curated by the real ``curate_dataset``: for the dataset card and the report tests."""

from __future__ import annotations

from pathlib import Path

from dataset.curate import curate_dataset
from schemas.dataset import CurationParameters, DatasetInfo
from schemas.manifest import Split, Trim
from tests.dataset import fixtures_curation as fx

ASSIGNMENT: dict[Split, list[str]] = {
    Split.TRAIN: ["C_M1_T1_01", "L2_M1_T1_01"],
    Split.VAL: ["C_M1_T1_02"],
    Split.TEST_SEEN: ["C_M1_T1_03"],
    Split.TEST_UNSEEN: ["C_M2_T1_01"],
}
TRIMS = {Split.TEST_SEEN: Trim(head_frames=4, tail_frames=2)}
PARAMS = CurationParameters(size=32, max_shard_rows=50)


def write_sessions(root: Path) -> Path:
    """The sessions of ``ASSIGNMENT`` under ``root`` (2 s each, 160×90)."""
    for clips in ASSIGNMENT.values():
        for clip in clips:
            fx.write_clip(root, clip)
    return root


def curate_four_splits(work: Path) -> tuple[Path, Path, DatasetInfo]:
    """Sessions, manifest and dataset under ``work``: returns (manifest, dataset dir, info)."""
    sessions = write_sessions(work / "sessions")
    manifest = fx.write_manifest(sessions, ASSIGNMENT, work / "manifest.json", TRIMS)
    out = work / "dataset"
    return manifest, out, curate_dataset(manifest, out, PARAMS)
