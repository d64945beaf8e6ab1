"""The study's networks. Every model maps ``(image, state)`` to the z-scored force (N, 3):

- **S**: state only, MLP 54 → 500-1000-1000-1000-500-50 → 3, each hidden layer Linear +
  BatchNorm + ReLU. ``image`` is ignored (pass an empty tensor).
- **V**: image only, ResNet (50 by default) whose head outputs 3. ``state`` is ignored.
- **V+S**: ResNet → 30, concatenated with the state (54) → 84 → FC 180-50 → 3 (Linear +
  BatchNorm + ReLU per hidden layer).
- **RNN**: per step a space-time image (3 grey frames) → ResNet → ``rnn_encoding`` through
  tanh, concatenated with the step's state, an LSTM over the 60 steps; the last step's hidden
  state → Linear → 3. ``image`` is (N, T, 3, H, W) and ``state`` (N, T, 54).

Image models expose their ResNet as ``model.backbone`` (``backbone.layer4`` is the last residual
stage, for Grad-CAM).
"""

from __future__ import annotations

from collections.abc import Sequence
from enum import StrEnum
from typing import Annotated

import torch
from pydantic import BaseModel, ConfigDict, Field
from torch import Tensor, nn

from estimators.backbone import BackboneName, ResNet
from estimators.errors import ModelConfigError
from schemas.features import N_STATE

#: The study's MLP widths.
S_HIDDEN: tuple[int, ...] = (500, 1000, 1000, 1000, 500, 50)
VS_IMAGE_FEATURES = 30
VS_HIDDEN: tuple[int, ...] = (180, 50)


class ModelKind(StrEnum):
    """The four learned estimators: state only, vision only, vision + state, recurrent."""

    S = "s"
    V = "v"
    VS = "vs"
    RNN = "rnn"

    @property
    def uses_images(self) -> bool:
        """Whether the model reads images (all but S)."""
        return self is not ModelKind.S


class ModelConfig(BaseModel):
    """Everything needed to rebuild a network (stored in a run's config and checkpoints)."""

    model_config = ConfigDict(extra="forbid")

    kind: ModelKind
    backbone: BackboneName = BackboneName.RESNET50
    backbone_width: Annotated[int, Field(gt=0)] = 64
    image_size: Annotated[int, Field(gt=0)] | None = 224
    s_hidden: tuple[int, ...] = S_HIDDEN
    vs_image_features: Annotated[int, Field(gt=0)] = VS_IMAGE_FEATURES
    vs_hidden: tuple[int, ...] = VS_HIDDEN
    rnn_encoding: Annotated[int, Field(gt=0)] = 64
    rnn_hidden: Annotated[int, Field(gt=0)] = 128
    rnn_layers: Annotated[int, Field(gt=0)] = 1
    seq_len: Annotated[int, Field(gt=0)] = 60
    freeze_stem: bool = False
    """Freeze conv1/bn1 of the backbone (the study does when starting from ImageNet weights)."""


def mlp(n_in: int, hidden: Sequence[int], n_out: int) -> nn.Sequential:
    """Linear + BatchNorm1d + ReLU per hidden width, then a plain Linear to ``n_out``."""
    if any(h < 1 for h in hidden):
        raise ModelConfigError(f"hidden widths {list(hidden)} must be > 0")
    layers: list[nn.Module] = []
    prev = n_in
    for h in hidden:
        layers += [nn.Linear(prev, h), nn.BatchNorm1d(h), nn.ReLU(inplace=True)]
        prev = h
    layers.append(nn.Linear(prev, n_out))
    return nn.Sequential(*layers)


class StateNet(nn.Module):
    """S: the state-only MLP."""

    def __init__(self, cfg: ModelConfig) -> None:
        super().__init__()
        self.net = mlp(N_STATE, cfg.s_hidden, 3)

    def forward(self, image: Tensor, state: Tensor) -> Tensor:
        del image
        return self.net(state)  # type: ignore[no-any-return]


def _backbone(cfg: ModelConfig, n_out: int) -> ResNet:
    net = ResNet(cfg.backbone, num_classes=n_out, width=cfg.backbone_width)
    if cfg.freeze_stem:
        net.freeze_stem()
    return net


class VisionNet(nn.Module):
    """V: ResNet with a 3-output head."""

    def __init__(self, cfg: ModelConfig) -> None:
        super().__init__()
        self.backbone = _backbone(cfg, 3)

    def forward(self, image: Tensor, state: Tensor) -> Tensor:
        del state
        return self.backbone(image)  # type: ignore[no-any-return]


class VisionStateNet(nn.Module):
    """V+S: ResNet → 30 features, concatenated with the state, then the 84-180-50-3 MLP."""

    def __init__(self, cfg: ModelConfig) -> None:
        super().__init__()
        self.backbone = _backbone(cfg, cfg.vs_image_features)
        self.head = mlp(cfg.vs_image_features + N_STATE, cfg.vs_hidden, 3)

    def forward(self, image: Tensor, state: Tensor) -> Tensor:
        return self.head(torch.cat([self.backbone(image), state], dim=1))  # type: ignore[no-any-return]


class RecurrentNet(nn.Module):
    """RNN: per-step ResNet encoding (tanh) + state → LSTM → force at the last step."""

    def __init__(self, cfg: ModelConfig) -> None:
        super().__init__()
        self.backbone = _backbone(cfg, cfg.rnn_encoding)
        self.lstm = nn.LSTM(
            cfg.rnn_encoding + N_STATE, cfg.rnn_hidden, num_layers=cfg.rnn_layers, batch_first=True
        )
        self.out = nn.Linear(cfg.rnn_hidden, 3)

    def encode(self, image: Tensor) -> Tensor:
        """Space-time images (N, T, 3, H, W) → encodings (N, T, rnn_encoding) in (-1, 1)."""
        n, t = image.shape[:2]
        return torch.tanh(self.backbone(image.flatten(0, 1))).view(n, t, -1)

    def forward(self, image: Tensor, state: Tensor) -> Tensor:
        seq, _ = self.lstm(torch.cat([self.encode(image), state], dim=2))
        return self.out(seq[:, -1])  # type: ignore[no-any-return]


_REGISTRY: dict[ModelKind, type[nn.Module]] = {
    ModelKind.S: StateNet,
    ModelKind.V: VisionNet,
    ModelKind.VS: VisionStateNet,
    ModelKind.RNN: RecurrentNet,
}


def build_model(cfg: ModelConfig) -> nn.Module:
    """A freshly initialised network for ``cfg`` (CPU, train mode)."""
    return _REGISTRY[cfg.kind](cfg)


def backbone_of(model: nn.Module) -> ResNet | None:
    """The model's ResNet, or None for S."""
    bb = getattr(model, "backbone", None)
    return bb if isinstance(bb, ResNet) else None
