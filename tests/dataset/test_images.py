"""Cropping, resizing and encoding frames."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from dataset.images import ImageError, ImagePlan, decode, process_frame
from schemas.session import CropBox


def _frame(w: int = 96, h: int = 54) -> np.ndarray:
    img = np.zeros((h, w, 3), dtype=np.uint8)
    img[:, :, 0] = np.arange(w, dtype=np.uint8)[None, :]
    img[:, :, 1] = np.arange(h, dtype=np.uint8)[:, None]
    return img


def _png(img: np.ndarray) -> bytes:
    return bytes(cv2.imencode(".png", img)[1])


def test_crop_then_resize_gives_the_box_at_the_size() -> None:
    img = _frame()
    plan = ImagePlan(crop=CropBox(x=10, y=4, width=30, height=30), size=(15, 15))
    out = decode(process_frame(_png(img), "png", plan, "f0"), "f0")
    assert out.shape == (15, 15, 3)
    expected = cv2.resize(img[4:34, 10:40], (15, 15), interpolation=cv2.INTER_AREA)
    assert np.array_equal(out, expected)  # PNG is lossless


def test_recorded_png_is_copied_byte_for_byte() -> None:
    data = _png(_frame()) + b""
    assert process_frame(data, "png", ImagePlan(crop=None, size=None), "f0") is data


def test_jpeg_is_re_encoded_as_png_even_when_kept_whole() -> None:
    data = bytes(cv2.imencode(".jpg", _frame())[1])
    out = process_frame(data, "jpeg", ImagePlan(crop=None, size=None), "f0")
    assert out.startswith(b"\x89PNG")
    assert decode(out, "f0").shape == (54, 96, 3)


def test_a_box_outside_the_frame_is_refused_naming_the_frame() -> None:
    plan = ImagePlan(crop=CropBox(x=80, y=0, width=30, height=30), size=None)
    with pytest.raises(ImageError, match=r"clip X frame 7.*does not fit the 96x54"):
        process_frame(_png(_frame()), "png", plan, "clip X frame 7")


def test_undecodable_bytes_are_refused() -> None:
    with pytest.raises(ImageError, match="do not decode"):
        process_frame(b"not an image", "png", ImagePlan(crop=None, size=(8, 8)), "f1")


def test_encoding_is_deterministic() -> None:
    plan = ImagePlan(crop=CropBox(x=0, y=0, width=50, height=50), size=(20, 20))
    data = _png(_frame())
    assert process_frame(data, "png", plan, "a") == process_frame(data, "png", plan, "a")
