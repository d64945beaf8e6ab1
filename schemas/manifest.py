"""The split manifest (contract 3): which clip goes to which split, and why.

Rules checked on every read: a clip is in at most one split; every source path is relative to
the sessions root and stays inside it; sha256 is 64 hex digits.
"""

from __future__ import annotations

from enum import StrEnum
from pathlib import Path, PurePosixPath
from typing import Annotated

from pydantic import BaseModel, ConfigDict, Field, field_validator, model_validator

from schemas.conditions import ClipField, Condition
from schemas.errors import SchemaError
from schemas.loading import load_json_model


class Split(StrEnum):
    """The four splits of the study."""

    TRAIN = "train"
    VAL = "val"
    TEST_SEEN = "test_seen"
    TEST_UNSEEN = "test_unseen"


class _Model(BaseModel):
    model_config = ConfigDict(extra="forbid")


class Trim(_Model):
    """Frames dropped from the start and the end of every clip of a split."""

    head_frames: Annotated[int, Field(ge=0)] = 0
    tail_frames: Annotated[int, Field(ge=0)] = 0


def check_relative_path(path: str) -> str:
    """Reject absolute paths and ``..`` so a path cannot leave its root."""
    p = PurePosixPath(path)
    if p.is_absolute() or path.startswith("\\") or (len(path) > 1 and path[1] == ":"):
        raise ValueError(f"path {path!r} must be relative to the root")
    if ".." in p.parts or path in {"", "."}:
        raise ValueError(f"path {path!r} leaves the root or is empty")
    return str(p)


class ManifestSource(_Model):
    """One source clip: where it is, its bytes' hash, and the metadata it was split on."""

    clip: ClipField
    path: str = Field(description="POSIX path relative to the sessions root.")
    sha256: Annotated[str, Field(pattern=r"^[0-9a-f]{64}$")]
    duration_s: float | None = Field(default=None, ge=0.0)
    operator: str = ""

    _check_path = field_validator("path")(classmethod(lambda cls, v: check_relative_path(v)))

    @property
    def condition(self) -> Condition:
        """The clip's scoring condition."""
        return self.clip.condition

    def resolve(self, root: Path) -> Path:
        """The source's absolute path under ``root``; refuses one that escapes it (links)."""
        root_abs = root.resolve()
        full = (root_abs / self.path).resolve()
        if not full.is_relative_to(root_abs):
            raise SchemaError(f"manifest source {self.clip}: {self.path!r} is outside {root}")
        return full


class SplitManifest(_Model):
    """A whole manifest."""

    version: int = 1
    sessions_root: str = Field(description="The sessions root as given when it was built.")
    preset: str | None = None
    seed: int | None = None
    splits: dict[Split, list[ManifestSource]]
    trims: dict[Split, Trim] = Field(default_factory=dict)

    @model_validator(mode="after")
    def _one_split_per_clip(self) -> SplitManifest:
        seen: dict[str, Split] = {}
        for split, sources in self.splits.items():
            for src in sources:
                name = src.clip.name
                if name in seen:
                    raise ValueError(f"clip {name} is in both {seen[name]} and {split}")
                seen[name] = split
        return self

    def trim(self, split: Split) -> Trim:
        """The trim of ``split`` (none if the manifest gives none)."""
        return self.trims.get(split, Trim())

    def sources(self) -> list[tuple[Split, ManifestSource]]:
        """Every (split, source) pair in split order."""
        return [(s, src) for s in Split for src in self.splits.get(s, [])]


def load_manifest(path: Path) -> SplitManifest:
    """Read and validate ``manifest.json``; errors name the file and the field."""
    return load_json_model(path, SplitManifest, "manifest")
