"""The project's lossless PNG: camera frames of the recorder and of the simulated rig.

An 8-bit RGB PNG whose rows all carry the ``Up`` filter, with its deflate stream made by ISA-L
(the ``isal`` package) instead of zlib: nearly all of a PNG's time is the deflate, and on the
rig's noisy frames ISA-L's level 1 is about 3× faster than zlib's Huffman-only coding (which
OpenCV's encoder used here before) for about 10 % more bytes (960 × 540 simulated frames: 7.9
against 25.9 ms of CPU, 829 against 754 KB; 320 × 180: 0.7 against 2.1 ms). Every PNG reader
decodes it to the same pixels. ISA-L (its deflate and its CRC-32) and the filter arithmetic
release the GIL, so frames encode beside the reader and writer threads.
"""

from __future__ import annotations

import struct
import zlib
from typing import Any

import cv2
import numpy as np
from isal import isal_zlib

#: ISA-L's compression level: 1 codes noisy frames about as small as zlib's Huffman-only
#: coding, for a little more time than level 0 (which writes about 1.5× the bytes).
ISAL_LEVEL = 1
#: ISA-L's highest level (it has 0 to 3).
ISAL_MAX_LEVEL = 3
#: The PNG signature, then the layout of one chunk: length, type, data, CRC of type + data.
_SIGNATURE = b"\x89PNG\r\n\x1a\n"
#: PNG filter type of every row (2 = ``Up``: each byte minus the byte above it).
_FILTER_UP = 2
_IEND = struct.pack(">I", 0) + b"IEND" + struct.pack(">I", zlib.crc32(b"IEND"))


def _chunk(kind: bytes, data: bytes) -> tuple[bytes, bytes, bytes, bytes]:
    """A chunk's four parts (length, type, data, CRC of type and data), to be joined once:
    the IDAT's data is most of a frame, and is copied only by that join."""
    crc = isal_zlib.crc32(data, isal_zlib.crc32(kind))
    return struct.pack(">I", len(data)), kind, data, struct.pack(">I", crc)


def encode_png(image: np.ndarray[Any, Any], level: int = ISAL_LEVEL) -> bytes:
    """PNG bytes of a (height, width, 3) uint8 BGR image (stored as 8-bit RGB); ``level``:
    ISA-L's, 0 to 3."""
    if image.dtype != np.uint8 or image.ndim != 3 or image.shape[2] != 3:
        raise ValueError(f"encode_png: expected a (height, width, 3) uint8 image, got "
                         f"{image.shape} {image.dtype}")  # fmt: skip
    height, width = image.shape[:2]
    rgb = np.asarray(cv2.cvtColor(image, cv2.COLOR_BGR2RGB), np.uint8).reshape(height, width * 3)
    rows = np.empty((height, width * 3 + 1), np.uint8)
    rows[:, 0] = _FILTER_UP
    rows[0, 1:] = rgb[0]
    np.subtract(rgb[1:], rgb[:-1], out=rows[1:, 1:])
    ihdr = struct.pack(">IIBBBBB", width, height, 8, 2, 0, 0, 0)  # 8-bit RGB, no interlace
    idat = isal_zlib.compress(rows, level)
    return b"".join((_SIGNATURE, *_chunk(b"IHDR", ihdr), *_chunk(b"IDAT", idat), _IEND))
