"""The fixtures' files, built with forcekit's own code: simulated session files (the simulated
rig and the real session writer, so clocks, delays and truth are those of ``acq simulate``),
a damaged copy of one, and a tiny curated dataset with all four splits.

Everything is deterministic: the same arguments give byte-identical files (fixed seed, the
simulation's own start time), so a test may compare against values it computed once.
"""

from __future__ import annotations

import hashlib
import shutil
import struct
from functools import cache
from pathlib import Path

from acquisition.sim.clip import SimulatedClip
from acquisition.sim.simulate import simulate_clip
from acquisition.simulate import write_simulated_session
from dataset.curate import curate_dataset
from forcekit_pytest.params import SECONDS, SEED, SIZE
from schemas.conditions import ClipName
from schemas.dataset import CurationParameters, DatasetInfo
from schemas.manifest import ManifestSource, Split, SplitManifest, Trim

#: The tiny dataset's clips: one short clip per split, two in train.
ASSIGNMENT: dict[Split, list[str]] = {
    Split.TRAIN: ["C_M1_T1_01", "L2_M1_T1_01"],
    Split.VAL: ["C_M1_T1_02"],
    Split.TEST_SEEN: ["C_M1_T1_03"],
    Split.TEST_UNSEEN: ["C_M2_T1_01"],
}
#: The tiny dataset's trims (frames cut at each end of the test_seen clips).
TRIMS = {Split.TEST_SEEN: Trim(head_frames=4, tail_frames=2)}
#: The tiny dataset's curation: 32 px square crops, small shards.
PARAMS = CurationParameters(size=32, max_shard_rows=50)

#: The bit flipped in the damaged session.
DAMAGE_FLIP_BIT = 0x10
_CHUNK_OPCODE = 0x06
_MCAP_MAGIC_LEN = 8


@cache
def simulated(clip: str, seconds: float = SECONDS, size: tuple[int, int] = SIZE) -> SimulatedClip:
    """The simulated clip (deterministic; cached per process)."""
    return simulate_clip(ClipName.parse(clip), seed=SEED, clip_seconds=seconds, image_size=size)


def write_clip(
    directory: Path, clip: str, seconds: float = SECONDS, size: tuple[int, int] = SIZE
) -> Path:
    """``directory/CLIP.mcap``, the simulated session of ``clip``; written only if missing."""
    path = directory / f"{clip}.mcap"
    if not path.exists():
        directory.mkdir(parents=True, exist_ok=True)
        write_simulated_session(simulated(clip, seconds, size), path)
    return path


def sha256_of(path: Path) -> str:
    """Hex sha256 of a file."""
    return hashlib.sha256(path.read_bytes()).hexdigest()


def chunk_spans(data: bytes) -> list[tuple[int, int]]:
    """(start, end) byte offsets of every whole chunk record in MCAP ``data``."""
    spans: list[tuple[int, int]] = []
    i = _MCAP_MAGIC_LEN
    while i + 9 <= len(data):
        opcode = data[i]
        (length,) = struct.unpack_from("<Q", data, i + 1)
        end = i + 9 + length
        if end > len(data):
            break
        if opcode == _CHUNK_OPCODE:
            spans.append((i, end))
        i = end
    return spans


def damage(source: Path, target: Path) -> Path:
    """``target``: ``source`` cut in the middle of its last-but-one chunk (no footer, as a
    recording killed mid-write leaves it), with one bit flipped in the middle of the chunk before
    that (a disk or transfer error): only the chunks before the flipped one are intact."""
    data = bytearray(source.read_bytes())
    spans = chunk_spans(bytes(data))
    if len(spans) < 3:
        raise ValueError(f"{source}: {len(spans)} chunk(s); damaging needs at least 3")
    cut_start, cut_end = spans[-2]
    flip_start, flip_end = spans[-3]
    del data[(cut_start + cut_end) // 2 :]
    data[(flip_start + flip_end) // 2] ^= DAMAGE_FLIP_BIT
    target.parent.mkdir(parents=True, exist_ok=True)
    target.write_bytes(bytes(data))
    return target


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


def write_four_split_sessions(root: Path) -> Path:
    """The sessions of ``ASSIGNMENT`` under ``root`` (``SECONDS`` each, ``SIZE``)."""
    for clips in ASSIGNMENT.values():
        for clip in clips:
            write_clip(root, clip)
    return root


def curate_four_splits(work: Path) -> tuple[Path, Path, DatasetInfo]:
    """``work/sessions``, ``work/manifest.json`` and ``work/dataset``, curated by the real
    ``curate_dataset``: returns (manifest, dataset folder, its info)."""
    sessions = write_four_split_sessions(work / "sessions")
    manifest = write_manifest(sessions, ASSIGNMENT, work / "manifest.json", TRIMS)
    out = work / "dataset"
    if out.exists():
        shutil.rmtree(out)
    return manifest, out, curate_dataset(manifest, out, PARAMS)
