"""ResNet-18 and ResNet-50 written here, with torchvision's module names, so that the state dict's
keys, shapes and order equal torchvision's ``resnet18``/``resnet50`` (v1.5: the stride of a
bottleneck sits on its 3×3 convolution). ImageNet weights load from a local torchvision
checkpoint with :func:`load_pretrained`; nothing is ever downloaded.

``width`` scales every stage (64 is the standard network); tests use small widths. Key names do
not change with the width, only the shapes.
"""

from __future__ import annotations

from collections.abc import Sequence
from enum import StrEnum
from pathlib import Path

import torch
from torch import Tensor, nn

from estimators.errors import CheckpointError, ModelConfigError


class BackboneName(StrEnum):
    """The two backbones of the study's set-up (ResNet-50) and of small machines (ResNet-18)."""

    RESNET18 = "resnet18"
    RESNET50 = "resnet50"


def _conv3x3(cin: int, cout: int, stride: int = 1) -> nn.Conv2d:
    return nn.Conv2d(cin, cout, kernel_size=3, stride=stride, padding=1, bias=False)


def _conv1x1(cin: int, cout: int, stride: int = 1) -> nn.Conv2d:
    return nn.Conv2d(cin, cout, kernel_size=1, stride=stride, bias=False)


class BasicBlock(nn.Module):
    """Two 3×3 convolutions with an identity (or projected) shortcut: ResNet-18/34."""

    expansion = 1

    def __init__(self, cin: int, planes: int, stride: int, downsample: nn.Module | None) -> None:
        super().__init__()
        # Registration order fixes the state-dict order: keep torchvision's.
        self.conv1 = _conv3x3(cin, planes, stride)
        self.bn1 = nn.BatchNorm2d(planes)
        self.relu = nn.ReLU(inplace=True)
        self.conv2 = _conv3x3(planes, planes)
        self.bn2 = nn.BatchNorm2d(planes)
        self.downsample = downsample

    def forward(self, x: Tensor) -> Tensor:
        identity = x if self.downsample is None else self.downsample(x)
        out = self.relu(self.bn1(self.conv1(x)))
        out = self.bn2(self.conv2(out))
        return self.relu(out + identity)  # type: ignore[no-any-return]


class Bottleneck(nn.Module):
    """1×1 reduce, 3×3 (strided), 1×1 expand by 4: ResNet-50/101/152."""

    expansion = 4

    def __init__(self, cin: int, planes: int, stride: int, downsample: nn.Module | None) -> None:
        super().__init__()
        self.conv1 = _conv1x1(cin, planes)
        self.bn1 = nn.BatchNorm2d(planes)
        self.conv2 = _conv3x3(planes, planes, stride)
        self.bn2 = nn.BatchNorm2d(planes)
        self.conv3 = _conv1x1(planes, planes * self.expansion)
        self.bn3 = nn.BatchNorm2d(planes * self.expansion)
        self.relu = nn.ReLU(inplace=True)
        self.downsample = downsample

    def forward(self, x: Tensor) -> Tensor:
        identity = x if self.downsample is None else self.downsample(x)
        out = self.relu(self.bn1(self.conv1(x)))
        out = self.relu(self.bn2(self.conv2(out)))
        out = self.bn3(self.conv3(out))
        return self.relu(out + identity)  # type: ignore[no-any-return]


_LAYOUT: dict[BackboneName, tuple[type[BasicBlock] | type[Bottleneck], tuple[int, ...]]] = {
    BackboneName.RESNET18: (BasicBlock, (2, 2, 2, 2)),
    BackboneName.RESNET50: (Bottleneck, (3, 4, 6, 3)),
}


class ResNet(nn.Module):
    """A torchvision-layout ResNet. ``fc`` maps the pooled features (``feature_dim``) to
    ``num_classes`` outputs; the study's heads set ``num_classes`` to 3 or 30.

    ``freeze_stem()`` fixes ``conv1`` and ``bn1`` (no gradient, running statistics kept), as the
    study does when fine-tuning from ImageNet weights; it survives ``train()``.
    """

    def __init__(
        self,
        name: BackboneName | str = BackboneName.RESNET50,
        num_classes: int = 1000,
        width: int = 64,
    ) -> None:
        super().__init__()
        try:
            self.name = BackboneName(name)
        except ValueError as exc:
            raise ModelConfigError(
                f"backbone {name!r}: expected one of {[b.value for b in BackboneName]}"
            ) from exc
        if width < 1 or num_classes < 1:
            raise ModelConfigError(
                f"backbone width {width} and num_classes {num_classes} must be > 0"
            )
        block, counts = _LAYOUT[self.name]
        self.width = width
        self._stem_frozen = False
        self._cin = width
        self.conv1 = nn.Conv2d(3, width, kernel_size=7, stride=2, padding=3, bias=False)
        self.bn1 = nn.BatchNorm2d(width)
        self.relu = nn.ReLU(inplace=True)
        self.maxpool = nn.MaxPool2d(kernel_size=3, stride=2, padding=1)
        self.layer1 = self._stage(block, width, counts[0], 1)
        self.layer2 = self._stage(block, width * 2, counts[1], 2)
        self.layer3 = self._stage(block, width * 4, counts[2], 2)
        self.layer4 = self._stage(block, width * 8, counts[3], 2)
        self.avgpool = nn.AdaptiveAvgPool2d((1, 1))
        self.feature_dim = width * 8 * block.expansion
        self.fc = nn.Linear(self.feature_dim, num_classes)
        for m in self.modules():
            if isinstance(m, nn.Conv2d):
                nn.init.kaiming_normal_(m.weight, mode="fan_out", nonlinearity="relu")
            elif isinstance(m, nn.BatchNorm2d):
                nn.init.ones_(m.weight)
                nn.init.zeros_(m.bias)

    def _stage(
        self, block: type[BasicBlock] | type[Bottleneck], planes: int, count: int, stride: int
    ) -> nn.Sequential:
        out_ch = planes * block.expansion
        downsample: nn.Module | None = None
        if stride != 1 or self._cin != out_ch:
            downsample = nn.Sequential(_conv1x1(self._cin, out_ch, stride), nn.BatchNorm2d(out_ch))
        blocks: list[nn.Module] = [block(self._cin, planes, stride, downsample)]
        self._cin = out_ch
        blocks.extend(block(out_ch, planes, 1, None) for _ in range(1, count))
        return nn.Sequential(*blocks)

    def features(self, x: Tensor) -> Tensor:
        """Pooled features (N, ``feature_dim``) of images (N, 3, H, W)."""
        x = self.maxpool(self.relu(self.bn1(self.conv1(x))))
        x = self.layer4(self.layer3(self.layer2(self.layer1(x))))
        return torch.flatten(self.avgpool(x), 1)

    def forward(self, x: Tensor) -> Tensor:
        return self.fc(self.features(x))  # type: ignore[no-any-return]

    def freeze_stem(self) -> None:
        """Stop training ``conv1`` and ``bn1`` (weights and running statistics)."""
        self._stem_frozen = True
        for p in (*self.conv1.parameters(), *self.bn1.parameters()):
            p.requires_grad_(False)
        self.bn1.eval()

    def train(self, mode: bool = True) -> ResNet:
        super().train(mode)
        if self._stem_frozen:
            self.bn1.eval()
        return self


def resnet18(num_classes: int = 1000, width: int = 64) -> ResNet:
    """ResNet-18 (11,689,512 parameters with the 1000-class head at width 64)."""
    return ResNet(BackboneName.RESNET18, num_classes, width)


def resnet50(num_classes: int = 1000, width: int = 64) -> ResNet:
    """ResNet-50 (25,557,032 parameters with the 1000-class head at width 64)."""
    return ResNet(BackboneName.RESNET50, num_classes, width)


def load_pretrained(model: ResNet, path: Path, skip: Sequence[str] = ("fc.",)) -> list[str]:
    """Load a local torchvision ResNet checkpoint (a state dict, ``torch.load`` with
    ``weights_only=True``) into ``model``, except keys starting with a prefix in ``skip`` (the
    ImageNet head by default, since the study's heads have 3 or 30 outputs). Every other key
    must be present with the same shape. Returns the keys skipped.
    """
    try:
        raw = torch.load(path, map_location="cpu", weights_only=True)
    except FileNotFoundError as exc:
        raise CheckpointError(f"{path}: pretrained weights file not found") from exc
    except Exception as exc:  # torch raises many types for bad files
        raise CheckpointError(f"{path}: cannot load as weights-only state dict: {exc}") from exc
    if isinstance(raw, dict) and "state_dict" in raw and isinstance(raw["state_dict"], dict):
        raw = raw["state_dict"]
    if not isinstance(raw, dict) or not all(isinstance(v, Tensor) for v in raw.values()):
        raise CheckpointError(f"{path}: not a state dict of tensors")
    own = model.state_dict()
    skipped = [k for k in raw if any(k.startswith(p) for p in skip)]
    wanted = {k: v for k, v in raw.items() if k not in skipped}
    missing = [k for k in own if k not in wanted and not any(k.startswith(p) for p in skip)]
    unexpected = [k for k in wanted if k not in own]
    if missing or unexpected:
        raise CheckpointError(
            f"{path}: keys do not fit {model.name} (missing {missing[:5]}, "
            f"unexpected {unexpected[:5]})"
        )
    for k, v in wanted.items():
        if tuple(v.shape) != tuple(own[k].shape):
            raise CheckpointError(
                f"{path}: {k} has shape {tuple(v.shape)}, model expects {tuple(own[k].shape)}"
                f" (backbone {model.name}, width {model.width})"
            )
    model.load_state_dict(wanted, strict=False)
    return skipped
