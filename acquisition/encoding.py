"""Encoding camera frames for session files: lossless PNG by default, JPEG on request.

PNG uses zlib's Huffman-only strategy with the fixed ``Up`` filter: on this rig's noisy frames
that is lossless, about 2.3x faster than level 1 with adaptive filters, and smaller (960x540:
~15 ms and ~750 KB against ~35 ms and ~840 KB), which is what lets 30 Hz keep up on two cores.
"""

from __future__ import annotations

from typing import Any, Literal

import cv2
import numpy as np

from acquisition.errors import AcquisitionError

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
    """PNG (lossless) or JPEG (``jpeg_quality``) bytes of a BGR image."""
    if encoding == "png":
        ok, buf = cv2.imencode(".png", image, png_params(png_level))
    elif encoding == "jpeg":
        ok, buf = cv2.imencode(".jpg", image, [cv2.IMWRITE_JPEG_QUALITY, jpeg_quality])
    else:
        raise AcquisitionError(f"image encoding {encoding!r}: expected png or jpeg")
    if not ok:
        raise AcquisitionError(f"camera: {encoding} encoding of a {image.shape} frame failed")
    return bytes(buf.tobytes())
