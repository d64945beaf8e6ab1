"""Deterministic random streams: one independent generator per (seed, clip, part).

Each part of the simulation (operator, tissue, dynamics, sensor, clocks, camera) draws from its
own stream, so changing how one part uses randomness leaves the others' draws unchanged. The
streams come from SHA-256 of the text ``seed|clip|part``, never from Python's salted ``hash``.
"""

from __future__ import annotations

import hashlib

import numpy as np


def stream_key(seed: int, clip: str, part: str) -> int:
    """A 128-bit integer fixed by ``(seed, clip, part)``."""
    digest = hashlib.sha256(f"{seed}|{clip}|{part}".encode()).digest()
    return int.from_bytes(digest[:16], "big")


def rng_for(seed: int, clip: str, part: str) -> np.random.Generator:
    """The generator of one part of one clip's simulation."""
    return np.random.default_rng(stream_key(seed, clip, part))
