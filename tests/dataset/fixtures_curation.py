"""Short simulated sessions and manifests for the curation tests (the real simulated rig and
the real session writer, so the clocks, delays and truth are those of ``acq simulate``)."""

from __future__ import annotations

import hashlib
from functools import cache
from pathlib import Path

from acquisition.sim.clip import SimulatedClip
from acquisition.sim.simulate import simulate_clip
from acquisition.simulate import write_simulated_session
from schemas.conditions import ClipName
from schemas.manifest import ManifestSource, Split, SplitManifest, Trim

SECONDS = 2.0
SIZE = (160, 90)
SEED = 7


@cache
def simulated(clip: str, seconds: float = SECONDS, size: tuple[int, int] = SIZE) -> SimulatedClip:
    """The simulated clip (deterministic; cached per process)."""
    return simulate_clip(ClipName.parse(clip), seed=SEED, clip_seconds=seconds, image_size=size)


def write_clip(
    directory: Path, clip: str, seconds: float = SECONDS, size: tuple[int, int] = SIZE
) -> Path:
    """``directory/CLIP.mcap``, written once."""
    path = directory / f"{clip}.mcap"
    if not path.exists():
        directory.mkdir(parents=True, exist_ok=True)
        write_simulated_session(simulated(clip, seconds, size), path)
    return path


def sha256_of(path: Path) -> str:
    """Hex sha256 of a file."""
    return hashlib.sha256(path.read_bytes()).hexdigest()


def write_manifest(
    sessions: Path,
    assignment: dict[Split, list[str]],
    path: Path,
    trims: dict[Split, Trim] | None = None,
) -> Path:
    """A manifest of already written sessions under ``sessions`` (paths relative to it)."""
    splits = {
        split: [
            ManifestSource(clip=c, path=f"{c}.mcap", sha256=sha256_of(sessions / f"{c}.mcap"))
            for c in clips
        ]
        for split, clips in assignment.items()
    }
    manifest = SplitManifest(sessions_root=str(sessions), splits=splits, trims=trims or {})
    path.write_text(manifest.model_dump_json(indent=2))
    return path
