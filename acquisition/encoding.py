"""Encoding camera frames for session files: lossless PNG by default, JPEG on request.

A colour frame's PNG is ``acquisition.png``'s: the fixed ``Up`` filter and ISA-L's deflate,
about 3× faster than OpenCV's encoder with zlib's Huffman-only strategy, the choice before it
(960×540 simulated frames: 7.9 against 25.9 ms of CPU for 1.10× the bytes; Huffman-only was
itself 2.3× faster than zlib's level 1 with adaptive filters, and smaller, and OpenCV's RLE
strategy took 1.2× its time for the same bytes). So 30 Hz PNG costs about a quarter of a core
where it took three quarters. Other frames (grey, 16-bit) go through OpenCV with
Huffman-only coding.
"""

from __future__ import annotations

from typing import Any, Literal

import cv2
import numpy as np

from acquisition.errors import AcquisitionError
from acquisition.png import ISAL_MAX_LEVEL, encode_png

ImageEncoding = Literal["png", "jpeg"]


def png_params(level: int = 1) -> list[int]:
    """OpenCV ``imencode`` parameters of the project's PNG encoding."""
    return [
        cv2.IMWRITE_PNG_COMPRESSION,
        level,
        cv2.IMWRITE_PNG_STRATEGY,
        cv2.IMWRITE_PNG_STRATEGY_HUFFMAN_ONLY,
        cv2.IMWRITE_PNG_FILTER,
        cv2.IMWRITE_PNG_FILTER_UP,
    ]


def encode_image(
    image: np.ndarray[Any, Any], encoding: str, png_level: int = 1, jpeg_quality: int = 95
) -> bytes:
    """PNG (lossless) or JPEG (``jpeg_quality``) bytes of a BGR image. ``png_level`` (0-9,
    a rig setting): the deflate effort; a colour frame's encoder (ISA-L) has levels 0 to 3,
    and takes higher ones as 3."""
    if encoding == "png" and image.dtype == np.uint8 and image.ndim == 3 and image.shape[2] == 3:
        return encode_png(image, min(png_level, ISAL_MAX_LEVEL))
    if encoding == "png":
        ok, buf = cv2.imencode(".png", image, png_params(png_level))
    elif encoding == "jpeg":
        ok, buf = cv2.imencode(".jpg", image, [cv2.IMWRITE_JPEG_QUALITY, jpeg_quality])
    else:
        raise AcquisitionError(f"image encoding {encoding!r}: expected png or jpeg")
    if not ok:
        raise AcquisitionError(f"camera: {encoding} encoding of a {image.shape} frame failed")
    return bytes(buf.tobytes())
