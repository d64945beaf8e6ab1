"""A curated dataset's ``info.json`` (contract 4) and its row layout.

Rows are one camera frame each. Column names and element types are fixed here so the shard
writer (``dataset``) and the readers (``estimators``, users' own tools) agree.
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Literal

from pydantic import BaseModel, ConfigDict, Field, field_validator, model_validator

from schemas.conditions import ClipField
from schemas.features import FORCE_LABELS, STATE_FEATURES, TORQUE_NAMES
from schemas.loading import load_json_model
from schemas.manifest import Split, check_relative_path
from schemas.session import CropBox

DATASET_VERSION = 1

#: A dataset folder's layout: its info, the copy of the manifest it was built from, and the
#: folder of shards (``data/{split}/shard-NNNNN.parquet``).
INFO_FILE = "info.json"
MANIFEST_FILE = "manifest.json"
DATA_DIR = "data"

#: Row columns in order: name → (element type, fixed length or None for a scalar).
ROW_COLUMNS: dict[str, tuple[str, int | None]] = {
    "clip": ("string", None),
    "condition": ("string", None),
    "configuration": ("string", None),
    "material": ("string", None),
    "tool": ("string", None),
    "frame_index": ("int32", None),
    "timestamp": ("float64", None),  # s from clip start, host clock
    "image": ("image", None),  # struct<bytes: binary, path: string>, Hugging Face layout
    "state": ("float32", len(STATE_FEATURES)),
    "force": ("float32", len(FORCE_LABELS)),
    "torque": ("float32", len(TORQUE_NAMES)),
    "jacobian": ("float32", 36),
    "flags": ("int32", None),  # bit set of QualityFlag
}


class QualityFlag:
    """Bits of a row's ``flags``: why a row is less trustworthy. 0 means clean."""

    FORCE_GAP = 1 << 0
    """The force stream has a gap around this frame (longer than the filter can bridge)."""
    PSM_GAP = 1 << 1
    """The PSM stream has a gap around this frame."""
    FORCE_UNCOVERED = 1 << 2
    """The frame lies outside the force stream's time span (value is held, not interpolated)."""
    PSM_UNCOVERED = 1 << 3
    """The frame lies outside the PSM stream's time span."""
    CAMERA_DROP = 1 << 4
    """Frames were dropped just before this one."""


class _Model(BaseModel):
    model_config = ConfigDict(extra="forbid")


class FeatureStats(_Model):
    """Per-feature statistics over the ``train`` split; ``m2`` (sum of squared deviations)
    lets statistics from separate parts merge exactly."""

    count: Annotated[int, Field(ge=0)]
    mean: list[float]
    std: list[float]
    min: list[float]
    max: list[float]
    m2: list[float]

    @model_validator(mode="after")
    def _same_length(self) -> FeatureStats:
        n = len(self.mean)
        if any(len(v) != n for v in (self.std, self.min, self.max, self.m2)):
            raise ValueError("mean, std, min, max and m2 must have the same length")
        return self


class ShardInfo(_Model):
    """One Parquet shard: where, how many rows, its bytes' hash."""

    path: str
    split: Split
    rows: Annotated[int, Field(ge=0)]
    sha256: Annotated[str, Field(pattern=r"^[0-9a-f]{64}$")]
    size_bytes: Annotated[int, Field(ge=0)]
    clips: list[str]

    _check_path = field_validator("path")(classmethod(lambda cls, v: check_relative_path(v)))


class SourceInfo(_Model):
    """A source session the dataset was built from."""

    clip: ClipField
    split: Split
    path: str
    sha256: Annotated[str, Field(pattern=r"^[0-9a-f]{64}$")]
    rows: Annotated[int, Field(ge=0)]
    crop_box: CropBox | None = None
    clock_fit: dict[str, dict[str, float]] = Field(
        default_factory=dict, description="Per device: fitted offset_s, drift_ppm, residual_s."
    )
    salvaged: str | None = Field(
        default=None,
        description="For a damaged source curated with --salvage: what it lost (skipped byte "
        "ranges, messages and log times, failed checksums). None: the source was intact.",
    )


class CurationParameters(_Model):
    """Everything that changes the output bytes besides the sources."""

    method: Literal["interp", "hold"] = "interp"
    crop: CropBox | None = Field(default=None, description="Override of the sessions' crop box.")
    no_crop: bool = False
    size: Annotated[int, Field(gt=0)] | None = 224
    cutoff_hz: Annotated[float, Field(gt=0)] | None = None
    refine_force_offset: bool = False
    max_shard_rows: Annotated[int, Field(gt=0)] = 2048
    max_shard_bytes: Annotated[int, Field(gt=0)] = 256 * 1024 * 1024


class SplitSummary(_Model):
    """Rows and clips of one split."""

    rows: Annotated[int, Field(ge=0)]
    clips: list[str]


class DatasetInfo(_Model):
    """``info.json``."""

    version: int = DATASET_VERSION
    software_version: str = ""
    fps: float = Field(gt=0)
    state_features: list[str] = Field(default_factory=lambda: list(STATE_FEATURES))
    force_labels: list[str] = Field(default_factory=lambda: list(FORCE_LABELS))
    torque_names: list[str] = Field(default_factory=lambda: list(TORQUE_NAMES))
    columns: dict[str, tuple[str, int | None]] = Field(default_factory=lambda: dict(ROW_COLUMNS))
    image_size: tuple[int, int] | None = Field(default=None, description="Width, height.")
    splits: dict[Split, SplitSummary]
    shards: list[ShardInfo]
    stats: dict[str, FeatureStats] = Field(
        description="'state', 'force', 'torque': statistics over train only."
    )
    sources: list[SourceInfo]
    parameters: CurationParameters
    trims: dict[Split, tuple[int, int]] = Field(default_factory=dict)

    @field_validator("state_features")
    @classmethod
    def _feature_order(cls, v: list[str]) -> list[str]:
        if tuple(v) != STATE_FEATURES:
            raise ValueError("state_features must be contract 2's 54 names in order")
        return v

    @model_validator(mode="after")
    def _consistent(self) -> DatasetInfo:
        for shard in self.shards:
            if shard.split not in self.splits:
                raise ValueError(f"shard {shard.path} names split {shard.split} not in splits")
        for split, summary in self.splits.items():
            rows = sum(s.rows for s in self.shards if s.split == split)
            if rows != summary.rows:
                raise ValueError(
                    f"split {split}: shards hold {rows} rows, splits says {summary.rows}"
                )
        seen: dict[str, Split] = {}
        for src in self.sources:
            if src.clip.name in seen and seen[src.clip.name] != src.split:
                raise ValueError(f"clip {src.clip.name} is in two splits")
            seen[src.clip.name] = src.split
        return self

    def shards_of(self, split: Split) -> list[ShardInfo]:
        """The shards of one split, in order."""
        return [s for s in self.shards if s.split == split]


def load_dataset_info(path: Path) -> DatasetInfo:
    """Read and validate ``info.json``; errors name the file and the field."""
    return load_json_model(path, DatasetInfo, "dataset info")
