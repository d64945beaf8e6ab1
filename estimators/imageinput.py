"""Images enter the networks as uint8 and become ImageNet-normalised floats in one batch op.

The loader (``estimators.data.FrameDataset``) and the online predictor
(``estimators.online``) hand over images as decoded: uint8, channels last, in OpenCV's BGR
order. :class:`ImageInput` turns a batch (N, H, W, 3) of those into what the ResNets expect,
RGB (N, 3, H, W) float32 with ``(x / 255 - mean) / std`` per channel, in one fused step on the
batch's device: the colour flip is folded into the per-channel scale and shift (channel c of
the output reads input channel 2 - c), so no per-sample conversion, cast or normalisation
runs on the CPU that decodes. It is an ``nn.Module`` so that an exported online graph (ONNX
Runtime, TorchScript) carries it too.
"""

from __future__ import annotations

import cv2
import numpy as np
import torch
from numpy.typing import NDArray
from torch import Tensor, nn

#: ImageNet channel statistics (RGB, images scaled to [0, 1]), as torchvision's weights expect.
IMAGENET_MEAN = np.array([0.485, 0.456, 0.406], dtype=np.float32)
IMAGENET_STD = np.array([0.229, 0.224, 0.225], dtype=np.float32)


class ImageInput(nn.Module):
    """uint8 BGR (N, H, W, 3) → ImageNet-normalised RGB float32 (N, 3, H, W).

    A float batch already (N, 3, H, W) passes through unchanged, so callers can feed either
    (the RNN's space-time images are float and not ImageNet-normalised).
    """

    scale: Tensor
    shift: Tensor

    def __init__(self) -> None:
        super().__init__()
        # out[c] = in[2 - c] * scale[c] + shift[c], scale = 1 / (255 std), shift = -mean / std.
        scale = 1.0 / (255.0 * IMAGENET_STD)
        shift = -IMAGENET_MEAN / IMAGENET_STD
        self.register_buffer("scale", torch.from_numpy(scale).view(1, 3, 1, 1), persistent=False)
        self.register_buffer("shift", torch.from_numpy(shift).view(1, 3, 1, 1), persistent=False)

    def forward(self, images: Tensor) -> Tensor:
        if images.dtype != torch.uint8:
            return images
        rgb = images.flip(-1).permute(0, 3, 1, 2).to(self.scale.dtype)
        return (rgb * self.scale + self.shift).contiguous()


_INPUTS: dict[torch.device, ImageInput] = {}


def _channel_tables() -> list[NDArray[np.float32]]:
    """Per output channel c (RGB), the normalised value of each uint8 level: (256, 1)."""
    levels = np.arange(256, dtype=np.float32) / 255.0
    return [
        np.ascontiguousarray(((levels - IMAGENET_MEAN[c]) / IMAGENET_STD[c])[:, None])
        for c in range(3)
    ]


_TABLES = _channel_tables()


def _prepare_on_cpu(images: Tensor) -> Tensor:
    # Per image: split the BGR planes, then one table look-up per plane straight into its RGB
    # place of the NCHW output (channel c reads plane 2 - c). 256 precomputed values stand for
    # the cast, the scale and the shift, so each pixel costs a load and a store, single-threaded
    # (about 2.5x faster than OpenCV's blob builder followed by a multiply; torch's ops fan out
    # to an intra-op pool that stalls on a loaded machine).
    batch = np.ascontiguousarray(images.numpy())
    n, h, w, _ = batch.shape
    out = np.empty((n, 3, h, w), dtype=np.float32)
    for i in range(n):
        planes = cv2.split(batch[i])
        for c in range(3):
            cv2.LUT(planes[2 - c], _TABLES[c], dst=out[i, c])
    return torch.from_numpy(out)


def prepare_images(images: Tensor, device: torch.device) -> Tensor:
    """A loader batch's ``image`` on ``device``, ready for the network: uint8 BGR batches are
    moved as uint8 (a quarter of the bytes) and normalised there; float batches only move."""
    if images.dtype == torch.uint8 and images.ndim == 4 and device.type == "cpu":
        return _prepare_on_cpu(images)
    images = images.to(device, non_blocking=True)
    if images.dtype != torch.uint8:
        return images
    op = _INPUTS.get(device)
    if op is None:
        op = _INPUTS[device] = ImageInput().to(device)
    out: Tensor = op(images)
    return out
