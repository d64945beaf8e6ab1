"""Image processing at curation: crop around the tissue, resize, encode as PNG.

Contract 4: the study crops a box around the tissue and resizes it to 224×224. Frames kept as
recorded (no crop, no resize, already PNG) are copied byte for byte, never re-encoded.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
import numpy.typing as npt

from dataset.errors import DatasetError
from schemas.session import CropBox

U8 = npt.NDArray[np.uint8]

#: zlib level of curated PNGs: 1 is fastest; the bytes are the same on every run.
PNG_COMPRESSION = 1


class ImageError(DatasetError, ValueError):
    """A frame cannot be decoded, or a crop box does not fit it."""


@dataclass(frozen=True)
class ImagePlan:
    """What happens to every frame of a clip: crop box (None: whole frame) and output size
    (width, height; None: keep)."""

    crop: CropBox | None
    size: tuple[int, int] | None

    @property
    def passthrough(self) -> bool:
        """Whether frames are kept as recorded."""
        return self.crop is None and self.size is None

    def output_size(self, width: int, height: int) -> tuple[int, int]:
        """The curated frame's (width, height) for recorded frames of ``width`` × ``height``."""
        if self.size is not None:
            return self.size
        if self.crop is not None:
            return (self.crop.width, self.crop.height)
        return (width, height)


def decode(data: bytes | memoryview, where: str) -> U8:
    """Decode PNG or JPEG bytes to a BGR (or grey) array; ``where`` names the frame."""
    buf = np.frombuffer(data, dtype=np.uint8)
    img = cv2.imdecode(buf, cv2.IMREAD_UNCHANGED)
    if img is None:
        raise ImageError(f"{where}: the image bytes do not decode")
    return np.asarray(img, dtype=np.uint8)


def crop_resize(img: U8, plan: ImagePlan, where: str) -> U8:
    """Crop (box in recorded pixels) and resize (INTER_AREA, the down-scaling filter)."""
    out: npt.NDArray[np.uint8] = img
    if plan.crop is not None:
        box = plan.crop
        h, w = img.shape[:2]
        if not box.fits(w, h):
            raise ImageError(
                f"{where}: crop box {box.x},{box.y},{box.width},{box.height} does not fit the "
                f"{w}x{h} frame"
            )
        out = out[box.y : box.y + box.height, box.x : box.x + box.width]
    if plan.size is not None and (out.shape[1], out.shape[0]) != plan.size:
        out = np.asarray(cv2.resize(out, plan.size, interpolation=cv2.INTER_AREA), dtype=np.uint8)
    return np.asarray(out, dtype=np.uint8)


def encode_png(img: U8, where: str) -> bytes:
    """PNG bytes of ``img`` at ``PNG_COMPRESSION``."""
    ok, buf = cv2.imencode(".png", img, [cv2.IMWRITE_PNG_COMPRESSION, PNG_COMPRESSION])
    if not ok:
        raise ImageError(f"{where}: PNG encoding failed")
    return bytes(buf.tobytes())


def process_frame(
    data: bytes | memoryview, image_format: str, plan: ImagePlan, where: str
) -> bytes:
    """One recorded frame → curated PNG bytes (the recorded bytes if nothing changes)."""
    if plan.passthrough and image_format.lower() == "png":
        return bytes(data)
    return encode_png(crop_resize(decode(data, where), plan, where), where)
