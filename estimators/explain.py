"""Grad-CAM of the V and V+S networks: where in the image each force axis looks.

For the output axis k (fx, fy, fz, z-scored by the run's statistics, which only rescales the
gradient), the activations A of the backbone's last residual stage (``layer4``) are weighted by
the spatial mean of ∂y_k/∂A per channel; the heatmap is ReLU(Σ_c w_c·A_c), upsampled
bilinearly to the input image and scaled to [0, 1] (all zero when no channel pushes y_k up).
Heatmaps are drawn over the image (JET colour map, half opacity) and saved as PNG.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
import numpy.typing as npt
import torch
from torch import Tensor, nn

from estimators.errors import EstimatorError
from schemas.features import FORCE_LABELS

F32 = npt.NDArray[np.float32]


def target_layer(model: nn.Module) -> nn.Module:
    """The last residual stage (``backbone.layer4``) of an image model."""
    backbone = getattr(model, "backbone", None)
    layer = getattr(backbone, "layer4", None)
    if not isinstance(layer, nn.Module):
        raise EstimatorError(
            f"{type(model).__name__}: Grad-CAM needs an image model with backbone.layer4 (V, V+S)"
        )
    return layer


def grad_cam(model: nn.Module, image: Tensor, state: Tensor, layer: nn.Module) -> F32:
    """Heatmaps (3, H, W) in [0, 1], one per force axis, for one image (1, 3, H, W).

    ``state`` (1, 54) is the z-scored state (ignored by V). The model is run in eval mode; its
    parameters are left untouched (gradients are taken with ``torch.autograd.grad``).
    """
    if image.ndim != 4 or image.shape[0] != 1:
        raise EstimatorError(f"grad_cam takes one image (1, 3, H, W), got {tuple(image.shape)}")
    captured: list[Tensor] = []

    def hook(_m: nn.Module, _i: tuple[Tensor, ...], out: Tensor) -> None:
        captured.append(out)

    was_training = model.training
    model.eval()
    handle = layer.register_forward_hook(hook)
    try:
        with torch.enable_grad():
            x = image.detach().clone().requires_grad_(True)
            out = model(x, state)
            if not captured:
                raise EstimatorError("the target layer did not run in the forward pass")
            acts = captured[-1]
            if out.shape[-1] != len(FORCE_LABELS):
                raise EstimatorError(f"model outputs {out.shape[-1]} values, expected 3")
            maps: list[F32] = []
            for k in range(len(FORCE_LABELS)):
                (grads,) = torch.autograd.grad(out[0, k], acts, retain_graph=True)
                weights = grads.mean(dim=(2, 3), keepdim=True)
                cam = torch.relu((weights * acts).sum(dim=1, keepdim=True))
                cam = nn.functional.interpolate(
                    cam, size=image.shape[-2:], mode="bilinear", align_corners=False
                )[0, 0].detach()
                peak = float(cam.max())
                cam = cam / peak if peak > 0 else cam
                maps.append(cam.detach().cpu().numpy().astype(np.float32))
    finally:
        handle.remove()
        model.train(was_training)
    return np.stack(maps)


def overlay(rgb: npt.NDArray[np.uint8], heatmap: F32, alpha: float = 0.5) -> npt.NDArray[np.uint8]:
    """RGB image (H, W, 3) with a [0, 1] heatmap (H, W) drawn over it (JET), RGB uint8."""
    heat = np.clip(heatmap * 255.0, 0, 255).astype(np.uint8)
    colour = cv2.cvtColor(cv2.applyColorMap(heat, cv2.COLORMAP_JET), cv2.COLOR_BGR2RGB)
    blended = (1 - alpha) * rgb.astype(np.float32) + alpha * colour.astype(np.float32)
    return np.asarray(np.clip(blended, 0, 255), dtype=np.uint8)


def denormalise(image_chw: F32) -> npt.NDArray[np.uint8]:
    """An ImageNet-normalised (3, H, W) tensor back to RGB uint8 (H, W, 3)."""
    from estimators.imageinput import IMAGENET_MEAN, IMAGENET_STD

    rgb = image_chw.transpose(1, 2, 0) * IMAGENET_STD + IMAGENET_MEAN
    return np.asarray(np.clip(rgb * 255.0, 0, 255).round(), dtype=np.uint8)


@dataclass(frozen=True)
class ExplainedFrame:
    """One frame's heatmaps and the files written for it."""

    clip: str
    frame_index: int
    heatmaps: F32
    """(3, H, W) in [0, 1]: fx, fy, fz."""
    files: tuple[Path, ...]


def choose_rows(
    clips: Sequence[str],
    frame_index: npt.NDArray[np.int64],
    frames: int | None,
    clip: str | None,
    index: int | None,
) -> list[int]:
    """Split rows to explain: the given clip and frame, or ``frames`` rows spread evenly."""
    if clip is not None or index is not None:
        if clip is None or index is None:
            raise EstimatorError("give both --clip and --frame-index, or neither")
        hits = [
            i
            for i, (c, f) in enumerate(zip(clips, frame_index, strict=True))
            if c == clip and int(f) == index
        ]
        if not hits:
            raise EstimatorError(f"no row of clip {clip!r} with frame_index {index}")
        return hits[:1]
    n = len(clips)
    count = max(1, min(frames or 4, n))
    return sorted({int(v) for v in np.rint(np.linspace(0, n - 1, count))})


def explain_run(
    run_dir: Path,
    dataset_root: Path,
    out_dir: Path,
    split: str = "test_seen",
    frames: int | None = 4,
    clip: str | None = None,
    frame_index: int | None = None,
    device: str | None = None,
) -> list[ExplainedFrame]:
    """Grad-CAM heatmaps of a V or V+S run on chosen frames of ``split``, saved in ``out_dir``.

    Per frame: ``{clip}_{frame:06d}_{axis}.png`` (overlay) for fx, fy, fz, and
    ``{clip}_{frame:06d}.png`` (the image, then the three overlays side by side).
    """
    from estimators.data import FrameDataset
    from estimators.imageinput import prepare_images
    from estimators.models import ModelKind
    from estimators.runs import load_run

    run = load_run(run_dir, device=device or "cpu")
    if run.kind not in (ModelKind.V, ModelKind.VS):
        raise EstimatorError(f"{run_dir}: Grad-CAM explains V and V+S runs, not {run.kind.value}")
    layer = target_layer(run.model)
    cfg = run.config.train
    ds = FrameDataset(
        dataset_root,
        split,
        image_size=cfg.model.image_size,
        ablate=cfg.ablate,
        normalisation=run.normalisation,
    )
    rows = choose_rows(ds.rows.clip, ds.rows.frame_index, frames, clip, frame_index)
    out_dir.mkdir(parents=True, exist_ok=True)
    results: list[ExplainedFrame] = []
    for row in rows:
        sample = ds[row]
        image = prepare_images(sample["image"].unsqueeze(0), run.device)
        state = sample["state"].unsqueeze(0).to(run.device)
        maps = grad_cam(run.model, image, state, layer)
        rgb = np.ascontiguousarray(sample["image"].numpy()[..., ::-1])  # BGR → RGB
        stem = f"{sample['clip']}_{int(sample['frame_index']):06d}"
        files: list[Path] = []
        panels = [rgb]
        for k, axis in enumerate(FORCE_LABELS):
            over = overlay(rgb, maps[k])
            panels.append(over)
            path = out_dir / f"{stem}_{axis}.png"
            _write_png(path, over)
            files.append(path)
        strip = out_dir / f"{stem}.png"
        _write_png(strip, np.concatenate(panels, axis=1))
        files.append(strip)
        results.append(
            ExplainedFrame(
                clip=str(sample["clip"]),
                frame_index=int(sample["frame_index"]),
                heatmaps=maps,
                files=tuple(files),
            )
        )
    return results


def _write_png(path: Path, rgb: npt.NDArray[np.uint8]) -> None:
    if not cv2.imwrite(str(path), cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR)):
        raise EstimatorError(f"{path}: cannot write PNG")
