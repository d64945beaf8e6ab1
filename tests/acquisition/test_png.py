"""The project's PNG encoder: files every PNG reader decodes to the frame's pixels."""

from __future__ import annotations

import zlib

import cv2
import numpy as np
import pytest

from acquisition.png import encode_png


@pytest.mark.parametrize(("height", "width"), [(1, 1), (2, 3), (36, 64), (180, 320)])
def test_decodes_to_the_same_pixels(height: int, width: int) -> None:
    rng = np.random.default_rng(height * 1000 + width)
    image = rng.integers(0, 256, (height, width, 3), dtype=np.uint8)
    image[: height // 2] //= 7  # some smooth, some noisy rows
    data = encode_png(image)
    back = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_UNCHANGED)
    assert back is not None
    assert back.shape == image.shape and back.dtype == np.uint8
    assert np.array_equal(back, image)  # BGR in, BGR out (stored as RGB)


def test_is_a_well_formed_rgb_png_with_checked_chunks() -> None:
    image = np.zeros((4, 5, 3), np.uint8)
    image[..., 2] = 200  # red, in OpenCV's BGR order
    data = encode_png(image)
    assert data[:8] == b"\x89PNG\r\n\x1a\n"
    pos, kinds = 8, []
    while pos < len(data):
        length = int.from_bytes(data[pos : pos + 4], "big")
        kind, body = data[pos + 4 : pos + 8], data[pos + 8 : pos + 8 + length]
        crc = int.from_bytes(data[pos + 8 + length : pos + 12 + length], "big")
        assert crc == zlib.crc32(kind + body), kind
        kinds.append(kind)
        if kind == b"IHDR":
            assert body == (5).to_bytes(4, "big") + (4).to_bytes(4, "big") + bytes([8, 2, 0, 0, 0])
        if kind == b"IDAT":
            rows = zlib.decompress(body)
            assert len(rows) == 4 * (1 + 5 * 3)
            assert rows[:4] == bytes([2, 200, 0, 0])  # filter Up, then R G B of the first pixel
        pos += 12 + length
    assert kinds == [b"IHDR", b"IDAT", b"IEND"]


def test_refuses_what_is_not_an_8_bit_colour_image() -> None:
    with pytest.raises(ValueError, match="uint8"):
        encode_png(np.zeros((4, 4), np.uint8))
    with pytest.raises(ValueError, match="uint8"):
        encode_png(np.zeros((4, 4, 3), np.float32))
